"""The paper's experiments in a few lines: lifting data, standard lifters, scenario table, window sweep.

Sarkar et al. (2021) egocentrically align triangulated 3D poses, split them into a camera
view's two coordinates and the depth to infer (four scenarios), z-score inputs and targets,
and compare a frame-wise residual MLP with a temporal convolution model over 10 shuffled
80/20 splits (chunks of the temporal window for the temporal model, single frames for the
linear one), reporting MPJPE in z-units; a sweep of the temporal window finds 135 best.
"""

from __future__ import annotations

import numbers
import time

import numpy as np
import pandas as pd
import sklearn
from sklearn.base import clone
from sklearn.compose import TransformedTargetRegressor
from sklearn.model_selection import GridSearchCV
from sklearn.pipeline import Pipeline
from sklearn.utils.parallel import Parallel, delayed

from sklift.metrics._pose import mpjpe
from sklift.metrics._scorer import _SequenceScorer, get_scorer
from sklift.model_selection._evaluate import (
    _request_groups,
    _target_space,
    _to_target_space,
    evaluate_lifter,
)
from sklift.model_selection._split import ChunkShuffleSplit
from sklift.nn import LinearLifter, TemporalConvLifter
from sklift.preprocessing import PoseScaler, align_egocentric, split_view
from sklift.preprocessing._common import as_poses
from sklift.preprocessing._egocentric import _apply as _apply_alignment
from sklift.utils import check_keypoint_indices

__all__ = [
    "PAPER_TABLE",
    "PRESETS",
    "ScenarioResult",
    "evaluate_scenarios",
    "make_lifter",
    "make_lifting_data",
    "window_sweep",
]

_MODELS = ("linear", "temporal")

PRESETS = {
    "paper": {
        "linear": {
            "hidden_size": 1024,
            "n_blocks": 2,
            "dropout": 0.25,
            "max_epochs": 150,
            "batch_size": 64,
            "lr": 1e-3,
            "lr_decay": 0.95,
        },
        "temporal": {
            "window": 135,
            "channels": 1024,
            "dropout": 0.25,
            "max_epochs": 150,
            "batch_size": 1024,
            "lr": 1e-3,
            "lr_decay": 0.95,
        },
        "n_splits": 10,
    },
    "quick": {
        "linear": {
            "hidden_size": 256,
            "n_blocks": 2,
            "dropout": 0.25,
            "max_epochs": 20,
            "batch_size": 64,
            "lr": 1e-3,
            "lr_decay": 0.95,
        },
        "temporal": {
            "window": 9,
            "channels": 256,
            "dropout": 0.25,
            "max_epochs": 20,
            "batch_size": 64,
            "lr": 1e-3,
            "lr_decay": 0.95,
        },
        "n_splits": 3,
    },
    "small": {
        "linear": {
            "hidden_size": 16,
            "n_blocks": 1,
            "dropout": 0.1,
            "max_epochs": 2,
            "batch_size": 32,
            "lr": 1e-3,
            "lr_decay": 0.95,
            "num_threads": 1,
        },
        "temporal": {
            "window": 9,
            "channels": 16,
            "dropout": 0.1,
            "max_epochs": 2,
            "batch_size": 32,
            "lr": 1e-3,
            "lr_decay": 0.95,
            "num_threads": 1,
        },
        "n_splits": 2,
    },
}
"""Lifter settings of each preset of :func:`make_lifter`, and its number of repeated splits.

``"paper"``: Sarkar et al. (2021), a GPU job; ``"quick"``: a few minutes on 2 CPU cores;
``"small"``: seconds, for tests, doctests and smoke runs.  See :func:`make_lifter`.
"""

_SCENARIO_LABELS = {
    "xy": "(x,y)->z",
    "xz": "(x,z)->y",
    "xz45": "(x,z)->y 45deg",
    "zy": "(z,y)->x",
}

PAPER_TABLE = pd.DataFrame(
    [
        ("xy", "linear", 4.17, 1.519, 1.47, 0.031),
        ("xy", "temporal", 0.72, 0.008, 0.46, 0.006),
        ("xz", "linear", 3.40, 0.482, 1.34, 0.064),
        ("xz", "temporal", 1.01, 0.005, 0.89, 0.007),
        ("xz45", "linear", 3.17, 0.519, 0.99, 0.037),
        ("xz45", "temporal", 0.61, 0.006, 0.45, 0.003),
        ("zy", "linear", 3.18, 0.337, 1.21, 0.025),
        ("zy", "temporal", 0.69, 0.003, 0.53, 0.004),
    ],
    columns=["scenario", "model", "train_mean", "train_std", "test_mean", "test_std"],
).set_index(["scenario", "model"])
"""Table 1 of Sarkar et al. (2021): MPJPE in z-units, mean and std over 10 shuffled 80/20 runs.

Their "train" error is the training loss (dropout and batch norm in training mode), which is why
it is above the test error.
"""

# Columns whose every value is within this fraction of the poses' largest coordinate of zero
# are rounding noise of the alignment, made exactly zero.
_ZERO_RTOL = 1e-9

_MODEL_LABELS = {"linear": "Linear", "temporal": "Temporal"}

_NOSE_NAMES = ("nose", "snout", "nosetip", "nose_tip")
_TAIL_NAMES = ("tailbase", "tail_base", "tail_0", "tail0", "tailroot", "tail_root", "tail")


