"""What a model holds, walked: lifters' nets out and back in, and the checks of its state.

:func:`_strip` gives, for saving, a model whose fitted lifters' skorch nets are
:class:`~sklift.utils._saved_net._SavedNet` values (on copies: the model is not modified);
:func:`_restore` puts the nets back in a loaded model.  :func:`_check_model` refuses, at save
and at load, what a sound model cannot hold: an estimator whose attributes are not its class's
parameters, fitted arrays of sklift's estimators or net weights that are NaN or inf.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from sklearn.base import BaseEstimator
from sklearn.ensemble import BaseEnsemble

from sklift.utils._saved_classes import _qualname
from sklift.utils._saved_net import _SavedNet

__all__: list[str] = []

# ----------------------------------------------------------------------------------------------
# Walking the estimator: lifters' nets out (on copies) and back in
# ----------------------------------------------------------------------------------------------


def _walkable(obj: Any) -> bool:
    """Objects whose attributes may hold a lifter: estimators and sklift's own objects."""
    if isinstance(obj, BaseEstimator):
        return True
    module = type(obj).__module__ or ""
    return module == "sklift" or module.startswith("sklift.")


# The class attribute by which a lifter names its fitted attribute that holds a skorch net, for
# save_model to write as a _SavedNet.  Read from the class, never from an instance: a file
# cannot declare one.
_NET_PROTOCOL = "__sklift_saved_net__"


def _net_attribute(obj: Any) -> str | None:
    """The name of ``obj``'s fitted net where ``obj`` is a fitted lifter, else None."""
    name = getattr(type(obj), _NET_PROTOCOL, None)
    return name if isinstance(name, str) and name in vars(obj) else None


def _check_no_torch(obj: Any, where: str) -> None:
    import torch

    if isinstance(obj, (torch.Tensor, torch.nn.Module, torch.optim.Optimizer)):
        raise TypeError(
            f"cannot save {where}: it is a {_qualname(obj)}; sklift's model format holds torch "
            "objects only as the nets of sklift's lifters (LinearLifter, TemporalConvLifter)"
        )
    try:
        from skorch import NeuralNet
    except ImportError:  # pragma: no cover - skorch is a dependency
        return
    if isinstance(obj, NeuralNet):
        raise TypeError(
            f"cannot save {where}: it is a skorch {type(obj).__name__} outside an sklift "
            "lifter; sklift's model format holds the nets of sklift's lifters only"
        )


def _strip(obj: Any, where: str, memo: dict[int, Any]) -> Any:
    """``obj`` with each fitted lifter's net as a :class:`_SavedNet`, copying only what changes.

    Nothing of ``obj`` is modified: an object on the way to a lifter is shallow-copied.
    """
    key = id(obj)
    if key in memo:
        return memo[key]
    memo[key] = obj  # a cycle back to an object in progress keeps the original
    new = obj
    if type(obj) is dict:
        items: Any = {k: _strip(v, f"{where}[{k!r}]", memo) for k, v in obj.items()}
        if any(items[k] is not obj[k] for k in obj):
            new = items
    elif type(obj) in (list, tuple):
        items = [_strip(v, f"{where}[{i}]", memo) for i, v in enumerate(obj)]
        if any(a is not b for a, b in zip(items, obj, strict=True)):
            new = type(obj)(items)
    else:
        _check_no_torch(obj, where)
        if _walkable(obj) and hasattr(obj, "__dict__"):
            new = _strip_attrs(obj, where, memo)
    memo[key] = new
    return new


def _strip_attrs(obj: Any, where: str, memo: dict[int, Any]) -> Any:
    """An estimator (or sklift object) with its attributes stripped: a copy if any changes."""
    attrs = vars(obj)
    net = _net_attribute(obj)
    changed: dict[str, Any] = {}
    for name, value in attrs.items():
        if name == net:
            changed[name] = _SavedNet.from_net(value, f"{where}.{name}")
            continue
        stripped = _strip(value, f"{where}.{name}", memo)
        if stripped is not value:
            changed[name] = stripped
    if not changed:
        return obj
    new = object.__new__(type(obj))
    new.__dict__.update(attrs)
    new.__dict__.update(changed)
    return new


def _restore(obj: Any, where: str, seen: set[int]) -> None:
    """Replace, in place, every :class:`_SavedNet` of a freshly loaded model by its net."""
    key = id(obj)
    if key in seen:
        return
    seen.add(key)
    if isinstance(obj, dict):
        for k, v in obj.items():
            _restore(v, f"{where}[{k!r}]", seen)
    elif isinstance(obj, (list, tuple)):
        for i, v in enumerate(obj):
            _restore(v, f"{where}[{i}]", seen)
    elif _walkable(obj) and hasattr(obj, "__dict__"):
        net = _net_attribute(obj)
        if net is not None and not isinstance(vars(obj)[net], _SavedNet):
            raise ValueError(f"{where}.{net}: a fitted lifter without its saved net")
        for name, value in list(vars(obj).items()):
            if isinstance(value, _SavedNet):
                if name != net:
                    raise ValueError(f"{where}.{name}: a saved net outside a lifter's net_")
                obj.__dict__[name] = value.rebuild(f"{where}.{name}")
            else:
                _restore(value, f"{where}.{name}", seen)


