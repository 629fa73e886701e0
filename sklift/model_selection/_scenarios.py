"""The paper's experiments: every viewing scenario and model, its Table 1.

Sarkar et al. (2021) egocentrically align triangulated 3D poses, split them into a camera
view's two coordinates and the depth to infer (four scenarios), z-score inputs and targets,
and compare a frame-wise residual MLP with a temporal convolution model over 10 shuffled
80/20 splits (chunks of the temporal window for the temporal model, single frames for the
linear one), reporting MPJPE in z-units.
"""

from __future__ import annotations

import numbers
import time
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike
from sklearn.utils._param_validation import validate_params
from sklearn.utils.parallel import Parallel, delayed
from tqdm.auto import tqdm

from sklift.lifting import make_view_lifter
from sklift.lifting._presets import lifter_params as preset_lifter_params
from sklift.lifting._presets import lifter_window
from sklift.model_selection._forward import ForwardSplit
from sklift.model_selection._scenario_fit import _run_split, _scenario_data
from sklift.model_selection._scenario_result import ScenarioResult
from sklift.model_selection._scenario_settings import ScenarioSettings
from sklift.model_selection._split import BlockShuffleSplit, ChunkShuffleSplit
from sklift.preprocessing import (
    as_poses,
)
from sklift.utils import (
    check_groups,
    check_keypoint_indices,
    sequence_ids,
)

__all__ = ["evaluate_scenarios"]


def _paper_chunks(
    models: Iterable[str], windows: dict[str, int], chunk_size: int | None
) -> dict[str, int]:
    """The paper protocol's chunk size per model: the window (temporal), 1 (linear), or given."""
    chunks: dict[str, int] = {}
    for model in models:
        chunk = int(chunk_size) if chunk_size is not None else windows[model]
        chunks[model] = 1 if model == "linear" and chunk_size is None else chunk
    return chunks


def _windows(run: ScenarioSettings) -> dict[str, int]:
    """The receptive field (frames) of each model's lifter: its window, 1 for a linear one."""
    windows: dict[str, int] = {}
    for model in run.models:
        est = make_view_lifter("xy", model, preset=run.preset, **run._model_params(model))
        windows[model] = lifter_window(est) or 1
    return windows


def protocol_requirements(settings: ScenarioSettings) -> tuple[int, int, str]:
    """What :func:`evaluate_scenarios` needs for ``settings``: its repeats and frames.

    Parameters
    ----------
    settings : ScenarioSettings
        The settings of the evaluation (its protocol, models, preset, lifter parameters,
        repeats, test size and chunks).

    Returns
    -------
    n_splits : int
        The repeats.
    n_frames : int
        The frames one sequence needs for every split of the protocol.
    why : str
        What those frames hold, for a message.

    Examples
    --------
    >>> from sklift.model_selection import ScenarioSettings
    >>> from sklift.model_selection._scenarios import protocol_requirements
    >>> protocol_requirements(ScenarioSettings(protocol="forward", preset="small"))[:2]
    (2, 16)
    """
    windows = _windows(settings)
    n_splits = settings._repeats()
    needed, why = _frames_needed(
        settings.protocol,
        windows,
        n_splits=n_splits,
        test_size=settings.test_size,
        chunk_size=settings.chunk_size,
    )
    return n_splits, needed, why