# ------------------------------------------------------------------------------ data
def _find_keypoint(value, keypoints, candidates, param):
    if value is not None:
        return value
    lookup = {k.lower(): k for k in keypoints}
    for name in candidates:
        if name in lookup:
            return lookup[name]
    shown = keypoints if len(keypoints) <= 12 else [*keypoints[:12], "..."]
    raise ValueError(
        f"make_lifting_data could not find the {param} keypoint: none of {list(candidates)} "
        f"(any case) is among the keypoints {shown}. Pass {param}='<name>'."
    )


def make_lifting_data(
    poses,
    keypoints=None,
    *,
    scenario="xy",
    nose=None,
    tail=None,
    center="midpoint",
    select=None,
    groups=None,
):
    """Make the inputs and targets of a lifting scenario from 3D poses, as in the paper.

    The poses are aligned egocentrically (:func:`~sklift.preprocessing.align_egocentric`:
    the tail base -> nose heading along +x, the body centre at x = y = 0, z untouched), then
    split into the scenario's two view coordinates and the depth to infer
    (:func:`~sklift.preprocessing.split_view`, :data:`~sklift.preprocessing.SCENARIOS`).

    Parameters
    ----------
    poses : DataFrame or array-like of shape (n_frames, n_keypoints, 3) or (n_frames, n_keypoints * 3)
        3D poses in mm, z up, rows in time order (a DataFrame's columns ``Nose_x, ...`` name
        the keypoints).  NaN passes through (the lifters need complete frames: fill gaps first).
    keypoints : list of str, default=None
        Keypoint names; default the DataFrame's names.
    scenario : str, default="xy"
        A key of :data:`~sklift.preprocessing.SCENARIOS` (``"xy"``, ``"xz"``, ``"xz45"``,
        ``"zy"``) or an ordered pair of axes.
    nose, tail : str or int, default=None
        The keypoints that give the heading.  None looks for a nose named ``nose``, ``snout``
        or ``nose_tip``, and a tail base named ``tailbase``, ``tail_base``, ``Tail_0``,
        ``tail_root`` or ``tail`` (any case), and raises a ValueError when none is found.
    center : "midpoint", str, int or list, default="midpoint"
        The body centre moved to the origin (see :func:`~sklift.preprocessing.align_egocentric`).
    select : list of str, default=None
        Keypoints to keep, in this order, after the alignment (which may use others); None
        keeps all.
    groups : array-like of shape (n_frames,), default=None
        Sequence id per frame; a missing heading is never carried across sequences.

    Returns
    -------
    X : DataFrame of shape (n_frames, n_keypoints * 2)
        The view's coordinates, keypoint-major (``Nose_x, Nose_y, ...`` for ``"xy"``).
    y : DataFrame of shape (n_frames, n_keypoints)
        The depth to infer (``Nose_z, ...`` for ``"xy"``; for ``"xz45"`` the columns name the
        rotated frame's coordinates).

        A column that the alignment makes zero (the nose's and the tail base's ``y`` with the
        midpoint centre: ``Nose_y`` of ``X`` for ``"xy"``, of ``y`` for ``"xz"``) is exactly
        zero, not rounding noise (within ``1e-9`` of the largest coordinate), so that z-scoring
        leaves it constant instead of scaling the noise to unit variance.

    Raises
    ------
    ValueError
        If the nose or tail base cannot be found, or a selected keypoint is unknown.

    See Also
    --------
    make_lifter : The standard lifter for these data.
    evaluate_scenarios : Every scenario and model, the paper's table.

    Examples
    --------
    Real mouse (origin: github.com/talmolab/stac-mjx, BSD-3-Clause):

    >>> from sklift.datasets import load_mouse3d
    >>> from sklift.model_selection import make_lifting_data
    >>> mouse = load_mouse3d()
    >>> X, y = make_lifting_data(mouse.poses, mouse.keypoints, scenario="xy",
    ...                          select=["Nose", "Ear_L", "Ear_R", "Tail_0"])
    >>> X.shape, y.shape
    ((3600, 8), (3600, 4))
    >>> list(X.columns[:4]), list(y.columns[:2])
    (['Nose_x', 'Nose_y', 'Ear_L_x', 'Ear_L_y'], ['Nose_z', 'Ear_L_z'])
    >>> bool((X["Nose_x"] > 0).all() and abs(X["Nose_y"]).max() < 1e-9)
    True
    """
    X, y, _ = _lifting_data(poses, keypoints, scenario, nose, tail, center, select, groups)
    return X, y


