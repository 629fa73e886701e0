"""The settings of :func:`evaluate_scenarios`, spelled once.

:class:`ScenarioSettings` holds every setting of the paper's experiment (what is run, under
which protocol, with which lifters and seeds), its default and what it may be
(``_parameter_constraints``); :func:`evaluate_scenarios` takes a settings object or the same
keywords, and ``sklift evaluate`` builds one from its options.
"""

from __future__ import annotations

import dataclasses
import numbers
from typing import Any, ClassVar

from sklearn.utils._param_validation import Interval

from sklift.lifting._presets import MODELS, check_model, check_preset
from sklift.preprocessing import SCENARIOS
from sklift.utils._settings import SettingsMixin

__all__ = ["PROTOCOLS", "ScenarioSettings"]

PROTOCOLS = ("paper", "blocked", "forward")

# The forward protocol's splits are consecutive test stretches of ``test_size`` of the frames:
# 3 of 20 % take 60 % of them, so it takes at most this many, whatever the preset's repeats.
_FORWARD_MAX_SPLITS = 3


def _default_n_splits(protocol: str, preset_n_splits: int) -> int:
    """The repeats of ``protocol`` when ``n_splits`` is None: the preset's (forward: at most 3)."""
    if protocol == "forward":
        return min(int(preset_n_splits), _FORWARD_MAX_SPLITS)
    return int(preset_n_splits)


def _as_tuple(value: Any) -> tuple[Any, ...]:
    """One name as a 1-tuple, a sequence of names as a tuple."""
    return (value,) if isinstance(value, str) else tuple(value)


@dataclasses.dataclass(frozen=True)
class ScenarioSettings(SettingsMixin):
    """The settings of :func:`evaluate_scenarios`, in one frozen object.

    What :func:`evaluate_scenarios` takes besides the data and the machine (``n_jobs``,
    ``verbose``), as ``settings`` or as keywords of the same names; ``sklift evaluate`` builds
    one from its options.  The protocols are described in :func:`evaluate_scenarios`.

    Parameters
    ----------
    scenarios : str or sequence of str, default=("xy", "xz", "xz45", "zy")
        Keys of :data:`~sklift.preprocessing.SCENARIOS`; kept as a tuple.
    models : str or sequence of {"linear", "temporal"}, default=("linear", "temporal")
        The lifters; kept as a tuple.
    protocol : {"paper", "blocked", "forward"}, default="paper"
        The splits.  To run several, make one settings object per protocol
        (``settings.replace(protocol="blocked")``).
    preset : {"quick", "paper", "small"}, default="quick"
        Lifter settings (see :func:`~sklift.lifting.make_lifter`).
    n_splits : int, default=None
        Repeats; None takes the preset's (paper 10, quick 3, small 2), at most 3 for
        ``"forward"`` (its test stretches follow each other: ``n_splits * test_size`` of the
        frames are tested on).
    chunk_size : int, default=None
        ``"paper"`` protocol: None for the paper's chunks (the window for the temporal model,
        1 for the linear one); an int: these chunks for every model.
    test_size : float or int, default=0.2
        Fraction of the chunks (``"paper"``) or frames (``"blocked"``) in the test set, or
        of the frames in each split's test stretch (``"forward"``, an int: frames).
    random_state : int, default=0
        Seeds the splits and the networks; the same int gives the same table (on the same
        hardware and thread count).
    nose : str or int, default=None
        The nose keypoint (name or index), which gives the heading with ``tail``; None looks
        for a keypoint named like a nose (see :func:`~sklift.lifting.make_lifting_data`).
    tail : str or int, default=None
        The tail-base keypoint (name or index); None looks for one named like a tail base.
    select : str or list of str, default=None
        Keypoints to lift, in this order (they must include the nose and the tail base, from
        which the lifter aligns the view); None keeps all.
    lifter_params : dict, default=None
        Lifter parameters overriding the preset's: ``{"temporal": {...}, "linear": {...}}``,
        or one dict for every model (``{"device": "cuda"}``).

    See Also
    --------
    evaluate_scenarios : Runs the experiment these settings describe.

    Examples
    --------
    >>> from sklift.model_selection import ScenarioSettings
    >>> settings = ScenarioSettings(scenarios="xy", preset="small")
    >>> settings.scenarios, settings.models
    (('xy',), ('linear', 'temporal'))
    >>> settings.replace(protocol="blocked").protocol
    'blocked'
    """

    scenarios: Any = ("xy", "xz", "xz45", "zy")
    models: Any = ("linear", "temporal")
    protocol: str = "paper"
    preset: str = "quick"
    n_splits: int | None = None
    chunk_size: int | None = None
    test_size: float | int = 0.2
    random_state: int | None = 0
    nose: str | int | None = None
    tail: str | int | None = None
    select: Any = None
    lifter_params: dict[str, Any] | None = None

    _method: ClassVar[str] = "evaluate_scenarios"
    # The names (scenario, model, protocol, preset) are checked in __post_init__, with
    # messages that list the choices.
    _parameter_constraints: ClassVar[dict] = {
        "scenarios": [str, "array-like"],
        "models": [str, "array-like"],
        "protocol": [str],
        "preset": [str],
        "n_splits": [Interval(numbers.Integral, 1, None, closed="left"), None],
        "chunk_size": [Interval(numbers.Integral, 1, None, closed="left"), None],
        "test_size": [
            Interval(numbers.Real, 0, 1, closed="neither"),
            Interval(numbers.Integral, 1, None, closed="left"),
        ],
        "random_state": [Interval(numbers.Integral, 0, 2**32 - 1, closed="both"), None],
        "nose": [str, numbers.Integral, None],
        "tail": [str, numbers.Integral, None],
        "select": [str, "array-like", None],
        "lifter_params": [dict, None],
    }

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "scenarios", _as_tuple(self.scenarios))
        object.__setattr__(self, "models", _as_tuple(self.models))
        if self.protocol not in PROTOCOLS:
            raise ValueError(
                f"protocol must be 'paper', 'blocked' or 'forward', got {self.protocol!r}; to "
                "run several, call evaluate_scenarios once per protocol."
            )
        check_preset(self.preset)
        if not self.scenarios or not self.models:
            raise ValueError("evaluate_scenarios needs at least one scenario and one model.")
        bad = [s for s in self.scenarios if not isinstance(s, str) or s not in SCENARIOS]
        if bad:
            raise ValueError(f"unknown scenario(s) {bad}; choose among {list(SCENARIOS)}.")
        for model in self.models:
            check_model(model)

    def _repeats(self) -> int:
        """``n_splits``, or the protocol's default for the preset when it is None."""
        if self.n_splits is not None:
            return int(self.n_splits)
        return _default_n_splits(self.protocol, check_preset(self.preset)["n_splits"])

    def _model_params(self, model: str) -> dict[str, Any]:
        """The lifter parameters of ``model``: its dict of ``lifter_params``, or the one dict."""
        params = dict(self.lifter_params or {})
        if params and not set(params) <= set(MODELS):
            return params
        return dict(params.get(model) or {})
