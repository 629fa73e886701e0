"""Several animals seen by several cameras: one identity per animal across cameras and time.

Each camera's tracker (DeepLabCut multi-animal, SLEAP) names the animals its own way and swaps
them now and then.  :func:`match_identities` gives every camera's track, in every frame, the
animal it shows, in three steps, each vectorised over frames:

1. **Across cameras.**  A reference camera (per frame, the one that sees the most tracks)
   gives one candidate animal per track.  For every other camera, every pairing of a reference track
   with one of its tracks is triangulated from the two views (one DLT call for all frames and
   pairings) and costs its reprojection error in the two views plus, in every third camera,
   its distance to the nearest of that camera's tracks (a true pairing lands on an animal
   everywhere; a false one, between two animals' lines of sight, lands on none).  scipy's
   ``linear_sum_assignment`` picks the pairings per frame and camera.
2. **Candidates in 3D.**  Each reference track with its matched tracks is triangulated from
   every camera (one DLT call).
3. **Over time.**  Each frame's candidates are assigned to the animals by their distance to
   where each animal was last seen (``linear_sum_assignment`` again), so that an identity
   swap in any camera, the reference included, does not swap the animals.  This is the one
   loop over frames: a few small array operations and one assignment of ``n_animals``
   candidates per frame (``benchmarks/bench_multi_animal.py`` times it).

:func:`triangulate_individuals` then triangulates each animal with :func:`triangulate_dlt`.
"""

from __future__ import annotations

import numbers
import warnings
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd
from scipy.optimize import linear_sum_assignment
from sklearn.utils import Bunch
from sklearn.utils._param_validation import Interval, validate_params

from sklift.triangulation._common import check_cameras
from sklift.triangulation.dlt._estimator import triangulate_dlt
from sklift.triangulation.dlt._settings import DLTSettings

if TYPE_CHECKING:
    from sklift.cameras import Camera

__all__ = ["match_identities", "triangulate_individuals"]

MULTI_LEVELS = ["camera", "individual", "keypoint", "coord"]
_BLOCK = 512  # frames per block of the pairing costs (memory: ~ n_cameras^2 n_tracks^3 per frame)
_FAST = DLTSettings(refine=False, outlier_threshold=None)  # the plain DLT, for candidates


# ----------------------------------------------------------------------------------------------
# Detections in and out
# ----------------------------------------------------------------------------------------------


def _check_frame(
    detections: Any, cameras: list[Camera]
) -> tuple[np.ndarray, list[Camera], dict[str, list[str]], list[str]]:
    """(values (n_frames, n_cameras, n_tracks, n_keypoints, 3), cameras, tracks, keypoints)."""
    if not isinstance(detections, pd.DataFrame):
        raise TypeError(
            "detections must be a DataFrame with column MultiIndex (camera, individual, "
            f"keypoint, coord), as sklift.io.read_detections gives for several animals; got "
            f"{type(detections).__name__}."
        )
    names = list(detections.columns.names)
    if names != MULTI_LEVELS:
        hint = (
            " (one animal: triangulate it with triangulate_dlt)"
            if names == ["camera", "keypoint", "coord"]
            else ""
        )
        raise ValueError(f"detections must have column levels {MULTI_LEVELS}, got {names}{hint}.")
    present = list(dict.fromkeys(detections.columns.get_level_values("camera")))
    calibrated = [c.name for c in cameras]
    unknown = [c for c in present if c not in calibrated]
    if unknown:
        raise ValueError(
            f"detections have camera(s) {unknown} that the calibration lacks; it has {calibrated}."
        )
    cameras = [c for c in cameras if c.name in present]
    if len(cameras) < 2:
        raise ValueError(f"Matching animals needs at least two cameras, got {present}.")
    coords = set(detections.columns.get_level_values("coord"))
    if not {"x", "y"} <= coords:
        raise ValueError(f"detections need coords x and y (and likelihood), got {sorted(coords)}.")
    keypoints = list(dict.fromkeys(detections.columns.get_level_values("keypoint")))
    tracks = {
        c.name: list(dict.fromkeys(detections[c.name].columns.get_level_values(0))) for c in cameras
    }
    n_tracks = max(len(t) for t in tracks.values())
    values = np.full((len(detections), len(cameras), n_tracks, len(keypoints), 3), np.nan)
    for i, cam in enumerate(cameras):  # a loop over cameras
        block = detections[cam.name]
        for j, coord in enumerate(("x", "y", "likelihood")):
            if coord not in coords:  # no likelihood: every point counts
                values[:, i, : len(tracks[cam.name]), :, j] = 1.0
                continue
            cols = pd.MultiIndex.from_product([tracks[cam.name], keypoints, [coord]])
            part = block.reindex(columns=cols).to_numpy(dtype=float)
            values[:, i, : len(tracks[cam.name]), :, j] = part.reshape(
                len(detections), len(tracks[cam.name]), len(keypoints)
            )
    values[..., 2][np.isnan(values[..., :2]).any(axis=-1)] = np.nan
    return values, cameras, tracks, keypoints