def _lifting_data(poses, keypoints, scenario, nose, tail, center, select, groups, truth=None):
    """:func:`make_lifting_data`, and ``truth`` aligned with the heading and centre of ``poses``."""
    P, kps, _, _, index = as_poses(poses, 3, keypoints, who="make_lifting_data")
    nose = _find_keypoint(nose, kps, _NOSE_NAMES, "nose")
    tail = _find_keypoint(tail, kps, _TAIL_NAMES, "tail")
    aligned, heading, offset = align_egocentric(
        P, nose=nose, tail=tail, center=center, keypoints=kps, groups=groups
    )
    if truth is not None:
        T = as_poses(truth, 3, kps, who="make_lifting_data (truth)")[0]
        if T.shape != P.shape:
            raise ValueError(
                f"truth must have the shape of poses, {P.shape}, as (n_frames, n_keypoints, 3); "
                f"got {T.shape}."
            )
        truth = _apply_alignment(T, heading, offset)
    if select is not None:
        if isinstance(select, str):
            select = [select]
        idx = np.atleast_1d(check_keypoint_indices(list(select), kps))
        aligned = aligned[:, idx]
        truth = None if truth is None else truth[:, idx]
        kps = [kps[i] for i in idx]
    X, y = split_view(aligned, scenario, keypoints=kps)
    # Coordinates that the alignment makes zero (the nose's and tail base's y with the midpoint
    # centre) come out as rounding noise of ~1e-14 mm; a z-scoring would blow that noise up to
    # unit variance, so they are made exactly zero (constant, left unscaled).
    tiny = _ZERO_RTOL * max(1.0, float(np.nanmax(np.abs(aligned), initial=0.0)))
    for frame in (X, y):
        zero = (frame.abs() <= tiny).all(axis=0).to_numpy()
        frame.iloc[:, np.flatnonzero(zero)] = 0.0
    y_truth = None if truth is None else split_view(truth, scenario, keypoints=kps)[1]
    if index is not None:
        for frame in (X, y, y_truth):
            if frame is not None:
                frame.index = index
    return X, y, y_truth


# ----------------------------------------------------------------------------- model
def _check_model(model):
    if model not in _MODELS:
        raise ValueError(f"model must be one of {list(_MODELS)}, got {model!r}.")
    return model


def _check_preset(preset):
    if preset not in PRESETS:
        raise ValueError(f"preset must be one of {sorted(PRESETS)}, got {preset!r}.")
    return PRESETS[preset]


def _lifter_params(model, preset, window=None, **params):
    settings = dict(_check_preset(preset)[_check_model(model)])
    if window is not None:
        if model != "temporal":
            raise ValueError("window is a parameter of the temporal model only.")
        settings["window"] = window
    settings.setdefault("n_dims_target", 1)
    settings.update(params)
    return settings


def make_lifter(model="temporal", *, preset="quick", window=None, random_state=None, **params):
    """Make the paper's standard lifting pipeline: z-scored inputs and targets around a lifter.

    Returns ``TransformedTargetRegressor(regressor=Pipeline([("scale", PoseScaler()),
    ("lift", lifter)]), transformer=PoseScaler())``: the inputs are z-scored per feature in the
    pipeline and the targets by the target transformer, as in Sarkar et al. (2021) ("mean
    centered and z-scored values"), so the network's MPJPE loss is in z-units while
    ``predict`` returns mm.  Grid-search the lifter's parameters as ``regressor__lift__<name>``.

    ======================== =========== ============= ============ ===========
    preset, model            width       window        epochs       batch
    ======================== =========== ============= ============ ===========
    ``"paper"`` linear       1024, 2 bl. (1 frame)     150          64
    ``"paper"`` temporal     1024        135 (3,3,3,5) 150          1024
    ``"quick"`` linear       256, 2 bl.  (1 frame)     20           64
    ``"quick"`` temporal     256         9 (3,3)       20           64
    ``"small"`` linear       16, 1 bl.   (1 frame)     2            32
    ``"small"`` temporal     16          9 (3,3)       2            32
    ======================== =========== ============= ============ ===========

    All use Adam at lr 1e-3 decayed 0.95 per epoch, the MPJPE loss and batch-norm momentum
    decay; dropout 0.25 (0.1 for ``"small"``).  ``"paper"`` is a GPU job (about 15 million
    parameters at window 135; hours for the whole table); its batch of 1024 windows suits the
    paper's hour-long recording, for a few thousand frames pass a smaller ``batch_size``.
    ``"quick"`` runs on 2 CPU cores: one width (256) for both models, 20 epochs, and the window
    that ``benchmarks/window_sweep.py --quick`` finds best on the bundled mouse with fixed
    chunks (9: lower than 27 in 5 of 6 paired splits, than 81 in 6 of 6); a fit on 3000 frames
    takes 5 to 15 s on one core.  ``"small"`` is for tests and doctests: one torch thread, well
    under a second per fit, no accuracy.  ``PRESETS`` holds the numbers.

    Parameters
    ----------
    model : {"temporal", "linear"}, default="temporal"
        :class:`~sklift.nn.TemporalConvLifter` or :class:`~sklift.nn.LinearLifter`.
    preset : {"quick", "paper", "small"}, default="quick"
        The settings above.
    window : int, default=None
        Temporal window (odd, small prime factors) instead of the preset's; temporal only.
    random_state : int, RandomState instance or None, default=None
        The lifter's seed (weights, shuffling, dropout).
    **params
        Other lifter parameters, overriding the preset's (``device="cuda"``, ``max_epochs=50``,
        ``num_threads=1``, ...).  ``n_dims_target`` defaults to 1 (a depth per keypoint).

    Returns
    -------
    estimator : TransformedTargetRegressor
        Unfitted; clone it, fit it with ``groups``, grid-search it.

    Raises
    ------
    ValueError
        For an unknown model or preset, or a window for the linear model.

    See Also
    --------
    make_lifting_data : The inputs and targets.
    evaluate_scenarios : The paper's table with these lifters.
    sklift.preprocessing.PoseScaler : The z-scoring.

    Examples
    --------
    >>> import numpy as np
    >>> from sklift.model_selection import make_lifter
    >>> lifter = make_lifter("temporal", preset="small", random_state=0)
    >>> lifter.get_params()["regressor__lift__window"]
    9
    >>> t = np.linspace(0, 20, 200)
    >>> X = np.stack([np.sin(t), np.cos(t)], axis=1)
    >>> y = 50 + 10 * np.sin(t + 0.5)[:, None]
    >>> lifter.fit(X, y).predict(X).shape
    (200, 1)
    """
    settings = _lifter_params(model, preset, window, **params)
    cls = TemporalConvLifter if model == "temporal" else LinearLifter
    lifter = cls(random_state=random_state, **settings)
    return TransformedTargetRegressor(
        regressor=Pipeline([("scale", PoseScaler()), ("lift", lifter)]),
        transformer=PoseScaler(n_dims=1),
    )