# ----------------------------------------------------------------------------------------------
# What save and load both refuse: a state that does not match its class, weights that are not
# finite, types that are not trusted
# ----------------------------------------------------------------------------------------------


def _is_sklift(obj: Any) -> bool:
    module = type(obj).__module__ or ""
    return module == "sklift" or module.startswith("sklift.")


def _init_attributes(cls: type) -> dict[str, Any]:
    """What a class's ``__init__`` sets beyond its parameters, with the value it sets.

    scikit-learn's ensembles (``BaseEnsemble``: bagging, forests) keep ``estimator_params``,
    the names of the parameters they pass to each member, fixed by the class.  Read from a
    default instance of the class, never from the file.
    """
    if issubclass(cls, BaseEnsemble):
        try:
            return {"estimator_params": cls().estimator_params}
        except TypeError:  # an ensemble with a required parameter: nothing to compare with
            return {}
    return {}


def _check_state(estimator: Any, where: str) -> None:
    """Refuse an estimator whose attributes are not its class's constructor parameters.

    An estimator holds each of its ``__init__`` parameters under the same name (``get_params``
    and ``repr`` read them); beyond them, scikit-learn's and sklift's hold only fitted
    (``name_``) and private (``_name``) attributes, and what :func:`_init_attributes` lists, with
    the value the class gives it.
    """
    cls = type(estimator)
    try:
        params = set(cls._get_param_names())
    except (AttributeError, RuntimeError):  # no BaseEstimator signature to compare with
        return
    attrs = vars(estimator)
    missing = sorted(params - attrs.keys())
    unknown = []
    if _is_sklift(estimator) or cls.__module__.split(".")[0] == "sklearn":
        fixed = _init_attributes(cls)
        unknown = sorted(
            a
            for a in attrs
            if a not in params
            and not (a.endswith("_") or a.startswith("_"))
            and not (a in fixed and _same(attrs[a], fixed[a]))
        )
    if missing or unknown:
        problems = [f"missing parameters {missing}"] if missing else []
        problems += [f"unknown attributes {unknown}"] if unknown else []
        raise ValueError(
            f"{where}: the saved {_qualname(cls)} does not match its class ("
            + " and ".join(problems)
            + f"; {cls.__name__} takes {sorted(params)}): it was saved by another version of "
            "its package or the file was altered"
        )


def _same(value: Any, expected: Any) -> bool:
    """``value == expected`` for the plain values of :func:`_init_attributes` (tuples of str)."""
    try:
        return type(value) is type(expected) and bool(value == expected)
    except (TypeError, ValueError):
        return False


def _check_finite(array: np.ndarray, where: str) -> None:
    if array.dtype.kind in "fc" and not np.isfinite(array).all():
        bad = int(np.count_nonzero(~np.isfinite(array)))
        raise ValueError(
            f"{where} is not finite ({bad} of {array.size} values are NaN or inf): the model "
            "would predict NaN; refit it (a diverging training: lower lr)"
        )


def _check_saved_net(saved: _SavedNet, where: str) -> None:
    for name in ("module_state", "criterion_state"):
        state = vars(saved).get(name)
        if not isinstance(state, dict):
            continue  # malformed: rebuild says so
        for key, value in state.items():
            if isinstance(value, np.ndarray):
                _check_finite(value, f"{where}: the net's parameter {key!r}")


def _check_tree(obj: Any, where: str, fitted: bool, seen: set[int]) -> None:
    """Walk what a model holds: each estimator's state, and the fitted arrays sklift holds.

    ``fitted`` says whether ``obj`` is fitted state of an sklift estimator, whose float arrays
    must be finite.  scikit-learn's own estimators are not checked for finite values: there,
    NaN is fitted data (a NaN category in ``OneHotEncoder.categories_``, the statistic of an
    all-missing column in ``SimpleImputer.statistics_``).
    """
    if isinstance(obj, np.ndarray):
        if fitted:
            _check_finite(obj, where)
        return
    if id(obj) in seen:
        return
    seen.add(id(obj))
    if isinstance(obj, _SavedNet):
        _check_saved_net(obj, where)
    elif isinstance(obj, dict):
        for k, v in obj.items():
            _check_tree(v, f"{where}[{k!r}]", fitted, seen)
    elif isinstance(obj, (list, tuple)):
        for i, v in enumerate(obj):
            _check_tree(v, f"{where}[{i}]", fitted, seen)
    elif _walkable(obj) and hasattr(obj, "__dict__"):
        estimator = isinstance(obj, BaseEstimator)
        if estimator:
            _check_state(obj, where)
        own = _is_sklift(obj) or fitted
        for name, value in vars(obj).items():
            inner = own and name.endswith("_") if estimator else fitted
            _check_tree(value, f"{where}.{name}", inner, seen)


def _check_model(model: Any) -> None:
    """Raise ValueError where what ``model`` (as saved, nets as _SavedNet) holds is not sound."""
    _check_tree(model, type(model).__name__, False, set())
