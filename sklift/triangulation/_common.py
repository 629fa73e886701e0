"""What the triangulators share: cameras, block-wise detections, warnings that name the caller."""

from __future__ import annotations

import os
import sys
import warnings

import numpy as np
import pandas as pd
import sklearn

from sklift.cameras._calibration import cameras_from_projection_matrices
from sklift.cameras._camera import Camera
from sklift.io._anipose import read_anipose_calibration
from sklift.utils._guards import COORDINATE_BOUND
from sklift.utils._validation import _detection_error, check_multiview

__all__ = [
    "DetectionBlocks",
    "check_cameras",
    "detection_blocks",
    "flat_detection_blocks",
    "flat_to_multiview",
    "detection_keypoints",
    "user_stacklevel",
]

# sklift's folder (this file is sklift/triangulation/_common.py), as frames name their files.
_SKLIFT_DIR = os.path.dirname(os.path.dirname(__file__)) + os.sep


def user_stacklevel():
    """``stacklevel`` for ``warnings.warn`` that names the first caller outside sklift.

    Counted from the function that calls this one; frames in sklift and in scikit-learn (whose
    ``validate_params`` and ``set_output`` wrap sklift's functions and methods) are skipped,
    so that a warning points at the user's line.

    Returns
    -------
    stacklevel : int
    """
    skip = (_SKLIFT_DIR, os.path.dirname(sklearn.__file__) + os.sep)
    frame, level = sys._getframe(1), 1
    while frame is not None and frame.f_code.co_filename.startswith(skip):
        frame, level = frame.f_back, level + 1
    return level


def check_cameras(cameras, *, min_cameras=2, what="cameras"):
    """Resolve the ``cameras`` argument of a triangulator into a list of :class:`Camera`.

    Parameters
    ----------
    cameras : sequence of Camera, str or path-like, or array-like of shape (n_cameras, 3, 4)
        Calibrated cameras, the path of an anipose calibration TOML, or projection matrices
        ``P = K [R | t]`` (named ``cam0, cam1, ...``, no distortion).
    min_cameras : int, default=2
        Fewest cameras accepted.
    what : str, default="cameras"
        Name of the argument, for the error messages.

    Returns
    -------
    cameras : list of Camera
    """
    if isinstance(cameras, (str, os.PathLike)):
        out = read_anipose_calibration(cameras)
    elif isinstance(cameras, Camera):
        raise ValueError(f"{what} must be a list of Camera objects, got a single Camera.")
    else:
        try:
            items = list(cameras)
        except TypeError as exc:
            raise ValueError(
                f"{what} must be a list of sklift.cameras.Camera, the path of an anipose "
                f"calibration TOML, or projection matrices of shape (n_cameras, 3, 4); got "
                f"{type(cameras).__name__}."
            ) from exc
        if items and all(isinstance(c, Camera) for c in items):
            out = items
        elif items and not any(isinstance(c, Camera) for c in items):
            try:
                Ps = np.asarray(items, dtype=float)
            except (TypeError, ValueError) as exc:
                raise ValueError(
                    f"{what} must be Camera objects or projection matrices of shape "
                    f"(n_cameras, 3, 4); got a list of {type(items[0]).__name__}."
                ) from exc
            out = cameras_from_projection_matrices(Ps)
        elif items:
            kinds = sorted({type(c).__name__ for c in items})
            raise ValueError(f"{what} mixes Camera objects with other things: {kinds}.")
        else:
            out = []
    if len(out) < min_cameras:
        raise ValueError(f"Triangulation needs at least {min_cameras} cameras, got {len(out)}.")
    names = [c.name for c in out]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise ValueError(f"Camera names must be unique; {dupes} appear more than once in {what}.")
    centers = np.stack([c.center for c in out])
    spread = np.linalg.norm(centers - centers.mean(axis=0), axis=1).max()
    scale = max(np.linalg.norm(centers, axis=1).max(), 1.0)
    if spread <= 1e-9 * scale:
        raise ValueError(
            f"All cameras {names} share one optical centre {centers[0].round(3).tolist()}: "
            "without a baseline between cameras no point can be triangulated."
        )
    dist = np.linalg.norm(centers[:, None] - centers[None], axis=-1)
    i, j = np.nonzero(np.triu(dist <= 1e-9 * scale, k=1))
    if i.size:
        pairs = [(names[a], names[b]) for a, b in zip(i, j, strict=True)]
        warnings.warn(
            f"Camera pair(s) {pairs} share an optical centre; a point seen by only such a pair "
            "cannot be triangulated and comes out NaN (degenerate).",
            UserWarning,
            stacklevel=user_stacklevel(),
        )
    return out


