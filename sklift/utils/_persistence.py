"""Model files that loading cannot run code from: skops for the estimators, arrays for the nets.

A model file is a `skops <https://skops.readthedocs.io>`_ file (a zip of a JSON schema and
``.npy`` arrays, read without :mod:`pickle`) holding a small header and the estimator.  skops
cannot hold torch objects, so each fitted sklift lifter's skorch net is written as its
module's class name, constructor arguments and weights (numpy arrays) with the training
history, and rebuilt on load from a short list of sklift module classes.  Loading constructs
only the types of :data:`TRUSTED_TYPES`, those scikit-learn and skops trust by default, and
those the caller lists; any other type in a file is an error that names it, and nothing is
constructed.

A lifter says where its net is through a class attribute, ``__sklift_saved_net__``: the name
of the fitted attribute that holds its skorch net (``"net_"`` on sklift's lifters).  This
module, at the bottom of the package, defines the protocol and the lifters, above it,
implement it: it imports none of them (loading imports a saved net's torch module by name, from
the short list of sklift's modules it trusts).
"""

from __future__ import annotations

import importlib
import os
import warnings
import zipfile
from pathlib import Path

import numpy as np
import sklearn
from sklearn.base import BaseEstimator
from sklearn.utils._param_validation import validate_params

from sklift._version import __version__
from sklift.utils._files import atomic_write
from sklift.utils._sniff import model_file_format

__all__ = ["TRUSTED_TYPES", "load_model", "save_model"]

FORMAT = "sklift-model"
FORMAT_VERSION = 1

# The sklift types a model file may hold, beyond those scikit-learn and skops trust by default
# (scikit-learn's estimators, numpy arrays and dtypes, builtins).  Each is made from its saved
# attributes (``cls.__new__``, then sklearn's ``__setstate__`` or the attribute dict), or, for
# the immutable Camera and FloorHomography, by their own validating constructor from the
# saved arrays: no code comes from the file.
TRUSTED_TYPES = (
    "sklift.cameras._camera.Camera",
    "sklift.cameras._floor.FloorHomography",
    # Models saved before the floor homography had its own module name it by this path.
    "sklift.cameras._height.FloorHomography",
    "sklift.cameras._height.HeightCalibrator",
    "sklift.lifting._camera._BottomView",
    "sklift.lifting._view_lifter.ViewLifter",
    "sklift.nn._linear.LinearLifter",
    "sklift.nn._temporal.TemporalConvLifter",
    "sklift.preprocessing._scaling.PoseScaler",
    "sklift.triangulation._dlt.DLTTriangulator",
    "sklift.triangulation._orthogonal.OrthogonalTriangulator",
    "sklift.utils._persistence._SavedNet",
)

# The torch modules a saved net is rebuilt from, by name: nothing else is ever instantiated.
_MODULES = {
    "sklift.nn._modules.ResidualMLP": ("sklift.nn._modules", "ResidualMLP"),
    "sklift.nn._modules.TemporalConvNet": ("sklift.nn._modules", "TemporalConvNet"),
}
_CRITERIA = {"sklift.nn._modules.MPJPELoss": ("sklift.nn._modules", "MPJPELoss")}
_NETS = {"skorch.regressor.NeuralNetRegressor": ("skorch.regressor", "NeuralNetRegressor")}

_JSON_SCALARS = (bool, int, float, str, type(None))
# The skorch settings a rebuilt net gets back (plain values only): sizes, learning rate, flags.
# Callbacks, classes and functions are never read from a file.
_NET_PARAMS = frozenset({"lr", "max_epochs", "batch_size", "warm_start", "verbose"})
_NET_PARAM_PREFIXES = (
    "module__",
    "criterion__",
    "optimizer__",
    "iterator_train__",
    "iterator_valid__",
)


def _qualname(obj_or_type):
    cls = obj_or_type if isinstance(obj_or_type, type) else type(obj_or_type)
    return f"{cls.__module__}.{cls.__qualname__}"


# ----------------------------------------------------------------------------------------------
# The nets: skorch + torch -> plain values and arrays, and back
# ----------------------------------------------------------------------------------------------


def _is_json_value(value):
    if isinstance(value, _JSON_SCALARS):
        return True
    if isinstance(value, (list, tuple)):
        return all(_is_json_value(v) for v in value)
    if isinstance(value, dict):
        return all(isinstance(k, str) and _is_json_value(v) for k, v in value.items())
    return False


def _state_arrays(module, where):
    """A torch module's state_dict as numpy arrays (exact copies, on the CPU)."""
    out = {}
    for name, tensor in module.state_dict().items():
        try:
            out[name] = tensor.detach().cpu().numpy().copy()
        except TypeError as exc:  # e.g. bfloat16, which numpy has no dtype for
            raise TypeError(
                f"cannot save {where}: its tensor {name!r} has dtype {tensor.dtype}, which "
                "sklift's model format does not hold (float16/32/64 and integer tensors)"
            ) from exc
    return out


