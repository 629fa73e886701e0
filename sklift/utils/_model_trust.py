"""What a sklift model file may hold: the trusted types, and the check of a file's types.

:data:`TRUSTED_TYPES` names every type beyond skops' defaults that
:func:`~sklift.utils.load_model` builds; :func:`_untrusted` reads a file's schema (nothing is
constructed) and names what loading would refuse.
"""

from __future__ import annotations

import functools
import io
import json
import zipfile
from collections.abc import Sequence

from sklift.utils._discovery import all_estimators

__all__ = ["TRUSTED_TYPES"]


def _qualname(obj_or_type):
    cls = obj_or_type if isinstance(obj_or_type, type) else type(obj_or_type)
    return f"{cls.__module__}.{cls.__qualname__}"


# The sklift objects an estimator's state holds that are not estimators themselves.  Each is
# made from its saved attributes (``cls.__new__``, then the attribute dict), or, for the
# immutable Camera and FloorHomography, by their own validating constructor from the saved
# arrays: no code comes from the file.
_HELD_TYPES = (
    "sklift.cameras._camera.Camera",
    "sklift.cameras._floor.FloorHomography",
    # Models saved before the floor homography had its own module name it by this path.
    "sklift.cameras._height.FloorHomography",
    "sklift.lifting._camera._BottomView",
    "sklift.utils._saved_net._SavedNet",
    # Files saved before the saved net had its own module name it by this path.
    "sklift.utils._persistence._SavedNet",
)
# scikit-learn's composition classes, which hold sklift's estimators in a model (skops trusts
# them too; named here so that a narrower skops default cannot drop them).  They compute
# nothing of their own: each step is checked as a type of its own.
_COMPOSITION_TYPES = (
    "sklearn.compose._column_transformer.ColumnTransformer",
    "sklearn.compose._target.TransformedTargetRegressor",
    "sklearn.pipeline.FeatureUnion",
    "sklearn.pipeline.Pipeline",
)
# Types skops trusts by default that sklift does not, unless the caller names them, with why.
# A FunctionTransformer computes whatever function, with whatever keyword arguments, the file
# names: trusting the class would trust the file's choice of code.  skops checks the function's
# own name (it trusts numpy's and scipy.special's ufuncs), but what the transformer computes is
# not sklift's or scikit-learn's code, so a model with one needs ``trusted=[FunctionTransformer]``
# on both save_model and load_model.
_NOT_TRUSTED = {
    "sklearn.preprocessing._function_transformer.FunctionTransformer": (
        "it runs whatever function the file names (func, inverse_func, kw_args)"
    ),
}


@functools.cache
def _trusted_names():
    """The trusted names: sklift's estimators (discovered), held types, composition classes."""
    estimators = (_qualname(cls) for _, cls in all_estimators())
    return tuple(sorted({*estimators, *_HELD_TYPES, *_COMPOSITION_TYPES}))


class _TrustedTypes(Sequence):
    """The names of the types sklift trusts, computed on first use.

    sklift's public estimators come from :func:`sklift.utils.all_estimators`, which imports
    every sklift package: that cannot happen while ``sklift.utils`` itself is imported.
    """

    def __getitem__(self, index):
        return _trusted_names()[index]

    def __len__(self):
        return len(_trusted_names())

    def __repr__(self):
        return repr(_trusted_names())


#: The types a model file may hold beyond those skops trusts by default (scikit-learn's
#: estimators, numpy arrays and dtypes, builtins): every public sklift estimator, the sklift
#: objects their state holds (cameras, a lifter's saved net) and scikit-learn's composition
#: classes, as ``"module.Class"`` names.
TRUSTED_TYPES = _TrustedTypes()


def _extra_trusted(trusted):
    extra = []
    for t in trusted or ():
        if isinstance(t, type):
            extra.append(_qualname(t))
        elif isinstance(t, str):
            extra.append(t)
        else:
            raise TypeError(
                f"trusted must hold type names ('module.Class') or types, got {type(t).__name__}"
            )
    return extra


def _schema_types(schema):
    """Every type a skops schema names, read from its JSON: nothing is constructed."""
    found, stack = set(), [schema]
    while stack:
        node = stack.pop()
        if isinstance(node, dict):
            if isinstance(node.get("__module__"), str) and isinstance(node.get("__class__"), str):
                found.add(f"{node['__module__']}.{node['__class__']}")
            stack.extend(node.values())
        elif isinstance(node, list):
            stack.extend(node)
    return found


def _untrusted(source, extra):
    """The types of a skops file (a path or bytes) that loading it with ``extra`` refuses."""
    import skops.io as sio

    if isinstance(source, bytes):
        untrusted = sio.get_untrusted_types(data=source)
        with zipfile.ZipFile(io.BytesIO(source)) as z:
            schema = json.loads(z.read("schema.json"))
    else:
        untrusted = sio.get_untrusted_types(file=source)
        with zipfile.ZipFile(source) as z:
            schema = json.loads(z.read("schema.json"))
    trust = {*TRUSTED_TYPES, *extra}
    refused = {t for t in untrusted if t not in trust}
    refused |= {t for t in _schema_types(schema) if t in _NOT_TRUSTED and t not in extra}
    return sorted(refused)


def _why_not(types):
    """What the refused types are, with the reason for those sklift refuses on purpose."""
    return ", ".join(f"{t} ({_NOT_TRUSTED[t]})" if t in _NOT_TRUSTED else t for t in types)
