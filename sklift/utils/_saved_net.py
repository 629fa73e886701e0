"""A lifter's skorch net as plain values and arrays, and back: what a model file stores of it.

:class:`_SavedNet` keeps a fitted net's settings (plain values only), its torch module's
weights as arrays and its history; it rebuilds the net from modules named in a fixed table, so
nothing a file names is ever imported or called.
"""

from __future__ import annotations

import importlib
import warnings

import numpy as np

from sklift.utils._model_trust import _qualname

__all__ = []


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