def _frame(
    values: np.ndarray,
    cameras: Sequence[str],
    individuals: Sequence[str],
    keypoints: Sequence[str],
    index: pd.Index,
    coords: Sequence[str] = ("x", "y", "likelihood"),
) -> pd.DataFrame:
    columns = pd.MultiIndex.from_product(
        [cameras, individuals, keypoints, list(coords)], names=MULTI_LEVELS
    )
    return pd.DataFrame(values.reshape(len(values), -1), index=index, columns=columns)


# ----------------------------------------------------------------------------------------------
# The three steps
# ----------------------------------------------------------------------------------------------


def _capped_mean(dist: np.ndarray, cap: float, axis: int = -1) -> np.ndarray:
    """Mean over ``axis`` of the distances capped at ``cap``; NaN distances left out."""
    finite = np.isfinite(dist)
    total = np.where(finite, np.minimum(dist, cap), 0.0).sum(axis=axis)
    count = finite.sum(axis=axis)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / count, np.nan)


def _pair_costs(
    values: np.ndarray, cameras: list[Camera], ref: int, threshold: float, cap: float
) -> tuple[np.ndarray, np.ndarray]:
    """Cost of pairing each reference track with each track of each camera, per frame.

    Returns
    -------
    cost : ndarray of shape (n_frames, n_cameras, n_tracks, n_tracks)
        ``cost[f, c, i, j]``: reference track ``i`` with camera ``c``'s track ``j``, px (NaN
        where they share no keypoint seen by both); the reference's own row is NaN.  The
        reprojection error in the two views plus the mean over the other cameras of the
        distance to their nearest track.
    two_view : ndarray of the same shape
        The reprojection error in the two views alone: the gate (an animal another camera
        does not see, or whose track there is lost, must not forbid its pairing).
    """
    n_frames, n_cams, n_tracks, n_kp, _ = values.shape
    cost = np.full((n_frames, n_cams, n_tracks, n_tracks), np.nan)
    two_view = np.full_like(cost, np.nan)
    lik = np.where(values[..., 2] >= threshold, 1.0, np.nan)
    xy = values[..., :2] * lik[..., None]  # points below the threshold are NaN
    for c in range(n_cams):  # a loop over cameras: one DLT call each, for every frame
        if c == ref:
            continue
        pair = np.empty((n_frames, n_tracks, n_tracks, 2, n_kp, 3))
        pair[:, :, :, 0] = values[:, ref, :, None]
        pair[:, :, :, 1] = values[:, c, None, :]
        with warnings.catch_warnings():  # a block may lack a view; the cost says so (NaN)
            warnings.simplefilter("ignore", UserWarning)
            out = triangulate_dlt(
                pair.reshape(-1, 2, n_kp, 3),
                [cameras[ref], cameras[c]],
                settings=_FAST,
                likelihood_threshold=threshold,
            )
        points = out.points.reshape(n_frames, n_tracks, n_tracks, n_kp, 3)
        err = out.reprojection_error.reshape(n_frames, n_tracks, n_tracks, n_kp)
        terms = [_capped_mean(err, cap)]
        two_view[:, c] = terms[0]
        for k in range(n_cams):  # every third camera: the nearest of its tracks
            if k in (ref, c):
                continue
            seen = cameras[k].project(points)  # (n_frames, n_tracks, n_tracks, n_kp, 2)
            gap = np.linalg.norm(seen[:, :, :, None] - xy[:, k, None, None], axis=-1)
            terms.append(np.nanmin(_capped_mean(gap, cap), axis=-1, initial=cap))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # no third camera saw the point
            cost[:, c] = (
                terms[0] + np.nanmean(np.stack(terms[1:]), axis=0) if terms[1:] else terms[0]
            )
    return cost, two_view