def _history(history):
    """A skorch History as lists and dicts of plain values (numpy scalars made Python's)."""

    def plain(value):
        if isinstance(value, dict):
            return {str(k): plain(v) for k, v in value.items()}
        if isinstance(value, (list, tuple)):
            return [plain(v) for v in value]
        if isinstance(value, np.generic):
            return value.item()
        return value if isinstance(value, _JSON_SCALARS) else repr(value)

    return plain(list(history))


def _restorable(name, value):
    """Whether a net parameter is kept: a plain value of a setting that names no code."""
    return (name in _NET_PARAMS or name.startswith(_NET_PARAM_PREFIXES)) and _is_json_value(value)


class _SavedNet:
    """A fitted skorch net as plain values: what the model file holds in a lifter's ``net_``."""

    @classmethod
    def from_net(cls, net, where):
        from skorch import NeuralNetRegressor

        if type(net) is not NeuralNetRegressor:
            raise TypeError(
                f"cannot save {where}: it is a {_qualname(net)}; sklift's model format holds "
                "the skorch NeuralNetRegressor that sklift's lifters build"
            )
        module, criterion = _qualname(net.module_), _qualname(net.criterion_)
        if module not in _MODULES or criterion not in _CRITERIA:
            raise TypeError(
                f"cannot save {where}: its module {module} or loss {criterion} is not one of "
                f"sklift's ({sorted(_MODULES)}, {sorted(_CRITERIA)})"
            )
        params = net.get_params(deep=False)
        saved = cls()
        saved.net = _qualname(net)
        saved.module = module
        saved.criterion = criterion
        saved.params = {k: v for k, v in params.items() if _restorable(k, v)}
        saved.module_state = _state_arrays(net.module_, where)
        saved.criterion_state = _state_arrays(net.criterion_, where)
        saved.training = bool(net.module_.training)
        saved.device = str(net.device)
        saved.history = _history(net.history)
        return saved

    def rebuild(self, where):
        """The skorch net with the saved weights, on the saved device (the CPU without CUDA)."""
        import torch
        from skorch.history import History

        attrs = vars(self)
        expected = {"net", "module", "criterion", "params", "module_state", "criterion_state"}
        expected |= {"training", "device", "history"}
        if set(attrs) != expected:
            raise ValueError(f"{where}: the saved net is malformed (fields {sorted(attrs)})")
        for key, table in (("net", _NETS), ("module", _MODULES), ("criterion", _CRITERIA)):
            if attrs[key] not in table:
                raise ValueError(
                    f"{where}: the saved net names {key} {attrs[key]!r}, which is not one of "
                    f"sklift's {sorted(table)}"
                )
        params = attrs["params"]
        if not isinstance(params, dict) or not all(_restorable(k, v) for k, v in params.items()):
            raise ValueError(f"{where}: the saved net's parameters are not plain settings")
        for name in ("module_state", "criterion_state"):
            state = attrs[name]
            if not isinstance(state, dict) or not all(
                isinstance(k, str) and isinstance(v, np.ndarray) and v.dtype.kind in "biuf"
                for k, v in state.items()
            ):
                raise ValueError(f"{where}: the saved net's {name} is not a dict of arrays")

        def load(table, key):
            module_name, class_name = table[attrs[key]]
            return getattr(importlib.import_module(module_name), class_name)

        device = str(attrs["device"])
        if torch.device(device).type == "cuda" and not torch.cuda.is_available():
            warnings.warn(
                f"{where} was trained on {device!r}, but this torch sees no CUDA device; it "
                "is loaded on the CPU",
                UserWarning,
                stacklevel=4,
            )
            device = "cpu"
        params = {**params, "device": device}
        net = load(_NETS, "net")(
            module=load(_MODULES, "module"), criterion=load(_CRITERIA, "criterion")
        )
        try:
            net.set_params(**params)
            # Building the module draws its initial weights: keep the caller's torch seed.
            with torch.random.fork_rng(devices=[]):
                net.initialize()
            for attr, name in (("module_", "module_state"), ("criterion_", "criterion_state")):
                state = {k: torch.from_numpy(np.array(v)) for k, v in attrs[name].items()}
                getattr(net, attr).load_state_dict(state, strict=True)
        except (TypeError, ValueError, RuntimeError) as exc:
            raise ValueError(f"{where}: the saved net does not rebuild: {exc}") from exc
        net.module_.train(bool(attrs["training"]))
        net.history = History(attrs["history"])
        return net


# ----------------------------------------------------------------------------------------------
# Walking the estimator: lifters' nets out (on copies) and back in
# ----------------------------------------------------------------------------------------------