def _frames_needed(
    protocol: str,
    windows: dict[str, int],
    *,
    n_splits: int,
    test_size: float | int,
    chunk_size: int | None = None,
) -> tuple[int, str]:
    """``(n, why)``: the frames one sequence needs for ``protocol``'s splits, and what they hold.

    ``windows`` maps each model to its receptive field.  From ``n`` frames on, every length
    works (the forward protocol's stretches round down, so a few shorter lengths may too).
    """
    gap = max(windows.values())
    if protocol == "forward":  # ForwardSplit checks n_splits, test_size and gap
        cv = ForwardSplit(n_splits, test_size=test_size, gap=gap)
        return cv.min_frames(), (
            f"{n_splits} forward test stretches of test_size={test_size}, a gap of the "
            f"receptive field ({gap} frames) and a training frame"
        )
    if protocol == "blocked":
        test_size = BlockShuffleSplit(n_splits, test_size=test_size, gap=gap)._validate()[3]
        # One block, as the protocol takes for so few frames: block >= 1, and a train frame
        # beside the block and its two gaps (n - floor(test_size * n) never decreases).
        bound = int(np.ceil((2 * gap + 1) / (1.0 - test_size) + 1.0 / test_size)) + 2
        n = np.arange(1, bound + 1)
        block = (test_size * n).astype(int)
        fits = (block >= 1) & (n - block - 2 * gap >= 1)
        return int(n[np.argmax(fits)]), (
            f"a test block of test_size={test_size} of the frames with a gap of the receptive "
            f"field ({gap} frames) on each side, and a training frame"
        )
    # paper: at least 2 chunks per model, one of them in the train set.
    ChunkShuffleSplit(1, n_splits, test_size=test_size)._validate()
    if isinstance(test_size, numbers.Integral):
        n_chunks = max(2, int(test_size) + 1)
    else:  # ceil(test_size * n_chunks) < n_chunks
        n_chunks = max(2, int(np.ceil(1.0 / (1.0 - test_size) - 1e-9)))
    chunks = _paper_chunks(list(windows), windows, chunk_size)
    model = max(chunks, key=chunks.get)  # type: ignore[arg-type]
    return (n_chunks - 1) * chunks[model] + 1, (
        f"{n_chunks} chunks of {chunks[model]} frame(s) for the {model} model, one of them "
        "in the test set"
    )