def _window_of(estimator):
    params = estimator.get_params(deep=True)
    for key in ("regressor__lift__window", "lift__window", "window"):
        if isinstance(params.get(key), numbers.Integral):
            return int(params[key])
    return None


# ------------------------------------------------------------------------- scenarios
class _OneSplit:
    """Split ``i`` of a :class:`ChunkShuffleSplit`, with its chunk ids (one evaluate_lifter run)."""

    def __init__(self, cv, train, test):
        self.cv = cv
        self.train = train
        self.test = test

    def get_n_splits(self, X=None, y=None, groups=None):
        return 1

    def split(self, X=None, y=None, groups=None):
        yield self.train, self.test

    def chunk_ids(self, X, groups=None):
        return self.cv.chunk_ids(X, groups)

    def __repr__(self):
        return f"one split of {self.cv!r}"


def _final_train_loss(estimator):
    """The last epoch's training loss (train mode, z-units) of a fitted standard pipeline."""
    inner = estimator
    if isinstance(inner, TransformedTargetRegressor):
        inner = inner.regressor_
    if isinstance(inner, Pipeline):
        inner = inner[-1]
    net = getattr(inner, "net_", None)
    if net is None or not len(net.history):
        return np.nan
    return float(net.history[-1, "train_loss"])


def _run_split(estimator, X, y, groups, cv, train, test, seed, meta, y_truth=None):
    estimator = clone(estimator)
    if seed is not None:
        names = [k for k in estimator.get_params(deep=True) if k.endswith("random_state")]
        estimator.set_params(**dict.fromkeys(names, seed))
    result = evaluate_lifter(
        estimator,
        X,
        y,
        groups=groups,
        cv=_OneSplit(cv, train, test),
        return_train_score=True,
        return_estimator=True,
    )
    row = {**meta, **result.splits.iloc[0].drop("split").to_dict()}
    fitted = result.estimators[0]
    row["train_loss_z"] = _final_train_loss(fitted)
    if y_truth is not None:
        chunk = cv.chunk_ids(X, groups)[test]
        X_test, truth_test = X.iloc[test], y_truth.iloc[test]
        scorer = get_scorer("mpjpe", n_dims=1)
        row["test_error_truth"] = -float(scorer(fitted, X_test, truth_test, groups=chunk))
    row["n_train"] = len(train)
    row["n_test"] = len(test)
    return row


def _format(mean, std, digits):
    if not np.isfinite(mean):
        return "n/a"
    if not np.isfinite(std):
        return f"{mean:.{digits}f}"
    return f"{mean:.{digits}f} ± {std:.{digits}f}"