def flat_to_multiview(flat, camera_names, *, clean=True):
    """Flat camera-major detections ``(n_frames, n_cameras * n_keypoints * 3)`` -> 4D values.

    Parameters
    ----------
    flat : ndarray of shape (n_frames, n_cameras * n_keypoints * 3)
        x, y, likelihood per camera and keypoint, camera-major.
    camera_names : list of str
        The cameras, in the column order.
    clean : bool, default=True
        Return a new array with NaN pixels and likelihoods made consistent
        (:func:`sklift.utils.check_multiview`); False returns a reshaped view of ``flat``, for
        callers that read it without writing and handle NaN themselves.

    Returns
    -------
    values : ndarray of shape (n_frames, n_cameras, n_keypoints, 3)
    """
    n_cams, n_cols = len(camera_names), flat.shape[1]
    if n_cols % (3 * n_cams):
        raise ValueError(
            f"X must have n_cameras * n_keypoints * 3 columns (x, y, likelihood per camera and "
            f"keypoint, camera-major) for the {n_cams} cameras {camera_names}; got {n_cols} "
            f"column(s), not a multiple of {3 * n_cams}."
        )
    values = flat.reshape(flat.shape[0], n_cams, n_cols // (3 * n_cams), 3)
    return check_multiview(values)[0] if clean else values


def detection_keypoints(estimator, X, n_keypoints, reset, frame_keypoints=None):
    """The keypoint names of a triangulator's input, checked against ``fit``'s.

    Parameters
    ----------
    estimator : triangulator
        Has a ``keypoints`` parameter and, once fitted, ``keypoints_``.
    X : DataFrame or array-like
        The detections as the user passed them.
    n_keypoints : int
        Keypoints in the validated values.
    reset : bool
        True in ``fit``.
    frame_keypoints : list of str, default=None
        The keypoints read from a (camera, keypoint, coord) DataFrame; None for arrays.

    Returns
    -------
    keypoints : list of str
    """
    if not reset:
        if frame_keypoints is not None and estimator.keypoints is None:
            in_frame = list(dict.fromkeys(X.columns.remove_unused_levels().get_level_values(1)))
            extra = [k for k in in_frame if k not in estimator.keypoints_]
            if extra:
                raise ValueError(
                    f"X has keypoint(s) {extra} that were not seen in fit, which had "
                    f"{list(estimator.keypoints_)}."
                )
        return list(estimator.keypoints_)
    if frame_keypoints is not None:
        return list(frame_keypoints)
    if estimator.keypoints is None:
        return [f"kp{i}" for i in range(n_keypoints)]
    names = [str(k) for k in estimator.keypoints]
    if len(names) != n_keypoints:
        raise ValueError(f"Got {len(names)} keypoint names for X with {n_keypoints} keypoints.")
    return names


class DetectionBlocks:
    """Multi-view detections read a block of frames at a time, never copied whole.

    Made by :func:`detection_blocks` from an array ``(n_frames, n_cameras, n_keypoints, 2 or
    3)`` (any real dtype, any strides: it is kept as it is, a view of the caller's memory) or a
    DataFrame with column MultiIndex ``(camera, keypoint, coord)`` (kept as one array per
    column, views of the DataFrame's own arrays where their dtype is a numpy number; other
    columns are converted, one at a time). :meth:`read` casts one block to float64.

    Attributes
    ----------
    n_frames, n_cameras, n_keypoints : int
        The detections' shape.
    cameras, keypoints : list of str
        Names along the camera and keypoint axes.
    has_likelihood : bool
        False for pixels without a likelihood (taken as 1 where the pixels are finite).
    """

    def __init__(self, source, n_frames, cameras, keypoints, has_likelihood, scores=()):
        self._source = source
        self.n_frames = n_frames
        self.cameras = list(cameras)
        self.keypoints = list(keypoints)
        self.n_cameras = len(self.cameras)
        self.n_keypoints = len(self.keypoints)
        self.has_likelihood = has_likelihood
        # Cameras whose likelihood is SLEAP's point score (not a probability: it may exceed 1).
        self.scores = [c in set(scores) for c in self.cameras]

    @property
    def n_features(self):
        """Flat width ``n_cameras * n_keypoints * 3`` of these detections."""
        return self.n_cameras * self.n_keypoints * 3

    def check_values(self, block_frames=1 << 12):
        """Read every block once: the errors of :meth:`read` for corrupt pixels or likelihoods."""
        shape = (self.n_cameras, min(block_frames, self.n_frames), self.n_keypoints)
        x, y = np.empty(shape), np.empty(shape)
        lik = np.empty(shape) if self.has_likelihood else None
        for start in range(0, self.n_frames, block_frames):
            stop = min(start + block_frames, self.n_frames)
            n = stop - start
            self.read(start, stop, x[:, :n], y[:, :n], None if lik is None else lik[:, :n])

    def read(self, start, stop, x, y, likelihood=None):
        """Write frames ``start:stop`` camera-major into ``x``, ``y`` and ``likelihood``.

        Parameters
        ----------
        start, stop : int
            The frames.
        x, y, likelihood : ndarray of float64 of shape (n_cameras, stop - start, n_keypoints)
            Filled with the pixels and the likelihoods (``likelihood`` is left alone, and may
            be None, when the detections have none).
        """
        targets = [x, y] + ([likelihood] if self.has_likelihood and likelihood is not None else [])
        if isinstance(self._source, np.ndarray):
            block = self._source[start:stop]
            for coord, out in enumerate(targets):
                np.copyto(out, block[..., coord].transpose(1, 0, 2), casting="unsafe")
        else:
            for coord, out in enumerate(targets):
                for c, columns in enumerate(self._source[coord]):
                    for k, column in enumerate(columns):
                        np.copyto(out[c, :, k], column[start:stop], casting="unsafe")
        self._check_block(start, targets)

    def _check_block(self, start, targets):
        """Refuse a corrupt pixel or likelihood, naming its frame, camera and keypoint.

        A pixel beyond the plausible bound (or inf) and a likelihood that is no probability
        are errors; NaN, a missing point, passes.
        """
        for coord, values in zip(("x", "y"), targets[:2], strict=True):
            bad = np.abs(values) > COORDINATE_BOUND  # inf too; NaN compares False
            if bad.any():
                c, f, k = np.argwhere(bad)[0]
                value = values[c, f, k]
                why = "" if np.isinf(value) else f" (beyond +-{COORDINATE_BOUND:g} px: corrupt)"
                raise ValueError(
                    f"Detections hold {coord} = {value:g}{why} at frame {start + f}, camera "
                    f"{self.cameras[c]!r}, keypoint {self.keypoints[k]!r}; use NaN for a "
                    "missing point."
                )
        if len(targets) < 3:
            return
        lik = targets[2]
        high = np.where(np.asarray(self.scores)[:, None, None], np.inf, 1.0)
        bad = (lik < 0) | (lik > high) | np.isinf(lik)
        if bad.any():
            c, f, k = np.argwhere(bad)[0]
            value = lik[c, f, k]
            if self.scores[c]:
                want = "SLEAP's point scores are finite and not negative"
            else:
                want = "a likelihood is a probability in [0, 1] (NaN for a missing point)"
            hint = " Percent-scaled? Divide by 100." if 1 < value <= 100 else ""
            raise ValueError(
                f"Detections hold likelihood {value:g} at frame {start + f}, camera "
                f"{self.cameras[c]!r}, keypoint {self.keypoints[k]!r}: {want}.{hint}"
            )


def detection_blocks(detections, cameras, keypoints=None):
    """Wrap detections for block-wise reading, checked against the calibration's cameras.

    Parameters
    ----------
    detections : DataFrame or array-like of shape (n_frames, n_cameras, n_keypoints, 2 or 3)
        A DataFrame has column MultiIndex ``(camera, keypoint, coord)`` with coords ``x, y``
        and optionally ``likelihood``; its cameras must be exactly ``cameras`` (in any order;
        they are read in the order of ``cameras``). An array's cameras are in the order of
        ``cameras``; a last axis of 2 means no likelihood.
    cameras : list of str
        The calibration's camera names.
    keypoints : sequence of str, default=None
        The keypoints to read from a DataFrame, in this order (default all, in its order), or
        the names of an array's keypoints (default ``kp0, kp1, ...``).

    Returns
    -------
    blocks : DetectionBlocks
        Nothing of the input is copied (but DataFrame columns of a non-numeric dtype).
    """
    cameras = [str(c) for c in cameras]
    if len(detections) == 0:
        raise ValueError("The detections have 0 frames; triangulation needs at least one frame.")
    if isinstance(detections, pd.DataFrame):
        return _frame_blocks(detections, cameras, keypoints)
    values = np.asarray(detections)
    if values.dtype.kind not in "biuf" or values.ndim != 4 or values.shape[-1] not in (2, 3):
        shape = f"an array of dtype {values.dtype}" if values.dtype.kind not in "biuf" else None
        raise _detection_error(f"got {shape or f'an array of shape {values.shape}'}.")
    n_frames, n_cams, n_kps, n_coords = values.shape
    if n_cams != len(cameras):
        raise ValueError(
            f"Got {len(cameras)} camera names for an array with {n_cams} cameras: the "
            f"calibration has {cameras}, the detections have shape {values.shape} (axis 1 is the "
            "camera)."
        )
    kps = [f"kp{i}" for i in range(n_kps)] if keypoints is None else [str(k) for k in keypoints]
    if len(kps) != n_kps:
        raise ValueError(f"Got {len(kps)} keypoint names for an array with {n_kps} keypoints.")
    return DetectionBlocks(values, n_frames, cameras, kps, has_likelihood=n_coords == 3)


def flat_detection_blocks(flat, cameras, keypoints=None):
    """:func:`detection_blocks` of flat camera-major detections (a view, never a copy).

    Parameters
    ----------
    flat : ndarray of shape (n_frames, n_cameras * n_keypoints * 3)
        x, y, likelihood per camera and keypoint, camera-major (any real dtype and strides).
    cameras : list of str
        The cameras, in the column order.
    keypoints : sequence of str, default=None
        Keypoint names (default ``kp0, kp1, ...``).

    Returns
    -------
    blocks : DetectionBlocks
    """
    return detection_blocks(flat_to_multiview(flat, cameras, clean=False), cameras, keypoints)


def _frame_blocks(frame, cameras, keypoints):
    cols = frame.columns
    if not isinstance(cols, pd.MultiIndex) or cols.nlevels != 3:
        raise _detection_error(
            f"got a DataFrame with {cols.nlevels} column level(s) {list(cols.names)}. "
            "Use sklift.io.read_dlc with a dict {camera: path} to build one."
        )
    cols = cols.remove_unused_levels()
    cams_in = list(dict.fromkeys(cols.get_level_values(0)))
    missing = [c for c in cameras if c not in cams_in]
    extra = [c for c in cams_in if c not in cameras]
    if missing or extra:
        raise ValueError(
            f"The detections' cameras {cams_in} do not match the calibration's {cameras}: "
            f"missing from the detections: {missing}; not in the calibration: {extra}."
        )
    kps_in = list(dict.fromkeys(cols.get_level_values(1)))
    kps = kps_in if keypoints is None else [str(k) for k in keypoints]
    unknown = [k for k in kps if k not in kps_in]
    if unknown:
        raise ValueError(
            f"Keypoint(s) {unknown} are not in the detections, which have keypoints {kps_in}."
        )
    coords_in = set(cols.get_level_values(2))
    if not {"x", "y"} <= coords_in:
        raise _detection_error(f"got coords {sorted(coords_in)}.")
    unknown = sorted(str(c) for c in coords_in - {"x", "y", "likelihood"})
    if unknown:
        raise ValueError(
            f"The detections have coord(s) {unknown} besides x, y and likelihood; a "
            "confidence must be the coord 'likelihood' (as DeepLabCut writes it), e.g. "
            f"detections.rename(columns={{{unknown[0]!r}: 'likelihood'}}, level=2), or be "
            "dropped."
        )
    coords = ["x", "y"] + (["likelihood"] if "likelihood" in coords_in else [])
    position = {key: i for i, key in enumerate(frame.columns)}
    absent = [
        (c, k)
        for c in cameras
        for k in kps
        if (c, k, "x") not in position or (c, k, "y") not in position
    ]
    if absent:
        raise ValueError(
            f"Every camera must have every keypoint; missing (camera, keypoint) pairs: "
            f"{absent[:5]}{' ...' if len(absent) > 5 else ''}."
        )
    source = [
        [[_column(frame, position.get((c, k, coord))) for k in kps] for c in cameras]
        for coord in coords
    ]
    return DetectionBlocks(
        source, len(frame), cameras, kps, has_likelihood=len(coords) == 3, scores=_scores(frame)
    )


def _scores(frame):
    """The cameras whose likelihood is SLEAP's point score, from ``attrs["source"]``."""
    source = frame.attrs.get("source")
    if isinstance(source, dict):
        return [str(c) for c, s in source.items() if s == "sleap"]
    if source == "sleap":
        return list(dict.fromkeys(str(c) for c in frame.columns.get_level_values(0)))
    return []


def _column(frame, j):
    """Column ``j`` of a DataFrame as a float-castable 1D array, a view where it can be."""
    if j is None:  # a keypoint without a likelihood in a frame whose others have one: 1
        return np.broadcast_to(1.0, (len(frame),))
    column = frame.iloc[:, j]
    if isinstance(column.dtype, np.dtype) and column.dtype.kind in "biuf":
        return column.to_numpy()
    values = pd.to_numeric(column, errors="coerce").to_numpy(dtype=float, na_value=np.nan)
    # A text cell ("n/a", "1,5") is no missing point: only empty cells (None, NaN) are.
    text = np.isnan(values) & column.notna().to_numpy()
    if text.any():
        row = int(np.flatnonzero(text)[0])
        raise ValueError(
            f"Detections column {frame.columns[j]} holds {column.iloc[row]!r} at row "
            f"{frame.index[row]!r}, which is not a number; a missing point is NaN (an empty "
            "cell)."
        )
    return values