@validate_params(
    {"settings": [ScenarioSettings, None]},
    prefer_skip_nested_validation=True,
)
def evaluate_scenarios(
    poses: pd.DataFrame | ArrayLike,
    keypoints: Sequence[str] | None = None,
    *,
    groups: ArrayLike | None = None,
    truth: pd.DataFrame | ArrayLike | None = None,
    settings: ScenarioSettings | None = None,
    n_jobs: int | None = None,
    verbose: int = 1,
    **params: Any,
) -> ScenarioResult:
    """Evaluate :class:`~sklift.lifting.ViewLifter` on every viewing scenario: the paper's Table 1.

    For each scenario and model, :func:`~sklift.lifting.make_view_lifter` makes the lifter
    and :func:`evaluate_lifter` fits it and scores the 3D poses it returns on ``n_splits``
    train/test splits.  The inputs are the view's 2D coordinates
    (:func:`~sklift.lifting.view_coordinates`: floor ``x, y`` for the bottom view, body-frame
    coordinates for a side view), the targets the 3D poses (arena frame for the bottom view,
    body frame for a side view).  Each repeat's network starts from its own seed (drawn from
    ``random_state``), as the paper's runs start from new random weights.

    Three protocols:

    - ``"paper"``: Sarkar et al. (2021): shuffled 80/20 splits of :class:`ChunkShuffleSplit`,
      chunks of the temporal window for the temporal model (test frames never see train
      frames as context) and single frames (``chunk_size=1``) for the linear one.  Every test
      frame sits next to train frames (at 50-100 Hz nearly the same pose), which flatters.
      ``chunk_size`` gives every model the same chunks.
    - ``"blocked"``: :class:`BlockShuffleSplit`: ``test_size`` of the frames held out as two
      contiguous blocks (one if two would be shorter than 10 windows each), with a gap of the
      largest receptive field on each side, at new random positions in every repeat; with
      several sequences, whole sequences held out.  The same splits for every model.  This
      is how a model does on a stretch of recording it did not train near.
    - ``"forward"``: :class:`ForwardSplit`: the model trains on the earlier frames and is
      tested on a later stretch (``test_size`` of the frames), after a gap of the largest
      receptive field, as a lab lifts the recordings it makes after training; split ``i``
      tests on the ``i``-th of the last ``n_splits`` stretches and trains on everything
      before it but the gap (expanding training sets).  With several sequences, each is
      split in time so.  The same splits for every model.  No test frame comes before a
      training frame: judge models on it.

    The settings (scenarios, models, protocol, preset, repeats, chunks, test size, seed,
    alignment keypoints, selected keypoints, lifter parameters) are those of
    :class:`ScenarioSettings`, each described there; give them as ``settings``, as keywords,
    or both (a keyword overrides the same setting of ``settings``).

    Parameters
    ----------
    poses : DataFrame or array-like of shape (n_frames, n_keypoints, 3) or (n_frames, n_keypoints * 3)
        Triangulated 3D poses in mm, z up, rows in time order.
    keypoints : list of str, default=None
        Keypoint names (default the DataFrame's).
    groups : array-like of shape (n_frames,), default=None
        Sequence id per frame (several recordings); chunks, blocks and windows stay within one.
    truth : array-like of the shape of ``poses``, default=None
        Other 3D poses of the same frames to measure the test predictions against as well,
        e.g. the simulator's ground truth when ``poses`` are triangulated from simulated
        detections (the lifters train on, and are first scored against, ``poses``, as in the
        paper).  A side view's truth is aligned with the heading of ``poses``.  The column
        ``test_error_truth`` holds the MPJPE (mm) of the lifted 3D poses against them.
    settings : ScenarioSettings, default=None
        The experiment's settings; None is the defaults of :class:`ScenarioSettings` (every
        scenario, both models, the paper protocol, the quick preset).  To run several
        protocols, call once per protocol (``settings.replace(protocol="blocked")``; the
        command line's ``sklift evaluate --protocol all`` does).
    n_jobs : int, default=None
        Fits in parallel (joblib processes over scenarios, models and splits).
    verbose : int, default=1
        1: a progress bar of the fits with an ETA (tqdm, on stderr); 0: quiet.
    **params
        Settings by name, over ``settings``: any field of :class:`ScenarioSettings`
        (``evaluate_scenarios(poses, keypoints, protocol="blocked", n_splits=3)``).

    Returns
    -------
    result : ScenarioResult
        ``result.splits``: one row per fit, columns ``scenario``, ``model``, ``split``,
        ``protocol``, ``chunk_size`` (``"paper"``) or ``block_size`` and ``gap``
        (``"blocked"``) or ``gap`` (``"forward"``), ``train_loss_z`` (the last epoch's
        training loss, dropout on: the paper's "train"), ``train_error_z``, ``test_error_z`` (MPJPE of the depth in z-units,
        the space of the loss; train rows in evaluation mode), ``train_error``,
        ``test_error`` (MPJPE of the 3D poses in mm), ``test_error_mean_pose`` (mm, the
        baseline of predicting the train frames' mean depth, under every protocol),
        ``fit_time``, ``score_time``,
        ``n_train``, ``n_test``.  ``result.table()`` and ``result.to_markdown()`` give the
        paper-style table.

    Raises
    ------
    TypeError
        For a keyword that is not a setting (the message lists the settings).
    ValueError
        For an unknown protocol, scenario, model or preset, or when the splits do not fit
        the data (the message says how many frames the protocol needs).

    See Also
    --------
    ScenarioSettings : The settings.
    PAPER_TABLE : The paper's numbers.
    window_sweep : The paper's Fig. 6.

    Notes
    -----
    For every view the 3D error in mm equals the mean absolute error of the lifted depth: the
    view's two coordinates are returned as given.

    Examples
    --------
    Real mouse (origin: github.com/talmolab/stac-mjx, BSD-3-Clause), tiny settings:

    >>> from sklift.datasets import load_mouse3d
    >>> from sklift.model_selection import evaluate_scenarios
    >>> mouse = load_mouse3d()
    >>> result = evaluate_scenarios(mouse.poses[:300], mouse.keypoints, scenarios=("xy",),
    ...                             preset="small", select=["Nose", "Ear_L", "Ear_R", "Tail_0"],
    ...                             verbose=0)
    >>> result.table().shape
    (1, 4)
    >>> result.splits[["scenario", "model", "chunk_size"]].drop_duplicates().values.tolist()
    [['xy', 'linear', 1], ['xy', 'temporal', 9]]

    The same settings as an object, changed for a second protocol:

    >>> from sklift.model_selection import ScenarioSettings
    >>> settings = ScenarioSettings(scenarios="xy", models="linear", preset="small",
    ...                             select=["Nose", "Ear_L", "Ear_R", "Tail_0"])
    >>> blocked = evaluate_scenarios(mouse.poses[:300], mouse.keypoints, verbose=0,
    ...                              settings=settings.replace(protocol="blocked"))
    >>> blocked.protocol["protocol"], blocked.protocol["n_splits"]
    ('blocked', 2)
    """
    run = ScenarioSettings.check(params, base=settings, caller="evaluate_scenarios")
    data = _read_poses(poses, keypoints, truth, run.select, groups)
    rng = np.random.RandomState(run.random_state)
    split_seed = int(rng.randint(0, 2**31 - 1))
    seeds = rng.randint(0, 2**31 - 1, size=run._repeats())
    windows = _windows(run)
    _check_enough_frames(run, windows, data)
    cvs, meta_cv = _splitters(run, windows, data, split_seed)
    tasks = _tasks(run, data, cvs, meta_cv, seeds)
    start = time.time()
    rows = _run_tasks(tasks, data.groups, n_jobs=n_jobs, verbose=verbose, protocol=run.protocol)
    info = _run_info(run, meta_cv, data, time.time() - start)
    return ScenarioResult(pd.DataFrame(rows), protocol=info)