def _walkable(obj):
    """Objects whose attributes may hold a lifter: estimators and sklift's own objects."""
    if isinstance(obj, BaseEstimator):
        return True
    module = type(obj).__module__ or ""
    return module == "sklift" or module.startswith("sklift.")


# The class attribute by which a lifter names its fitted attribute that holds a skorch net, for
# save_model to write as a _SavedNet.  Read from the class, never from an instance: a file
# cannot declare one.
_NET_PROTOCOL = "__sklift_saved_net__"


def _net_attribute(obj):
    """The name of ``obj``'s fitted net where ``obj`` is a fitted lifter, else None."""
    name = getattr(type(obj), _NET_PROTOCOL, None)
    return name if isinstance(name, str) and name in vars(obj) else None


def _check_no_torch(obj, where):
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


def _strip(obj, where, memo):
    """``obj`` with each fitted lifter's net as a :class:`_SavedNet`, copying only what changes.

    Nothing of ``obj`` is modified: an object on the way to a lifter is shallow-copied.
    """
    key = id(obj)
    if key in memo:
        return memo[key]
    memo[key] = obj  # a cycle back to an object in progress keeps the original
    new = obj
    if type(obj) is dict:
        items = {k: _strip(v, f"{where}[{k!r}]", memo) for k, v in obj.items()}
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


def _strip_attrs(obj, where, memo):
    """An estimator (or sklift object) with its attributes stripped: a copy if any changes."""
    attrs = vars(obj)
    net = _net_attribute(obj)
    changed = {}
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


def _restore(obj, where, seen):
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
# Files
# ----------------------------------------------------------------------------------------------


def _write_atomic(path, data):
    """Write ``data`` to ``path`` whole or not at all (:func:`sklift.utils._files.atomic_write`)."""
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise FileNotFoundError(
            f"cannot write {str(path)!r}: folder {str(folder)!r} does not exist"
        )
    with atomic_write(path) as tmp, open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())


@validate_params(
    {"model": [BaseEstimator], "path": [str, os.PathLike]},
    prefer_skip_nested_validation=True,
)
def save_model(model, path):
    """Save an estimator to a file that loading cannot run code from.

    The file is a `skops <https://skops.readthedocs.io>`_ zip: a JSON description of the
    estimator and its fitted arrays as ``.npy``, never a pickle.  Each fitted sklift lifter's
    network is kept as its module's class name, constructor arguments and weights, and its
    training history.  The file is written whole or not at all (a temporary file in the same
    folder, renamed over ``path``), with the permissions of the umask.  ``model`` is not
    modified.

    Parameters
    ----------
    model : estimator
        A scikit-learn estimator, fitted or not: a :class:`~sklift.lifting.ViewLifter`, a
        :class:`~sklift.nn.LinearLifter` or :class:`~sklift.nn.TemporalConvLifter`, a
        :class:`~sklearn.pipeline.Pipeline` ending in one, a triangulator, ...
    path : str or path-like
        The file to write (``.skops`` by convention); an existing file is replaced.

    Returns
    -------
    path : str
        The path written.

    Raises
    ------
    TypeError
        If ``model`` holds something the format cannot store: a torch object outside an
        sklift lifter's net, or a type skops cannot persist (named in the message).

    See Also
    --------
    load_model : Load the file, constructing only trusted types.

    Notes
    -----
    A lifter's net is restored for prediction: its weights, device and history.  The
    optimizer's state and the net's callbacks are not kept (a lifter's ``fit`` builds a new net
    from the lifter's parameters).

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> import numpy as np
    >>> from sklift.nn import LinearLifter
    >>> from sklift.utils import load_model, save_model
    >>> rng = np.random.default_rng(0)
    >>> X, y = rng.normal(size=(64, 8)), rng.normal(size=(64, 4))
    >>> lifter = LinearLifter(hidden_size=8, n_blocks=1, max_epochs=1, random_state=0)
    >>> lifter = lifter.fit(X, y)
    >>> path = save_model(lifter, Path(tempfile.mkdtemp()) / "lifter.skops")
    >>> bool(np.array_equal(load_model(path).predict(X), lifter.predict(X)))
    True
    """
    import skops
    import skops.io as sio

    estimator = _strip(model, type(model).__name__, {})
    header = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "versions": {
            "sklift": __version__,
            "sklearn": sklearn.__version__,
            "skops": skops.__version__,
            **_torch_versions(),
        },
        "estimator": estimator,
    }
    try:
        data = sio.dumps(header, compression=zipfile.ZIP_DEFLATED)
    except Exception as exc:  # skops fails in many ways on what it cannot persist
        raise TypeError(
            f"cannot save the {type(model).__name__}: it holds an object that sklift's model "
            f"format cannot store ({type(exc).__name__}: {exc})"
        ) from exc
    _write_atomic(path, data)
    return str(path)