class ScenarioResult:
    """The result of :func:`evaluate_scenarios`: every split of every scenario and model.

    Parameters
    ----------
    splits : DataFrame
        One row per (scenario, model, split); see :func:`evaluate_scenarios` for the columns.
    protocol : dict
        How the numbers were made (preset, lifter settings, chunk sizes, splits, timings).

    Attributes
    ----------
    splits : DataFrame
        As given.
    summary : DataFrame
        Mean and std (``ddof=1``) over the splits of each error column, indexed by
        ``(scenario, model)``, columns ``(column, "mean" | "std")``.
    protocol : dict
        As given.

    See Also
    --------
    evaluate_scenarios : Makes this result.
    PAPER_TABLE : The paper's numbers.

    Examples
    --------
    >>> import pandas as pd
    >>> from sklift.model_selection import ScenarioResult
    >>> splits = pd.DataFrame({"scenario": ["xy"] * 2, "model": ["linear"] * 2,
    ...                        "split": [0, 1], "train_loss_z": [0.5, 0.7],
    ...                        "test_error_z": [0.3, 0.5], "test_error": [3.0, 5.0]})
    >>> print(ScenarioResult(splits, protocol={}).to_markdown(units=("z",)))
    | Scenario | Linear train (z) | Linear test (z) |
    | --- | --- | --- |
    | (x,y)->z | 0.600 ± 0.141 | 0.400 ± 0.141 |
    """

    _ERRORS = (
        "train_loss_z",
        "train_error_z",
        "test_error_z",
        "train_error",
        "test_error",
        "test_error_truth",
        "fit_time",
    )

    def __init__(self, splits, *, protocol):
        self.splits = splits
        self.protocol = protocol
        cols = [c for c in self._ERRORS if c in splits.columns]
        grouped = splits.groupby(["scenario", "model"], sort=False)[cols]
        self.summary = pd.concat({"mean": grouped.mean(), "std": grouped.std()}, axis=1)
        self.summary = self.summary.swaplevel(axis=1)[
            [(c, s) for c in cols for s in ("mean", "std")]
        ]

    def __repr__(self):
        n = len(self.splits)
        return f"ScenarioResult: {n} fit(s)\n{self.table().to_string()}"

    def _columns_for(self, train, units):
        suffix = "_z" if units == "z" else ""
        train_col = {"loss": "train_loss_z", "eval": f"train_error{suffix}"}[train]
        if train == "loss" and units != "z":
            train_col = None  # the training loss exists in z-units only
        return train_col, f"test_error{suffix}"

    def table(self, units="z", *, train="loss", digits=None):
        """The paper-style table: one row per scenario, train and test ``mean ± std`` per model.

        Parameters
        ----------
        units : {"z", "mm"}, default="z"
            z-units (the paper's) or mm.
        train : {"loss", "eval"}, default="loss"
            ``"loss"``: the last epoch's training loss (dropout and batch norm in training
            mode), the paper's "Train" (z-units only); ``"eval"``: the train rows predicted as
            the test rows are (in evaluation mode).
        digits : int, default=None
            Decimals; default 3 for z-units, 2 for mm.

        Returns
        -------
        table : DataFrame of str
            Index: the scenarios (``"(x,y)->z"``, ...); columns ``(model, "Train" | "Test")``.
        """
        if units not in ("z", "mm"):
            raise ValueError(f"units must be 'z' or 'mm', got {units!r}.")
        if train not in ("loss", "eval"):
            raise ValueError(f"train must be 'loss' or 'eval', got {train!r}.")
        digits = (3 if units == "z" else 2) if digits is None else digits
        train_col, test_col = self._columns_for(train, units)
        scenarios = list(dict.fromkeys(self.splits["scenario"]))
        models = list(dict.fromkeys(self.splits["model"]))
        data = {}
        for model in models:
            for label, col in (("Train", train_col), ("Test", test_col)):
                cells = []
                for scenario in scenarios:
                    key = (scenario, model)
                    if col is None or col not in self.summary or key not in self.summary.index:
                        cells.append("n/a")
                        continue
                    row = self.summary.loc[key]
                    cells.append(_format(row[(col, "mean")], row[(col, "std")], digits))
                data[(model, label)] = cells
        index = pd.Index([_SCENARIO_LABELS.get(s, s) for s in scenarios], name="scenario")
        return pd.DataFrame(data, index=index)

    def to_markdown(self, units=("z", "mm"), *, train="loss", reference=None, truth=True):
        """The table as Markdown: per model, train and test in each of ``units``.

        Parameters
        ----------
        units : sequence of {"z", "mm"}, default=("z", "mm")
            The units to show, in this order.
        train : {"loss", "eval"}, default="loss"
            See :meth:`table`.  With ``"loss"`` there is no train column in mm.
        reference : DataFrame, default=None
            Numbers to show beside ours, like :data:`PAPER_TABLE` (columns ``train_mean``,
            ``train_std``, ``test_mean``, ``test_std``, indexed by ``(scenario, model)``,
            z-units).
        truth : bool, default=True
            Also show the test error against the ``truth`` poses, when measured.

        Returns
        -------
        markdown : str
            A Markdown table, one row per scenario and, per model and unit, the train and
            test MPJPE as ``mean ± std`` over the splits (``n/a`` where not measured).
        """
        if isinstance(units, str):
            units = (units,)
        scenarios = list(dict.fromkeys(self.splits["scenario"]))
        models = list(dict.fromkeys(self.splits["model"]))
        header = ["Scenario"]
        columns = []
        for model in models:
            name = _MODEL_LABELS.get(model, model)
            for unit in units:
                digits = 3 if unit == "z" else 2
                train_col, test_col = self._columns_for(train, unit)
                if train_col is not None:
                    header.append(f"{name} train ({unit})")
                    columns.append((model, train_col, digits))
                header.append(f"{name} test ({unit})")
                columns.append((model, test_col, digits))
                truth_col = test_col.replace("test_error", "test_error_truth")
                if truth and truth_col in self.summary:
                    header.append(f"{name} test vs truth ({unit})")
                    columns.append((model, truth_col, digits))
            if reference is not None and any((sc, model) in reference.index for sc in scenarios):
                header.append(f"{name} paper train / test (z)")
                columns.append((model, "reference", None))
        lines = ["| " + " | ".join(header) + " |", "|" + " --- |" * len(header)]
        for scenario in scenarios:
            cells = [_SCENARIO_LABELS.get(scenario, scenario)]
            for model, col, digits in columns:
                key = (scenario, model)
                if col == "reference":
                    if key in reference.index:
                        r = reference.loc[key]
                        cells.append(
                            f"{_format(r['train_mean'], r['train_std'], 2)} / "
                            f"{_format(r['test_mean'], r['test_std'], 2)}"
                        )
                    else:
                        cells.append("n/a")
                elif key in self.summary.index and col in self.summary:
                    row = self.summary.loc[key]
                    cells.append(_format(row[(col, "mean")], row[(col, "std")], digits))
                else:
                    cells.append("n/a")
            lines.append("| " + " | ".join(cells) + " |")
        return "\n".join(lines)

    def to_dict(self):
        """Everything as plain Python objects, for JSON.

        Returns
        -------
        result : dict
            ``protocol``, ``splits`` (a list of row dicts) and ``summary`` (a list of
            ``{scenario, model, <column>_mean, <column>_std}``).
        """
        summary = self.summary.copy()
        summary.columns = [f"{c}_{s}" for c, s in summary.columns]
        return {
            "protocol": self.protocol,
            "splits": self.splits.to_dict(orient="records"),
            "summary": summary.reset_index().to_dict(orient="records"),
        }