@dataclass(frozen=True)
class _Poses:
    """The poses of an evaluation: (n_frames, n_keypoints, 3) arrays, names, index, sequences."""

    poses: np.ndarray
    truth: np.ndarray | None
    keypoints: list[str]
    index: pd.Index
    groups: np.ndarray | None

    @property
    def n_frames(self) -> int:
        return self.poses.shape[0]


def _read_poses(poses: Any, keypoints: Any, truth: Any, select: Any, groups: Any) -> _Poses:
    """The poses (and truth) of :func:`evaluate_scenarios`, checked, the selected keypoints."""
    P, kps, _, _, index = as_poses(poses, 3, keypoints, who="evaluate_scenarios")
    T = None
    if truth is not None:
        T = as_poses(truth, 3, kps, who="evaluate_scenarios (truth)")[0]
        if T.shape != P.shape:
            raise ValueError(
                f"truth must have the shape of poses, {P.shape}, as (n_frames, n_keypoints, 3); "
                f"got {T.shape}."
            )
    if select is not None:
        select = [select] if isinstance(select, str) else list(select)
        idx = np.atleast_1d(check_keypoint_indices(select, kps))
        P, T, kps = P[:, idx], None if T is None else T[:, idx], [kps[i] for i in idx]
    if index is None:
        index = pd.RangeIndex(P.shape[0], name="frame")
    groups = None if groups is None else check_groups(groups, P.shape[0])
    return _Poses(P, T, kps, index, groups)


def _check_enough_frames(run: ScenarioSettings, windows: dict[str, int], data: _Poses) -> None:
    """One sequence: say how many frames the protocol needs, not what a splitter lacks."""
    if len(np.unique(sequence_ids(pd.Series(0, index=data.index), data.groups))) != 1:
        return
    needed, why = _frames_needed(
        run.protocol,
        windows,
        n_splits=run._repeats(),
        test_size=run.test_size,
        chunk_size=run.chunk_size,
    )
    if data.n_frames < needed:
        raise ValueError(
            f"evaluate_scenarios with protocol={run.protocol!r} needs at least {needed} frames "
            f"({why}); the poses have {data.n_frames}."
        )


def _splitters(
    run: ScenarioSettings, windows: dict[str, int], data: _Poses, split_seed: int
) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
    """``({model: splitter}, {model: what the split rows say of it})`` of the protocol."""
    if run.protocol == "paper":
        chunks = _paper_chunks(run.models, windows, run.chunk_size)
        cvs = {
            model: ChunkShuffleSplit(
                chunk, n_splits=run._repeats(), test_size=run.test_size, random_state=split_seed
            )
            for model, chunk in chunks.items()
        }
        return cvs, {model: {"chunk_size": chunk} for model, chunk in chunks.items()}
    # A gap of the largest receptive field: no training window reaches a test frame.
    gap = max(windows.values())
    if run.protocol == "forward":
        cv = ForwardSplit(run._repeats(), test_size=run.test_size, gap=gap)
        meta = {"gap": gap}
    else:
        n_test = int(run.test_size * data.n_frames)
        n_blocks = 2 if n_test >= 2 * 10 * gap else 1
        cv = BlockShuffleSplit(
            run._repeats(),
            test_size=run.test_size,
            n_blocks=n_blocks,
            gap=gap,
            random_state=split_seed,
        )
        block = cv.block_size(np.empty((data.n_frames, 0)), data.groups)
        if block and block < 10 * gap:
            warnings.warn(
                f"The blocked protocol's test block of {block} frames is shorter than 10 "
                f"windows of {gap} frames: too few frames for a long held-out stretch.",
                UserWarning,
                stacklevel=4,  # the caller, above validate_params' wrapper
            )
        meta = {"block_size": block, "gap": gap}
    return dict.fromkeys(run.models, cv), {model: dict(meta) for model in run.models}