def _torch_versions():
    import skorch
    import torch

    return {"torch": torch.__version__, "skorch": skorch.__version__}


@validate_params(
    {"path": [str, os.PathLike], "trusted": [list, tuple, None]},
    prefer_skip_nested_validation=True,
)
def load_model(path, *, trusted=None):
    """Load an estimator saved by :func:`save_model`, running no code from the file.

    The file is read as skops reads it: its types are checked against the trusted ones
    before anything is constructed, and no pickle is ever loaded.  Trusted are
    scikit-learn's estimators and the types skops trusts by default, sklift's estimators,
    cameras and lifters (:data:`sklift.utils.TRUSTED_TYPES`), and the names in ``trusted``.
    A lifter's network is rebuilt from one of sklift's own torch modules with the saved
    weights, on the saved device (on the CPU, with a warning, where torch sees no CUDA).

    Parameters
    ----------
    path : str or path-like
        A file written by :func:`save_model`.
    trusted : list of str or type, default=None
        More types to trust, by name (``"module.Class"``) or as the types, for a model that
        holds your own classes.  Review them first:
        ``skops.io.get_untrusted_types(file=path)`` lists a file's types without loading it.

    Returns
    -------
    model : estimator
        The saved estimator: its predictions are those of the estimator that was saved.

    Raises
    ------
    FileNotFoundError
        If ``path`` does not exist.
    ValueError
        If the file is a pickle or joblib file (it is not loaded: loading a pickle runs code
        from it), is not a model file of sklift, was written by a newer sklift, holds types
        that are not trusted (listed in the message; none is constructed), or is damaged.

    See Also
    --------
    save_model : Write the file.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> from sklift.preprocessing import PoseScaler
    >>> from sklift.utils import load_model, save_model
    >>> scaler = PoseScaler().fit([[0.0, 1.0], [2.0, 3.0]])
    >>> path = save_model(scaler, Path(tempfile.mkdtemp()) / "scaler.skops")
    >>> load_model(path).mean_
    array([1., 2.])
    """
    import skops.io as sio

    path = Path(path)
    name = str(path)
    if not path.is_file():
        raise FileNotFoundError(f"model file not found: {name}")
    kind = model_file_format(path)
    if kind == "pickle":
        raise ValueError(
            f"{name!r} is a pickle (joblib) file, not a safe sklift model file: loading a pickle "
            "runs code from it, so it is not loaded.  If you trust whoever wrote it, load it "
            "with joblib.load and save it again with sklift.utils.save_model."
        )
    if kind is None:
        raise ValueError(f"{name!r} is not an sklift model file (written by save_model)")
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
    trust = [*TRUSTED_TYPES, *extra]
    try:
        untrusted = sio.get_untrusted_types(file=path)
    except Exception as exc:  # a damaged zip or schema fails in many ways
        raise ValueError(
            f"{name!r} is not a readable sklift model file: {type(exc).__name__}: {exc}"
        ) from exc
    untrusted = [t for t in untrusted if t not in trust]
    if untrusted:
        raise ValueError(
            f"{name!r} holds types that are not trusted, so nothing was loaded: {untrusted}. "
            "If you trust them, pass trusted=[...] with these names."
        )
    try:
        header = sio.load(path, trusted=trust)
    except Exception as exc:
        raise ValueError(
            f"{name!r} is not a readable sklift model file: {type(exc).__name__}: {exc}"
        ) from exc
    if not (isinstance(header, dict) and header.get("format") == FORMAT):
        raise ValueError(
            f"{name!r} is a skops file but not an sklift model file (written by save_model)"
        )
    version = header.get("format_version")
    if not isinstance(version, int) or isinstance(version, bool) or version < 1:
        raise ValueError(
            f"{name!r} is damaged: its format version is {version!r} "
            f"({type(version).__name__}), not a positive integer"
        )
    if version > FORMAT_VERSION:
        raise ValueError(
            f"{name!r} has model format version {version}, newer than this sklift "
            f"{__version__} reads (version {FORMAT_VERSION}): upgrade sklift"
        )
    if "estimator" not in header:
        raise ValueError(f"{name!r} holds no estimator")
    versions = header.get("versions")
    saved = versions.get("sklift") if isinstance(versions, dict) else None
    if isinstance(saved, str) and saved != __version__:
        warnings.warn(
            f"{name!r} was saved with sklift {saved}; this is sklift {__version__}: "
            "check its predictions",
            UserWarning,
            stacklevel=2,
        )
    model = header["estimator"]
    try:
        _restore(model, type(model).__name__, set())
    except RecursionError as exc:
        raise ValueError(f"{name!r}: the saved estimator is nested too deeply") from exc
    return model