def evaluate_scenarios(
    poses,
    keypoints=None,
    *,
    scenarios=("xy", "xz", "xz45", "zy"),
    models=("linear", "temporal"),
    preset="quick",
    n_splits=None,
    chunk_size=None,
    test_size=0.2,
    random_state=0,
    groups=None,
    nose=None,
    tail=None,
    select=None,
    truth=None,
    lifter_params=None,
    n_jobs=None,
    verbose=0,
):
    """Evaluate lifters on every viewing scenario with the paper's protocol: its Table 1.

    For each scenario, :func:`make_lifting_data` makes the inputs and depth targets; for each
    model, :func:`make_lifter` makes the z-scored pipeline, and :func:`evaluate_lifter` fits and
    scores it on ``n_splits`` shuffled 80/20 splits of :class:`ChunkShuffleSplit`: chunks of the
    temporal window for the temporal model (test frames never see train frames as context) and
    single frames (``chunk_size=1``) for the linear one, as Sarkar et al. (2021).  Every model
    of a scenario sees the same split at the same repeat where the chunk sizes agree; each
    repeat's network starts from its own seed (drawn from ``random_state``), as the paper's
    runs start from new random weights.

    A per-frame shuffle puts each test frame between train frames a frame (at 50 Hz, 20 ms)
    away, which are nearly the same pose; chunks of the window do not.  Pass ``chunk_size`` to
    give every model the same chunks, a like-for-like comparison.

    Parameters
    ----------
    poses : DataFrame or array-like of shape (n_frames, n_keypoints, 3) or (n_frames, n_keypoints * 3)
        Triangulated 3D poses in mm, z up, rows in time order.
    keypoints : list of str, default=None
        Keypoint names (default the DataFrame's).
    scenarios : sequence of str, default=("xy", "xz", "xz45", "zy")
        Keys of :data:`~sklift.preprocessing.SCENARIOS`.
    models : sequence of {"linear", "temporal"}, default=("linear", "temporal")
        The lifters.
    preset : {"quick", "paper", "small"}, default="quick"
        Lifter settings (see :func:`make_lifter`).
    n_splits : int, default=None
        Repeats; None takes the preset's (paper 10, quick 3, small 2).
    chunk_size : int, default=None
        None: the paper's protocol (the window for the temporal model, 1 for the linear one);
        an int: these chunks for every model.
    test_size : float, default=0.2
        Fraction of the chunks in the test set.
    random_state : int, default=0
        Seeds the splits and the networks; the same int gives the same table (on the same
        hardware and thread count).
    groups : array-like of shape (n_frames,), default=None
        Sequence id per frame (several recordings); chunks and windows stay within one.
    nose : str or int, default=None
        The nose keypoint (name or index), which gives the heading with ``tail``; None looks
        for a keypoint named like a nose (see :func:`make_lifting_data`).
    tail : str or int, default=None
        The tail-base keypoint (name or index); None looks for one named like a tail base
        (see :func:`make_lifting_data`).
    select : list of str, default=None
        Keypoints to lift, in this order, after the alignment (which may use others); None
        keeps all.
    truth : array-like of the shape of ``poses``, default=None
        Other 3D poses of the same frames to measure the test predictions against as well, e.g.
        the simulator's ground truth when ``poses`` are triangulated from simulated detections
        (the lifters train on, and are first scored against, ``poses``, as in the paper).
        They are aligned with the heading and centre of ``poses`` and split as the scenario;
        the column ``test_error_truth`` holds the MPJPE (mm) of the predicted depth against
        them.
    lifter_params : dict, default=None
        Lifter parameters overriding the preset's: ``{"temporal": {...}, "linear": {...}}``,
        or one dict for every model (``{"device": "cuda"}``).
    n_jobs : int, default=None
        Fits in parallel (joblib processes over scenarios, models and splits).
    verbose : int, default=0
        Verbosity of joblib's progress messages (0: none; higher: more).

    Returns
    -------
    result : ScenarioResult
        ``result.splits``: one row per fit, columns ``scenario``, ``model``, ``split``,
        ``chunk_size``, ``train_loss_z`` (the last epoch's training loss, in training mode:
        the paper's "train"), ``train_error_z``, ``test_error_z`` (MPJPE in z-units, the
        space of the loss), ``train_error``, ``test_error`` (MPJPE of the depth in mm),
        ``fit_time``, ``score_time``, ``n_train``, ``n_test``.  ``result.table()`` and
        ``result.to_markdown()`` give the paper-style table.

    See Also
    --------
    PAPER_TABLE : The paper's numbers.
    window_sweep : The paper's Fig. 6.

    Examples
    --------
    Real mouse (origin: github.com/talmolab/stac-mjx, BSD-3-Clause), tiny settings:

    >>> from sklift.datasets import load_mouse3d
    >>> from sklift.model_selection import evaluate_scenarios
    >>> mouse = load_mouse3d()
    >>> result = evaluate_scenarios(mouse.poses[:300], mouse.keypoints, scenarios=("xy",),
    ...                             preset="small", select=["Nose", "Ear_L", "Ear_R", "Tail_0"])
    >>> result.table().shape
    (1, 4)
    >>> result.splits[["scenario", "model", "chunk_size"]].drop_duplicates().values.tolist()
    [['xy', 'linear', 1], ['xy', 'temporal', 9]]
    """
    settings = _check_preset(preset)
    scenarios = [scenarios] if isinstance(scenarios, str) else list(scenarios)
    models = [models] if isinstance(models, str) else list(models)
    for model in models:
        _check_model(model)
    if not scenarios or not models:
        raise ValueError("evaluate_scenarios needs at least one scenario and one model.")
    n_splits = settings["n_splits"] if n_splits is None else n_splits
    lifter_params = dict(lifter_params or {})
    if lifter_params and not set(lifter_params) <= set(_MODELS):
        lifter_params = dict.fromkeys(_MODELS, lifter_params)

    rng = np.random.RandomState(random_state)
    split_seed = int(rng.randint(0, 2**31 - 1))
    seeds = rng.randint(0, 2**31 - 1, size=n_splits)

    estimators, chunks = {}, {}
    for model in models:
        est = make_lifter(model, preset=preset, **lifter_params.get(model, {}))
        estimators[model] = est
        if chunk_size is not None:
            chunks[model] = int(chunk_size)
        elif model == "temporal":
            chunks[model] = _window_of(est)
        else:
            chunks[model] = 1

    tasks = []
    for scenario in scenarios:
        X, y, y_truth = _lifting_data(
            poses, keypoints, scenario, nose, tail, "midpoint", select, groups, truth
        )
        for model in models:
            cv = ChunkShuffleSplit(
                chunks[model], n_splits=n_splits, test_size=test_size, random_state=split_seed
            )
            for i, (train, test) in enumerate(cv.split(X, groups=groups)):
                meta = {
                    "scenario": scenario,
                    "model": model,
                    "split": i,
                    "chunk_size": chunks[model],
                }
                tasks.append(
                    (estimators[model], X, y, cv, train, test, int(seeds[i]), meta, y_truth)
                )

    start = time.time()
    rows = Parallel(n_jobs=n_jobs, verbose=verbose)(
        delayed(_run_split)(est, X, y, groups, cv, train, test, seed, meta, y_truth)
        for est, X, y, cv, train, test, seed, meta, y_truth in tasks
    )
    splits = pd.DataFrame(rows)
    protocol = {
        "preset": preset,
        "scenarios": scenarios,
        "models": models,
        "n_splits": int(n_splits),
        "test_size": test_size,
        "chunk_size": chunks,
        "random_state": random_state,
        "lifters": {m: _lifter_params(m, preset, **lifter_params.get(m, {})) for m in models},
        "n_frames": int(len(X)),
        "keypoints": [c.rsplit("_", 1)[0] for c in y.columns],
        "wall_time_s": round(time.time() - start, 1),
        "scaling": "PoseScaler per feature on inputs (Pipeline) and targets (TransformedTargetRegressor)",
        "metric": "MPJPE of the depth (mean absolute error per keypoint), z-units and mm",
    }
    return ScenarioResult(splits, protocol=protocol)