def _tasks(
    run: ScenarioSettings,
    data: _Poses,
    cvs: dict[str, Any],
    meta_cv: dict[str, dict[str, Any]],
    seeds: np.ndarray,
) -> list[tuple[Any, ...]]:
    """Every fit to run: ``(estimator, X, Y, cv, train, test, seed, meta, truth)`` each."""
    tasks = []
    for scenario in run.scenarios:
        X, Y, Y_truth = _scenario_data(
            data.poses,
            data.keypoints,
            data.index,
            scenario,
            run.nose,
            run.tail,
            data.groups,
            data.truth,
        )
        for model in run.models:
            params = run._model_params(model)
            est = make_view_lifter(
                scenario, model, preset=run.preset, nose=run.nose, tail=run.tail, **params
            )
            # The scores need no return_std: one fit per split instead of two (the model kept
            # is the same either way, see ViewLifter's calibration_fraction).
            est.set_params(calibration_fraction=0.0)
            if "verbose" not in params:
                est.set_params(lifter__verbose=0)  # one bar, evaluate_scenarios' own, not one a fit
            cv = cvs[model]
            for i, (train, test) in enumerate(cv.split(X, groups=data.groups)):
                meta = {
                    "scenario": scenario,
                    "model": model,
                    "split": i,
                    "protocol": run.protocol,
                    **meta_cv[model],
                }
                tasks.append((est, X, Y, cv, train, test, int(seeds[i]), meta, Y_truth))
    return tasks


def _run_tasks(
    tasks: list[tuple[Any, ...]],
    groups: np.ndarray | None,
    *,
    n_jobs: int | None,
    verbose: int,
    protocol: str,
) -> list[dict[str, Any]]:
    """The split rows of every task, fitted in parallel, with one progress bar."""
    results = Parallel(n_jobs=n_jobs, return_as="generator")(
        delayed(_run_split)(est, X, Y, groups, cv, train, test, seed, meta, Y_truth)
        for est, X, Y, cv, train, test, seed, meta, Y_truth in tasks
    )
    return list(
        tqdm(
            results,
            total=len(tasks),
            desc=f"evaluate_scenarios ({protocol})",
            unit="fit",
            disable=not verbose,
            mininterval=1.0,
        )
    )


def _run_info(
    run: ScenarioSettings,
    meta_cv: dict[str, dict[str, Any]],
    data: _Poses,
    wall_time: float,
) -> dict[str, Any]:
    """``ScenarioResult.protocol``: what was run, on what, with which lifters."""
    models = run.models
    chunks = {m: meta_cv[m]["chunk_size"] for m in models} if run.protocol == "paper" else None
    lifters = {m: preset_lifter_params(m, run.preset, **run._model_params(m)) for m in models}
    return {
        "protocol": run.protocol,
        "preset": run.preset,
        "scenarios": list(run.scenarios),
        "models": list(models),
        "n_splits": int(run._repeats()),
        "test_size": run.test_size,
        "splits": {m: meta_cv[m] for m in models},
        **({"chunk_size": chunks} if chunks is not None else {}),
        "random_state": run.random_state,
        "lifters": lifters,
        "n_frames": int(data.n_frames),
        "keypoints": data.keypoints,
        "wall_time_s": round(wall_time, 1),
        "estimator": "sklift.lifting.ViewLifter (make_view_lifter), end to end",
        "scaling": "PoseScaler per feature on the aligned 2D inputs and on the depth targets",
        "metric": "MPJPE of the lifted 3D poses (mm; equals the depth's mean absolute error), "
        "and of the depth in z-units",
    }