def _match_cameras(cost: np.ndarray, two_view: np.ndarray, ref: int, gate: float) -> np.ndarray:
    """``match[f, c, i]``: camera ``c``'s track paired with reference track ``i``, or -1."""
    n_frames, n_cams, n_tracks, _ = cost.shape
    match = np.full((n_frames, n_cams, n_tracks), -1)
    match[:, ref] = np.arange(n_tracks)
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(cost) & (two_view <= gate)
    todo = np.argwhere(ok.any(axis=(2, 3)))
    big = np.where(ok, cost, 1e6)
    for f, c in todo:  # one small assignment per frame and camera
        rows, cols = linear_sum_assignment(big[f, c])
        keep = ok[f, c, rows, cols]
        match[f, c, rows[keep]] = cols[keep]
    return match


def _candidates(
    values: np.ndarray, match: np.ndarray, cameras: list[Camera], threshold: float
) -> np.ndarray:
    """Each reference track with its matched tracks, triangulated: (n_frames, n_tracks, K, 3)."""
    n_frames, n_cams, n_tracks, n_kp, _ = values.shape
    picked = np.take_along_axis(values, np.maximum(match, 0)[..., None, None], axis=2)
    picked[match < 0] = np.nan
    stacked = picked.transpose(0, 2, 1, 3, 4).reshape(-1, n_cams, n_kp, 3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        out = triangulate_dlt(stacked, cameras, settings=_FAST, likelihood_threshold=threshold)
    return out.points.reshape(n_frames, n_tracks, n_kp, 3)


def _link(points: np.ndarray, n_animals: int, cap: float) -> np.ndarray:
    """The animal each candidate is, frame by frame, by distance to where each was last seen.

    Returns
    -------
    animal : ndarray of int of shape (n_frames, n_tracks), -1 where a candidate is none.
    """
    n_frames, n_tracks = points.shape[:2]
    animal = np.full((n_frames, n_tracks), -1)
    seen = np.isfinite(points).all(axis=-1)  # (n_frames, n_tracks, n_kp)
    present = seen.any(axis=-1)
    last = np.full((n_animals, *points.shape[2:]), np.nan)
    for f in np.flatnonzero(present.any(axis=1)):  # the one loop over frames
        cands = np.flatnonzero(present[f])
        gap = np.linalg.norm(points[f, cands, None] - last[None], axis=-1)
        cost = _capped_mean(gap, cap)
        cost[np.isnan(cost)] = cap  # an animal not seen yet, or no keypoint in common
        rows, cols = linear_sum_assignment(cost)
        animal[f, cands[rows]] = cols
        new = points[f, cands[rows]]
        last[cols] = np.where(seen[f, cands[rows], :, None], new, last[cols])
    return animal


def _switches(
    assignment: np.ndarray,
    cameras: list[str],
    tracks: dict[str, list[str]],
    individuals: list[str],
    index: pd.Index,
) -> pd.DataFrame:
    """The frames where a camera's track changes animal: the tracker's ID switches."""
    before, after = assignment[:-1], assignment[1:]
    f, c, t = np.nonzero((before != after) & (before >= 0) & (after >= 0))
    return pd.DataFrame(
        {
            "frame": index[f + 1],
            "camera": [cameras[i] for i in c],
            "track": [tracks[cameras[i]][j] for i, j in zip(c, t, strict=True)],
            "from_individual": [individuals[i] for i in before[f, c, t]],
            "to_individual": [individuals[i] for i in after[f, c, t]],
        }
    )


def _assignment(match: np.ndarray, animal: np.ndarray) -> np.ndarray:
    """``assignment[f, c, t]``: the animal camera ``c``'s track ``t`` shows, or -1."""
    n_frames, n_cams, n_tracks = match.shape
    out = np.full((n_frames, n_cams, n_tracks), -1)
    f, c, i = np.nonzero((match >= 0) & (animal[:, None, :] >= 0))
    out[f, c, match[f, c, i]] = animal[f, i]
    return out


def _by_animal(values: np.ndarray, assignment: np.ndarray, n_animals: int) -> np.ndarray:
    """(n_frames, n_cameras, n_animals, K, 3): each animal's track in each camera, NaN if none."""
    n_frames, n_cams, n_tracks = assignment.shape
    out = np.full((n_frames, n_cams, n_animals, *values.shape[3:]), np.nan)
    f, c, t = np.nonzero(assignment >= 0)
    out[f, c, assignment[f, c, t]] = values[f, c, t]
    return out


def _references(values: np.ndarray, threshold: float) -> np.ndarray:
    """Each frame's reference camera: the one that sees the most tracks in it.

    Ties go to the camera that sees the most tracks over the whole recording, so that most
    frames share one reference (each reference is one batch of pairings).
    """
    seen = (values[..., 2] >= threshold).any(axis=-1).sum(axis=2)  # (n_frames, n_cameras)
    order = np.argsort(-seen.sum(axis=0), kind="stable")  # cameras, most seen first
    return order[np.argmax(seen[:, order], axis=1)]


@validate_params(
    {
        "detections": "no_validation",  # _check_frame says what it takes
        "cameras": "no_validation",  # check_cameras says what it takes
        "n_animals": [Interval(numbers.Integral, 1, None, closed="left"), None],
        "likelihood_threshold": [Interval(numbers.Real, 0, 1, closed="both")],
        "max_reprojection_error": [Interval(numbers.Real, 0, None, closed="neither")],
        "max_jump": [Interval(numbers.Real, 0, None, closed="neither")],
    },
    prefer_skip_nested_validation=True,
)
def match_identities(
    detections: pd.DataFrame,
    cameras: Any,
    *,
    n_animals: int | None = None,
    likelihood_threshold: float = 0.5,
    max_reprojection_error: float = 30.0,
    max_jump: float = 50.0,
) -> Bunch:
    """Give each camera's tracks, in every frame, the animal they show: one identity per animal.

    Trackers run per camera name the animals their own way, and swap them now and then.  Per
    frame, each reference-camera track (the camera that sees the most tracks) is paired with
    one track of every other camera by reprojection cost (each pairing triangulated from the
    two views and checked in every other camera; scipy's ``linear_sum_assignment`` over the
    candidate pairings); the paired tracks are triangulated, and the candidates are assigned to
    the animals by their distance to where each animal was last seen
    (``linear_sum_assignment`` again), so that identities are kept over time and a swap in any
    camera's tracker is undone.

    Parameters
    ----------
    detections : DataFrame
        Column MultiIndex ``(camera, individual, keypoint, coord)``, coords ``x, y,
        likelihood`` in px, as :func:`sklift.io.read_detections` gives for a dict of
        multi-animal files: each camera's tracks as its tracker named them (the names, order
        and count may differ between cameras).
    cameras : list of Camera, Rig, str or path-like, or array-like of shape (n_cameras, 3, 4)
        The calibration, as :func:`triangulate_dlt` takes it; every camera of ``detections``
        must be in it.
    n_animals : int, default=None
        The number of animals; None takes the most tracks any camera has.
    likelihood_threshold : float in [0, 1], default=0.5
        Points below this likelihood take no part.
    max_reprojection_error : float, default=30.0
        Px.  A keypoint's reprojection error counts in a pairing's cost up to this much; a
        pairing whose mean error in its two views exceeds half of it is not made (its tracks
        show different animals, or one the reference camera does not see).
    max_jump : float, default=50.0
        Mm.  A keypoint's distance to where an animal was last seen counts up to this much in
        the cost of assigning a candidate to that animal; an animal not yet seen costs this.

    Returns
    -------
    result : Bunch
        - ``detections`` : DataFrame, columns ``(camera, individual, keypoint, coord)`` with
          individuals ``animal_0, animal_1, ...`` the same animal in every camera and frame
          (NaN where a camera's track of it was not matched), the index of the input.
          :func:`triangulate_individuals` triangulates it.
        - ``assignment`` : ndarray of int of shape (n_frames, n_cameras, n_tracks): the
          animal (index into ``individuals``) each camera's track shows, -1 where unmatched;
          tracks in the order of ``tracks``.
        - ``switches`` : DataFrame with columns ``frame, camera, track, from_individual,
          to_individual``: each frame where a camera's track changed animal (an ID switch of
          that camera's tracker, as found).
        - ``individuals`` : list of str; ``tracks`` : dict of {camera: list of str};
          ``cameras`` : list of str; ``keypoints`` : list of str; ``reference`` : ndarray
          of str of shape (n_frames,), each frame's reference camera.

    Raises
    ------
    TypeError
        If ``detections`` is not a DataFrame.
    ValueError
        If its column levels are not ``(camera, individual, keypoint, coord)``, it has
        cameras that the calibration lacks, or fewer than two cameras.

    See Also
    --------
    triangulate_individuals : Triangulate each animal once matched.
    sklift.datasets.simulate_multi_animal_session : Detections with known identities.

    Notes
    -----
    Each frame's reference camera (the one that sees the most tracks in it) gives the
    candidates: an animal it does not see in that frame is not found there (NaN), even where
    other cameras see it.

    Examples
    --------
    >>> from sklift.datasets import simulate_multi_animal_session
    >>> from sklift.triangulation import match_identities, triangulate_individuals
    >>> session = simulate_multi_animal_session(2, n_frames=100, random_state=0)
    >>> matched = match_identities(session.detections, session.rig)
    >>> matched.individuals
    ['animal_0', 'animal_1']
    >>> poses = triangulate_individuals(matched.detections, session.rig)
    >>> poses.columns.names
    FrozenList(['individual', 'keypoint', 'coord'])
    >>> poses.shape
    (100, 48)
    """
    cams = check_cameras(cameras)
    values, cams, tracks, keypoints = _check_frame(detections, cams)
    n_animals = values.shape[2] if n_animals is None else int(n_animals)
    refs = _references(values, likelihood_threshold)
    match = _match_tracks(values, cams, refs, likelihood_threshold, max_reprojection_error)
    points = _candidates(values, match, cams, likelihood_threshold)
    assignment = _assignment(match, _link(points, n_animals, max_jump))
    names = [c.name for c in cams]
    individuals = [f"animal_{i}" for i in range(n_animals)]
    matched = _by_animal(values, assignment, n_animals)
    return Bunch(
        detections=_frame(matched, names, individuals, keypoints, detections.index),
        assignment=assignment,
        switches=_switches(assignment, names, tracks, individuals, detections.index),
        individuals=individuals,
        tracks=tracks,
        cameras=names,
        keypoints=keypoints,
        reference=np.asarray(names, dtype=object)[refs],
    )


def _match_tracks(
    values: np.ndarray, cams: list[Camera], refs: np.ndarray, threshold: float, max_error: float
) -> np.ndarray:
    """Each camera's track paired with each reference track, per frame (-1: none).

    ``values`` (n_frames, n_cameras, n_tracks, ...), ``refs`` each frame's reference camera;
    the frames of each reference camera in blocks of ``_BLOCK``, which bound the pairings'
    memory. Returns (n_frames, n_cameras, n_tracks) ints.
    """
    n_frames, n_cams, n_tracks = values.shape[:3]
    match = np.full((n_frames, n_cams, n_tracks), -1)
    for ref in np.unique(refs):
        frames = np.flatnonzero(refs == ref)
        for start in range(0, len(frames), _BLOCK):
            block = frames[start : start + _BLOCK]
            cost, two_view = _pair_costs(values[block], cams, ref, threshold, max_error)
            match[block] = _match_cameras(cost, two_view, ref, max_error / 2)
    return match


@validate_params(
    {"detections": "no_validation", "cameras": "no_validation"},
    prefer_skip_nested_validation=True,
)
def triangulate_individuals(detections: pd.DataFrame, cameras: Any, **kwargs: Any) -> pd.DataFrame:
    """Triangulate each animal of multi-animal detections whose identities agree across cameras.

    All animals are triangulated in one call of :func:`triangulate_dlt` (each animal's frames
    are rows of it), with its robust defaults.

    Parameters
    ----------
    detections : DataFrame
        Column MultiIndex ``(camera, individual, keypoint, coord)`` where an individual is the
        same animal in every camera: the ``detections`` of :func:`match_identities`, or a
        rig's files whose trackers agree.
    cameras : list of Camera, Rig, str or path-like, or array-like of shape (n_cameras, 3, 4)
        The calibration.
    **kwargs
        Keywords of :func:`triangulate_dlt`: ``settings`` (a :class:`DLTSettings`), ``n_jobs``
        and any setting by name (``likelihood_threshold``, ``min_cameras``,
        ``outlier_threshold``, ...).

    Returns
    -------
    poses : DataFrame
        Column MultiIndex ``(individual, keypoint, coord)``, coords ``x, y, z`` in mm (NaN
        where not triangulated), the index of ``detections``.

    See Also
    --------
    match_identities : Make the identities agree first.
    triangulate_dlt : One animal.

    Examples
    --------
    >>> from sklift.datasets import simulate_multi_animal_session
    >>> from sklift.triangulation import triangulate_individuals
    >>> from sklift.triangulation import match_identities
    >>> session = simulate_multi_animal_session(2, n_frames=20, random_state=0)
    >>> matched = match_identities(session.detections, session.rig)
    >>> poses = triangulate_individuals(matched.detections, session.rig)
    >>> list(poses.columns[:3])
    [('animal_0', 'nose', 'x'), ('animal_0', 'nose', 'y'), ('animal_0', 'nose', 'z')]
    """
    cams = check_cameras(cameras)
    values, cams, tracks, keypoints = _check_frame(detections, cams)
    individuals = next(iter(tracks.values()))
    differ = {c: t for c, t in tracks.items() if t != individuals}
    if differ:
        raise ValueError(
            f"Cameras name different individuals ({next(iter(tracks))!r}: {individuals}, "
            f"{differ}); match them first with match_identities."
        )
    n_frames, n_cams, n_animals, n_kp, _ = values.shape
    stacked = values.transpose(0, 2, 1, 3, 4).reshape(-1, n_cams, n_kp, 3)
    out = triangulate_dlt(stacked, cams, **kwargs)
    columns = pd.MultiIndex.from_product(
        [individuals, keypoints, ["x", "y", "z"]], names=["individual", "keypoint", "coord"]
    )
    poses = pd.DataFrame(out.points.reshape(n_frames, -1), index=detections.index, columns=columns)
    return poses
