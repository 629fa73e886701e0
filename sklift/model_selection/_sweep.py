"""The paper's window sweep (its Fig. 6): test error of the temporal model against its window."""

from __future__ import annotations

import numbers
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd
import sklearn
from numpy.typing import ArrayLike
from sklearn.model_selection import GridSearchCV
from tqdm.auto import tqdm

from sklift.lifting import make_lifter
from sklift.lifting._presets import check_preset
from sklift.metrics import SequenceScorer, get_scorer, mpjpe
from sklift.model_selection._evaluate import _request_groups, _target_space, _to_target_space
from sklift.model_selection._split import ChunkShuffleSplit

__all__ = ["window_sweep"]


class _TargetSpaceScorer(SequenceScorer):
    """MPJPE measured in a TransformedTargetRegressor's target space (z-units for a scaler)."""

    def _score(
        self, method_caller: Any, estimator: Any, X: Any, y_true: Any, **kwargs: Any
    ) -> float:
        space = _target_space(estimator)
        if space is None:
            return super()._score(method_caller, estimator, X, y_true, **kwargs)
        regressor, transformer, head = space
        Xt = X if head is None else head.transform(X)
        z = _to_target_space(transformer, y_true)
        return super()._score(None, regressor, Xt, z, **kwargs)


def _concat_results(parts: list[dict[str, Any]]) -> dict[str, Any]:
    """The ``cv_results_`` of several searches, one window each, as one dict."""
    keys = [k for k in parts[0] if not k.startswith("rank_")]
    out: dict[str, Any] = {}
    for key in keys:
        if key == "params":
            out[key] = [p for part in parts for p in part[key]]
        else:
            out[key] = np.ma.concatenate([np.ma.asarray(part[key]) for part in parts])
    return out


def _window_param(estimator: Any) -> str:
    names = [k for k in estimator.get_params(deep=True) if k.rsplit("__", 1)[-1] == "window"]
    if len(names) != 1:
        raise ValueError(
            f"window_sweep needs an estimator with exactly one 'window' parameter (at any "
            f"depth); found {names or 'none'}."
        )
    return names[0]


def window_sweep(
    X: pd.DataFrame | ArrayLike,
    y: pd.DataFrame | ArrayLike,
    *,
    windows: Sequence[int] = (1, 3, 9, 27, 81, 135, 243),
    cv: int | ChunkShuffleSplit | None = None,
    preset: str = "quick",
    estimator: Any = None,
    groups: ArrayLike | None = None,
    random_state: int | np.random.RandomState | None = 0,
    n_jobs: int | None = None,
    verbose: int = 1,
    **params: Any,
) -> pd.DataFrame:
    """Test error of the temporal model against its window, chunked splits (the paper's Fig. 6).

    A :class:`~sklearn.model_selection.GridSearchCV` over the window parameter
    (``regressor__lift__window`` of :func:`make_lifter`'s pipeline) with a
    :class:`ChunkShuffleSplit` whose chunks are the same for every window, so each window is
    scored on the same splits; the chunk ids are routed as the ``groups`` of ``fit`` and of
    the scorers (metadata routing), so no test frame sees train frames as context.

    The chunk size is fixed across windows: by default the largest window.  The paper ties the
    chunk to the window (chunks of 135 at window 135); with chunks that change with the window
    a small window's test frames would sit close to train frames and look better than they
    are.  Windows longer than the chunk only see edge padding beyond it (a warning says so).

    Parameters
    ----------
    X : array-like of shape (n_frames, n_features)
        Inputs (e.g. from :func:`make_lifting_data`), rows in time order.
    y : DataFrame or array-like of shape (n_frames, n_targets)
        Depth targets, one per keypoint.
    windows : sequence of int, default=(1, 3, 9, 27, 81, 135, 243)
        Odd windows with small prime factors (1 is a frame-wise model).
    cv : int or ChunkShuffleSplit, default=None
        The splits, as scikit-learn's ``cv``.  None: the preset's repeats (``n_splits`` of
        :data:`~sklift.lifting.PRESETS`) of ``ChunkShuffleSplit(max(windows),
        test_size=0.2, random_state=random_state)``; an int: that many such splits; a
        :class:`ChunkShuffleSplit`: its chunks and splits (e.g. ``ChunkShuffleSplit(135,
        n_splits=10)`` for chunks other than the largest window).
    preset : {"quick", "paper", "small"}, default="quick"
        Lifter settings of :func:`make_lifter` (the window is swept).
    estimator : estimator, default=None
        Another estimator with one ``window`` parameter at some depth, instead of
        ``make_lifter("temporal", preset=preset, **params)``.
    groups : array-like of shape (n_frames,), default=None
        Sequence id per frame.
    random_state : int, default=0
        Seeds the splits (of ``cv=None`` or an int) and the network (the same initial seed
        in every split).
    n_jobs : int, default=None
        GridSearchCV's parallel fits.
    verbose : int, default=1
        1: a progress bar over the windows with an ETA (tqdm, on stderr); 0: quiet; 2 and
        more: GridSearchCV's messages too.
    **params
        Lifter parameters overriding the preset's (e.g. ``max_epochs=10``).  The chunks and
        repeats are not among them: pass ``cv``.

    Returns
    -------
    sweep : DataFrame
        Indexed by ``window``: ``test_error_z_mean``, ``test_error_z_std``,
        ``test_error_mean``, ``test_error_std`` (MPJPE in z-units and in mm, std with
        ``ddof=1`` over the splits), ``train_error_z_mean``, ``train_error_z_std`` (train rows
        in evaluation mode), ``fit_time`` (mean seconds per fit), ``chunk_size`` and
        ``n_splits`` (those of the splitter).  ``sweep.attrs["cv_results"]`` holds the
        ``cv_results_`` of the GridSearchCV of each window, joined (without the ``rank_*``
        entries).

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

    Chunks of 20 frames, three splits:

    >>> from sklift.model_selection import ChunkShuffleSplit
    >>> cv = ChunkShuffleSplit(20, n_splits=3, random_state=0)
    >>> sweep = window_sweep(X, y, windows=(1, 3), preset="small", cv=cv)
    >>> sweep[["chunk_size", "n_splits"]].iloc[0].tolist()
    [20, 3]
    """
    windows = [int(w) for w in windows]
    if not windows:
        raise ValueError("window_sweep needs at least one window.")
    settings = check_preset(preset)
    old = sorted({"chunk_size", "n_splits"} & set(params))
    if old:
        raise TypeError(
            f"window_sweep no longer takes {' or '.join(f'{k}=' for k in old)}; pass "
            "cv=ChunkShuffleSplit(chunk_size, n_splits=n_splits) (or cv=n_splits for chunks of "
            "the largest window)."
        )
    if estimator is None:
        estimator = make_lifter("temporal", preset=preset, random_state=random_state, **params)
    elif params:
        raise ValueError("Give lifter parameters on the estimator, not as **params.")
    cv = _check_sweep_cv(
        cv, windows=windows, n_splits=settings["n_splits"], random_state=random_state
    )
    search = _WindowSearch(
        estimator=estimator,
        name=_window_param(estimator),
        splits=list(cv.split(X, y, groups)),
        n_jobs=n_jobs,
        verbose=verbose,
    )
    # The chunk ids as sequence ids: the splitter cuts each into one chunk again (the same
    # splits as with the original groups), and fit and predict treat each chunk on its own.
    chunk = cv.chunk_ids(X, groups)
    parts = [
        search.fit(X, y, chunk, window)
        for window in tqdm(windows, desc="window_sweep", unit="window", disable=not verbose)
    ]
    return _sweep_frame(_concat_results(parts), search.name, cv)


