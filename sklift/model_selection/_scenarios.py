"""The paper's experiments: every viewing scenario and model, its Table 1.

Sarkar et al. (2021) egocentrically align triangulated 3D poses, split them into a camera
view's two coordinates and the depth to infer (four scenarios), z-score inputs and targets,
and compare a frame-wise residual MLP with a temporal convolution model over 10 shuffled
80/20 splits (chunks of the temporal window for the temporal model, single frames for the
linear one), reporting MPJPE in z-units.
"""

from __future__ import annotations

import time

import numpy as np
import pandas as pd
from sklearn.base import clone
from sklearn.compose import TransformedTargetRegressor
from sklearn.pipeline import Pipeline
from sklearn.utils.parallel import Parallel, delayed

from sklift.lifting._data import _lifting_data
from sklift.lifting._presets import (
    _MODELS,
    _check_model,
    _check_preset,
    _lifter_params,
    _window_of,
    make_lifter,
)
from sklift.metrics._scorer import get_scorer
from sklift.model_selection._evaluate import evaluate_lifter
from sklift.model_selection._split import ChunkShuffleSplit

__all__ = ["PAPER_TABLE", "ScenarioResult", "evaluate_scenarios"]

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

_MODEL_LABELS = {"linear": "Linear", "temporal": "Temporal"}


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