# ------------------------------------------------------------------------ window sweep
class _TargetSpaceScorer(_SequenceScorer):
    """MPJPE measured in a TransformedTargetRegressor's target space (z-units for a scaler)."""

    def _score(self, method_caller, estimator, X, y_true, **kwargs):
        space = _target_space(estimator)
        if space is None:
            return super()._score(method_caller, estimator, X, y_true, **kwargs)
        regressor, transformer, head = space
        Xt = X if head is None else head.transform(X)
        z = _to_target_space(transformer, y_true)
        return super()._score(None, regressor, Xt, z, **kwargs)


def _window_param(estimator):
    names = [k for k in estimator.get_params(deep=True) if k.rsplit("__", 1)[-1] == "window"]
    if len(names) != 1:
        raise ValueError(
            f"window_sweep needs an estimator with exactly one 'window' parameter (at any "
            f"depth); found {names or 'none'}."
        )
    return names[0]


def window_sweep(
    X,
    y,
    *,
    windows=(1, 3, 9, 27, 81, 135, 243),
    cv=None,
    preset="quick",
    estimator=None,
    groups=None,
    chunk_size=None,
    n_splits=None,
    random_state=0,
    n_jobs=None,
    verbose=0,
    **params,
):
    """Test error of the temporal model against its window, chunked splits (the paper's Fig. 6).

    A :class:`~sklearn.model_selection.GridSearchCV` over the window parameter
    (``regressor__lift__window`` of :func:`make_lifter`'s pipeline) with a
    :class:`ChunkShuffleSplit` whose chunks are the same for every window, so each window is
    scored on the same splits; the chunk ids are routed as the ``groups`` of ``fit`` and of
    the scorers (metadata routing), so no test frame sees train frames as context.

    The chunk size is fixed across windows: by default the largest window.  The paper ties the
    chunk to the window (chunks of 135 at window 135); with chunks that change with the window
    a small window's test frames would sit close to train frames and look better than they
    are.  Windows longer than the chunk only see edge padding beyond it.

    Parameters
    ----------
    X : array-like of shape (n_frames, n_features)
        Inputs (e.g. from :func:`make_lifting_data`), rows in time order.
    y : DataFrame or array-like of shape (n_frames, n_targets)
        Depth targets, one per keypoint.
    windows : sequence of int, default=(1, 3, 9, 27, 81, 135, 243)
        Odd windows with small prime factors (1 is a frame-wise model).
    cv : int or ChunkShuffleSplit, default=None
        None: ``ChunkShuffleSplit(chunk_size, n_splits, test_size=0.2,
        random_state=random_state)``; an int: that many splits.
    preset : {"quick", "paper", "small"}, default="quick"
        Lifter settings of :func:`make_lifter` (the window is swept).
    estimator : estimator, default=None
        Another estimator with one ``window`` parameter at some depth, instead of
        ``make_lifter("temporal", preset=preset, **params)``.
    groups : array-like of shape (n_frames,), default=None
        Sequence id per frame.
    chunk_size : int, default=None
        Frames per chunk; None: ``max(windows)``.
    n_splits : int, default=None
        Repeats; None takes the preset's.
    random_state : int, default=0
        Seeds the splits and the network (the same initial seed in every split).
    n_jobs : int, default=None
        GridSearchCV's parallel fits.
    verbose : int, default=0
        GridSearchCV's verbosity.
    **params
        Lifter parameters overriding the preset's (e.g. ``max_epochs=10``).

    Returns
    -------
    sweep : DataFrame
        Indexed by ``window``: ``test_error_z_mean``, ``test_error_z_std``,
        ``test_error_mean``, ``test_error_std`` (MPJPE in z-units and in mm, std with
        ``ddof=1`` over the splits), ``train_error_z_mean``, ``train_error_z_std`` (train rows
        in evaluation mode), ``fit_time`` (mean seconds per fit), ``chunk_size``,
        ``n_splits``.  ``sweep.attrs["cv_results"]`` holds GridSearchCV's ``cv_results_``.

    See Also
    --------
    sklift.plotting.plot_window_sweep : Plots it.
    evaluate_scenarios : The table at one window.

    Examples
    --------
    >>> from sklift.datasets import load_mouse3d
    >>> from sklift.model_selection import make_lifting_data, window_sweep
    >>> mouse = load_mouse3d()   # origin: github.com/talmolab/stac-mjx, BSD-3-Clause
    >>> X, y = make_lifting_data(mouse.poses[:300], mouse.keypoints,
    ...                          select=["Nose", "Ear_L", "Ear_R", "Tail_0"])
    >>> sweep = window_sweep(X, y, windows=(1, 3), preset="small")
    >>> sweep.index.tolist(), int(sweep["chunk_size"].iloc[0])
    ([1, 3], 3)
    >>> bool((sweep["test_error_z_mean"] > 0).all())
    True
    """
    windows = [int(w) for w in windows]
    if not windows:
        raise ValueError("window_sweep needs at least one window.")
    settings = _check_preset(preset)
    n_splits = settings["n_splits"] if n_splits is None else n_splits
    if estimator is None:
        estimator = make_lifter("temporal", preset=preset, random_state=random_state, **params)
    elif params:
        raise ValueError("Give lifter parameters on the estimator, not as **params.")
    name = _window_param(estimator)
    if cv is None or (isinstance(cv, numbers.Integral) and not isinstance(cv, bool)):
        cv = ChunkShuffleSplit(
            max(windows) if chunk_size is None else int(chunk_size),
            n_splits=n_splits if cv is None else int(cv),
            test_size=0.2,
            random_state=random_state,
        )
    elif not isinstance(cv, ChunkShuffleSplit):
        raise ValueError(
            f"window_sweep needs a ChunkShuffleSplit (or an int), got {cv!r}: only chunked splits "
            "keep each test frame's context out of the train set."
        )
    # The chunk ids as sequence ids: the splitter cuts each into one chunk again (the same
    # splits as with the original groups), and fit and predict treat each chunk on its own.
    chunk = cv.chunk_ids(X, groups)
    scoring = {
        "mm": get_scorer("mpjpe", n_dims=1),
        "z": _TargetSpaceScorer(mpjpe, -1, {"n_dims": 1}),
    }
    search = GridSearchCV(
        _request_groups(estimator),
        {name: windows},
        scoring=scoring,
        cv=cv,
        refit=False,
        return_train_score=True,
        n_jobs=n_jobs,
        verbose=verbose,
        error_score="raise",
    )
    with sklearn.config_context(enable_metadata_routing=True):
        search.fit(X, y, groups=chunk)
    res = search.cv_results_
    n = cv.get_n_splits()

    def per_split(key):
        return np.stack([-np.asarray(res[f"split{i}_{key}"], dtype=float) for i in range(n)], 1)

    test_z, test_mm, train_z = per_split("test_z"), per_split("test_mm"), per_split("train_z")
    ddof = 1 if n > 1 else 0
    sweep = pd.DataFrame(
        {
            "test_error_z_mean": test_z.mean(1),
            "test_error_z_std": test_z.std(1, ddof=ddof),
            "test_error_mean": test_mm.mean(1),
            "test_error_std": test_mm.std(1, ddof=ddof),
            "train_error_z_mean": train_z.mean(1),
            "train_error_z_std": train_z.std(1, ddof=ddof),
            "fit_time": np.asarray(res["mean_fit_time"], dtype=float),
            "chunk_size": cv.chunk_size,
            "n_splits": n,
        },
        index=pd.Index([int(p[name]) for p in res["params"]], name="window"),
    )
    sweep.attrs["cv_results"] = res
    return sweep