def _check_sweep_cv(
    cv: Any, *, windows: list[int], n_splits: int, random_state: Any
) -> ChunkShuffleSplit:
    """The ChunkShuffleSplit of a window sweep: built for None or an int, else checked."""
    if cv is None or (isinstance(cv, numbers.Integral) and not isinstance(cv, bool)):
        if cv is not None and cv < 1:
            raise ValueError(f"window_sweep: an int cv is a number of splits >= 1, got {cv}.")
        return ChunkShuffleSplit(
            max(windows),
            n_splits=n_splits if cv is None else int(cv),
            test_size=0.2,
            random_state=random_state,
        )
    if not isinstance(cv, ChunkShuffleSplit):
        raise ValueError(
            f"window_sweep needs a ChunkShuffleSplit (or an int), got {cv!r}: only chunked splits "
            "keep each test frame's context out of the train set."
        )
    chunk = cv._validate()[0]
    if chunk < max(windows):
        warnings.warn(
            f"window_sweep: the chunks of cv ({chunk} frames) are shorter than the largest "
            f"window ({max(windows)}): windows longer than a chunk see edge padding beyond it, "
            "which makes them look worse than they are.",
            UserWarning,
            stacklevel=3,
        )
    return cv


@dataclass(frozen=True)
class _WindowSearch:
    """One GridSearchCV per window on the same splits (so a bar shows the windows done)."""

    estimator: object
    name: str
    splits: list[tuple[np.ndarray, np.ndarray]]
    n_jobs: int | None
    verbose: int

    def fit(self, X: Any, y: Any, chunk: np.ndarray, window: int) -> dict[str, Any]:
        """The ``cv_results_`` of the search at ``window``, chunk ids routed as ``groups``."""
        scoring = {
            "mm": get_scorer("mpjpe", n_dims=1),
            "z": _TargetSpaceScorer(mpjpe, -1, {"n_dims": 1}),
        }
        search = GridSearchCV(
            _request_groups(self.estimator),
            {self.name: [window]},
            scoring=scoring,
            cv=self.splits,
            refit=False,
            return_train_score=True,
            n_jobs=self.n_jobs,
            verbose=max(0, int(self.verbose) - 1),
            error_score="raise",
        )
        with sklearn.config_context(enable_metadata_routing=True):
            search.fit(X, y, groups=chunk)
        return search.cv_results_


def _sweep_frame(res: dict[str, Any], name: str, cv: ChunkShuffleSplit) -> pd.DataFrame:
    """The sweep's table, one row per window, from the joined ``cv_results_``."""
    n = cv.get_n_splits()

    def per_split(key: str) -> np.ndarray:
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
