"""OpenCV camera calibration: intrinsics per camera, extrinsics by bundle adjustment."""

from __future__ import annotations

import numbers
from collections.abc import Iterable, Mapping, Sequence
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np
import pandas as pd
from numpy.typing import ArrayLike

from sklift.cameras._board import Checkerboard, _as_gray, _check_board
from sklift.cameras._bundle import (
    _bundle_adjust,
    _BundleProblem,
    _check_solver_options,
    _LensModel,
    _rodrigues,
)
from sklift.cameras._camera import Camera

if TYPE_CHECKING:
    from sklift.cameras._board import CharucoBoard, _Board

__all__ = ["calibrate_cameras", "cameras_from_projection_matrices"]


def cameras_from_projection_matrices(
    Ps: ArrayLike,
    names: Sequence[str] | None = None,
    sizes: Sequence[tuple[int, int] | None] | None = None,
) -> list[Camera]:
    """Distortion-free cameras from projection matrices ``P = K [R | t]``.

    Parameters
    ----------
    Ps : array-like of shape (n_cameras, 3, 4)
        Projection matrices, each of any scale.
    names : sequence of str, default=None
        Camera names; default ``cam0, cam1, ...``.
    sizes : sequence of (int, int) or None, default=None
        Image sizes ``(width, height)``.

    Returns
    -------
    cameras : list of Camera
        One camera per matrix, in the order of ``Ps``, with ``dist`` all zero and ``K``
        scaled so that ``K[2, 2] == 1``.

    See Also
    --------
    sklift.cameras.Camera.from_projection_matrix : The same for one camera.

    Examples
    --------
    >>> import numpy as np
    >>> from sklift.cameras import cameras_from_projection_matrices
    >>> K = np.array([[800.0, 0, 320], [0, 800, 240], [0, 0, 1]])
    >>> Ps = [K @ np.hstack([np.eye(3), [[0], [0], [500]]]), 2 * K @ np.eye(3, 4)]
    >>> cams = cameras_from_projection_matrices(Ps, names=["a", "b"])
    >>> cams[0].t.round(6).tolist(), float(cams[1].K[0, 0])
    ([0.0, 0.0, 500.0], 800.0)
    """
    Ps = np.asarray(Ps, dtype=float)
    if Ps.ndim != 3 or Ps.shape[1:] != (3, 4):
        raise ValueError(
            f"Expected projection matrices of shape (n_cameras, 3, 4), got {Ps.shape}."
        )
    n = Ps.shape[0]
    names = [f"cam{i}" for i in range(n)] if names is None else [str(c) for c in names]
    if len(names) != n:
        raise ValueError(f"Got {len(names)} names for {n} projection matrices.")
    sizes = [None] * n if sizes is None else list(sizes)
    if len(sizes) != n:
        raise ValueError(f"Got {len(sizes)} sizes for {n} projection matrices.")
    out = []
    for name, P, size in zip(names, Ps, sizes, strict=True):
        try:
            out.append(Camera.from_projection_matrix(name, P, size=size))
        except ValueError as exc:
            raise ValueError(f"Projection matrix of camera {name!r}: {exc}") from exc
    return out


# --------------------------------------------------------------------------------------------
# Multi-camera calibration from board views.
# --------------------------------------------------------------------------------------------

_ORIGINS = ("camera", "board")


def _mean_rotation(Rs: np.ndarray) -> np.ndarray:
    """Chordal L2 mean of rotation matrices (m, 3, 3)."""
    U, _, Vt = np.linalg.svd(np.sum(Rs, axis=0))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def _per_camera(views: Any, camera_names: Any) -> tuple[list[Any], list[str]]:
    """The views as one entry per camera, and the cameras' names (checked)."""
    if isinstance(views, dict):
        if camera_names is None:
            camera_names = list(views)
        missing = [c for c in camera_names if c not in views]
        if missing:
            raise ValueError(f"camera_names {missing} are not keys of views {list(views)}.")
        views = [views[c] for c in camera_names]
    else:
        views = list(views)
    n_cams = len(views)
    if n_cams == 0:
        raise ValueError("Expected board views of at least one camera, got none.")
    names = [f"cam{i}" for i in range(n_cams)] if camera_names is None else list(camera_names)
    names = [str(n) for n in names]
    if len(names) != n_cams:
        raise ValueError(f"Got {len(names)} camera names for the views of {n_cams} cameras.")
    if len(set(names)) != n_cams:
        raise ValueError(f"Camera names must be unique, got {names}.")
    return views, names


def _per_camera_sizes(image_sizes: Any, n_cams: int) -> list[Any]:
    """One ``(width, height)`` per camera from one for all or one per camera; None stays."""
    if image_sizes is None:
        return [None] * n_cams
    image_sizes = list(image_sizes)
    if len(image_sizes) == 2 and all(isinstance(s, numbers.Integral) for s in image_sizes):
        image_sizes = [tuple(image_sizes)] * n_cams
    if len(image_sizes) != n_cams:
        raise ValueError(f"Got {len(image_sizes)} image sizes for {n_cams} cameras.")
    return image_sizes


def _detect_corners(
    images: Iterable[Any], board: _Board, name: str
) -> tuple[np.ndarray, tuple[int, int]]:
    """Corners (n_views, n_corners, 2) with NaN found in ``images``, and their ``(w, h)``."""
    # One image at a time: a calibration video need not fit in memory.
    rows: list[np.ndarray] = []
    shape = None
    for image in images:
        gray = _as_gray(image)
        if shape is not None and gray.shape != shape:
            raise ValueError(f"Images of camera {name!r} differ in size: {shape} and {gray.shape}.")
        shape = gray.shape
        row = np.full((board.n_corners, 2), np.nan)
        found, ids = board.detect(gray)
        row[ids] = found
        rows.append(row)
    corners = np.stack(rows) if rows else np.zeros((0, board.n_corners, 2))
    h, w = shape if shape is not None else (0, 0)
    return corners, (w, h)


def _corner_array(entry: Any, board: _Board, name: str) -> np.ndarray | None:
    """``entry`` as corners (n_views, n_corners, 2) if it is a corner array, else None."""
    if not (isinstance(entry, np.ndarray) and entry.dtype.kind in "fiu" and entry.ndim == 3):
        return None
    if entry.shape[1:] == (board.n_corners, 2):
        return np.asarray(entry, dtype=float)
    if entry.shape[-1] == 2:
        raise ValueError(
            f"Corners of camera {name!r} must have shape (n_views, {board.n_corners}, 2) for "
            f"{board!r}, got {entry.shape}."
        )
    return None


def _collect_views(
    views: Any, board: _Board, camera_names: Any, image_sizes: Any
) -> tuple[np.ndarray, list[str], list[tuple[int, ...]]]:
    """Corners (n_cameras, n_views, n_corners, 2) with NaN, camera names and image sizes."""
    views, names = _per_camera(views, camera_names)
    given = _per_camera_sizes(image_sizes, len(views))
    corners: list[np.ndarray] = []
    sizes: list[Any] = []
    for entry, name, size in zip(views, names, given, strict=True):
        arr = _corner_array(entry, board, name)
        if arr is None:
            arr, found_size = _detect_corners(entry, board, name)
            size = found_size if size is None else size
        corners.append(arr)
        sizes.append(size)
    n_views = {c.shape[0] for c in corners}
    if len(n_views) > 1:
        raise ValueError(
            "Every camera needs the same number of synchronised views (view i of every camera "
            f"shows the same board pose); got {[c.shape[0] for c in corners]} views."
        )
    missing = [names[i] for i, s in enumerate(sizes) if s is None]
    if missing:
        raise ValueError(
            f"Image sizes of camera(s) {missing} are unknown: pass image_sizes=(width, height) "
            "(or one per camera) with corner arrays."
        )
    return np.stack(corners), names, [tuple(int(v) for v in s) for s in sizes]


def _usable(obj: np.ndarray, corners_ok: np.ndarray, min_corners: int) -> bool:
    """Whether one view has enough, non-collinear corners for a pose."""
    if corners_ok.sum() < max(min_corners, 4):
        return False
    p = obj[corners_ok, :2]
    sv = np.linalg.svd(p - p.mean(axis=0), compute_uv=False)
    return bool(sv[-1] > 1e-6 * max(sv[0], 1e-12))


def _intrinsics(
    obs_c: np.ndarray,
    obj: np.ndarray,
    size: tuple[int, ...],
    min_corners: int,
    flags: int,
    name: str,
) -> tuple[float, np.ndarray, np.ndarray, dict[int, tuple[np.ndarray, np.ndarray]]]:
    """cv2.calibrateCamera on the usable views of one camera."""
    ok = np.isfinite(obs_c).all(axis=-1)  # (V, N)
    use = [v for v in range(obs_c.shape[0]) if _usable(obj, ok[v], min_corners)]
    if len(use) < 3:
        raise ValueError(
            f"Camera {name!r} sees the board fully enough (>= {min_corners} corners) in "
            f"{len(use)} view(s); intrinsic calibration needs at least 3 views at different "
            "angles."
        )
    obj_pts = [obj[ok[v]].astype(np.float32) for v in use]
    img_pts = [obs_c[v][ok[v]].astype(np.float32) for v in use]
    rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(
        obj_pts, img_pts, size, None, None, flags=flags
    )
    poses: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    for v, rv, tv in zip(use, rvecs, tvecs, strict=True):
        poses[v] = (_rodrigues(np.ravel(rv))[0], np.asarray(tv, dtype=float).ravel())
    dist = np.pad(np.ravel(dist)[:5], (0, max(0, 5 - np.ravel(dist).size)))
    return float(rms), K, dist, poses


def _initial_extrinsics(
    poses: list[dict[int, tuple[np.ndarray, np.ndarray]]], ref: int, names: list[str]
) -> list[tuple[np.ndarray, np.ndarray]]:
    """World (= reference camera) poses of all cameras by chaining shared board views."""
    n = len(poses)
    known: dict[int, tuple[np.ndarray, np.ndarray]] = {ref: (np.eye(3), np.zeros(3))}
    while len(known) < n:
        best: tuple[int, int, list[int]] | None = None
        for c in range(n):
            if c in known:
                continue
            for k in known:
                shared = sorted(set(poses[c]) & set(poses[k]))
                if shared and (best is None or len(shared) > len(best[2])):
                    best = (c, k, shared)
        if best is None:
            lonely = [names[c] for c in range(n) if c not in known]
            raise ValueError(
                f"Camera(s) {lonely} share no board view with camera(s) "
                f"{[names[k] for k in known]}: the extrinsics cannot be chained. Record views "
                "where the board is seen by both."
            )
        c, k, shared = best
        Rs: list[np.ndarray] = []
        ts: list[np.ndarray] = []
        for v in shared:
            Rc, tc = poses[c][v]
            Rk, tk = poses[k][v]
            R = Rc @ Rk.T
            Rs.append(R)
            ts.append(tc - R @ tk)
        R_ck = _mean_rotation(np.stack(Rs))
        t_ck = np.median(np.stack(ts), axis=0)
        Rk, tk = known[k]
        known[c] = (R_ck @ Rk, R_ck @ tk + t_ck)
    return [known[c] for c in range(n)]


def _initial_board_poses(
    poses: list[dict[int, tuple[np.ndarray, np.ndarray]]],
    extrinsics: list[tuple[np.ndarray, np.ndarray]],
    obs: np.ndarray,
) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """World poses of every view seen by some camera: from the camera with most corners."""
    n_views = obs.shape[1]
    counts = np.isfinite(obs).all(axis=-1).sum(axis=-1)  # (C, V)
    out: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    for v in range(n_views):
        cams = [c for c in range(len(poses)) if v in poses[c]]
        if not cams:
            continue
        c = max(cams, key=lambda i: counts[i, v])
        R_cv, t_cv = poses[c][v]
        R_c, t_c = extrinsics[c]
        out[v] = (R_c.T @ R_cv, R_c.T @ (t_cv - t_c))
    return out


def calibrate_cameras(
    views: Sequence[Any] | Mapping[str, Any],
    board: Checkerboard | CharucoBoard,
    camera_names: Sequence[str] | None = None,
    *,
    image_sizes: tuple[int, int] | Sequence[tuple[int, int]] | None = None,
    reference_camera: int | str = 0,
    origin: str = "camera",
    flags: int = cv2.CALIB_FIX_K3,
    min_corners: int | None = None,
    solver_options: Mapping[str, Any] | None = None,
) -> tuple[list[Camera], pd.DataFrame]:
    """Calibrate several cameras from synchronised views of a calibration board.

    1. Intrinsics of each camera with ``cv2.calibrateCamera`` on the views where it sees the
       board (at least 3, at different angles), which also gives the board's pose in them.
    2. Initial extrinsics by chaining the board poses of views that two cameras share, from the
       reference camera outwards (rotations averaged over the shared views).
    3. A bundle adjustment of every camera (extrinsics and the intrinsics that ``flags``
       leaves free) and every board pose on the reprojection error in px, by
       :func:`scipy.optimize.least_squares` with the Jacobian written out per camera and
       board pose (sparse: each residual depends on one camera and one pose) and an optional
       robust loss.

    The metric scale comes from the board's ``square_size``: positions are in mm.

    Parameters
    ----------
    views : list or dict
        One entry per camera (a dict maps camera names to entries): a sequence of images
        (grayscale or BGR arrays, or image paths), or the corners already detected, an array
        of shape (n_views, n_corners, 2) with NaN for corners not found (as
        :meth:`Checkerboard.detect_many` returns). View ``i`` of every camera must show the
        same board pose (synchronised frames); every camera has the same number of views.
    board : Checkerboard or CharucoBoard
        The board. For several cameras a checkerboard must be asymmetric
        (``n_cols + n_rows`` odd) so that every camera numbers its corners alike.
    camera_names : sequence of str, default=None
        Names (default the dict's keys, or ``cam0, cam1, ...``).
    image_sizes : (int, int) or sequence of (int, int), default=None
        ``(width, height)`` per camera (or one for all); required with corner arrays, taken
        from the images otherwise.
    reference_camera : int or str, default=0
        The camera whose frame is the world frame when ``origin="camera"``.
    origin : {"camera", "board"}, default="camera"
        World frame: the reference camera's (it gets ``R = I, t = 0``), or the board's in the
        first view in which the reference camera sees it (x, y on the board, z into it).
    flags : int, default=cv2.CALIB_FIX_K3
        OpenCV's calibration flags, combined with ``|``; both ``cv2.calibrateCamera`` and the
        bundle adjustment honour them. ``cv2.CALIB_FIX_K3`` keeps the 6th-order radial term
        k3 at zero (it over-fits with few views; ``flags=0`` estimates it),
        ``cv2.CALIB_ZERO_TANGENT_DIST`` keeps p1, p2 at zero, ``cv2.CALIB_FIX_K1`` and
        ``cv2.CALIB_FIX_K2`` keep k1, k2 at zero, ``cv2.CALIB_FIX_PRINCIPAL_POINT`` keeps
        the principal point at the image centre, and ``cv2.CALIB_FIX_INTRINSIC``
        bundle-adjusts the extrinsics only, keeping the intrinsics of
        ``cv2.calibrateCamera``. Any other flag is a ValueError.
    min_corners : int, default=None
        Fewest corners for a view to count in the intrinsic calibration; default all corners
        for a checkerboard and 6 for a ChArUco board.
    solver_options : dict, default=None
        Keywords of :func:`scipy.optimize.least_squares` for the bundle adjustment:
        ``loss`` (default ``"linear"``; ``"soft_l1"``, ``"huber"``, ``"cauchy"`` or
        ``"arctan"`` are robust to wrong corners), ``f_scale`` (default 1.0, the residual in
        px where a robust loss starts to down-weight), ``max_nfev`` (default None, scipy's),
        ``ftol``, ``xtol``, ``gtol`` (default 1e-8), ``x_scale`` (default ``"jac"``) and
        ``verbose`` (default 0). Its other keywords (``method``, ``jac``, ``fun``, ...) are
        calibrate_cameras' own, and any other key is a ValueError.

    Returns
    -------
    cameras : list of Camera
        Calibrated cameras with names and image sizes.
    report : DataFrame
        One row per camera: ``n_views`` (views with the board detected), ``n_points``
        (corners in the bundle adjustment), ``intrinsic_rms_px`` (cv2.calibrateCamera's RMS
        on its own views, before the bundle adjustment), ``reprojection_error_px`` (mean
        distance after it), ``rms_px`` and ``max_px``. ``report.attrs`` holds ``origin``,
        ``reference_camera``, ``success``, ``message``, ``cost`` and ``nfev``.

    Raises
    ------
    ValueError
        If a camera sees the board in fewer than 3 usable views, shares no view with the
        others, the inputs disagree in shape, ``flags`` has an unsupported flag or
        ``solver_options`` an unknown key.

    Examples
    --------
    >>> import numpy as np
    >>> from sklift.cameras import Camera, Checkerboard, calibrate_cameras
    >>> board = Checkerboard(6, 5, square_size=25.0)
    >>> K = [[700, 0, 319.5], [0, 700, 239.5], [0, 0, 1]]
    >>> rig = [Camera("left", K, None, [0, 0.25, 0], [-60, 0, 0]),
    ...        Camera("right", K, None, [0, -0.25, 0], [60, 0, 0])]
    >>> rng = np.random.default_rng(0)
    >>> poses = [(rng.normal(0, 0.3, 3), [-60 + rng.normal(0, 20), -60, 500 + rng.normal(0, 40)])
    ...          for _ in range(8)]                      # board-to-world poses
    >>> corners = [np.stack([board.project(cam, r, t) for r, t in poses]) for cam in rig]
    >>> cams, report = calibrate_cameras(corners, board, ["left", "right"], image_sizes=(640, 480))
    >>> cams[0].center.round(6).tolist()                  # the world is the first camera's frame
    [0.0, 0.0, 0.0]
    >>> def baseline(a, b):
    ...     return round(float(np.linalg.norm(b.center - a.center)), 3)
    >>> baseline(*cams), baseline(*rig)                   # mm, from the 25 mm squares
    (116.269, 116.269)
    >>> bool(report["reprojection_error_px"].max() < 1e-3)
    True
    """
    board = _check_board(board)
    lens = _LensModel.from_flags(flags)
    solver = _check_solver_options(solver_options)
    if origin not in _ORIGINS:
        raise ValueError(f"origin must be one of {list(_ORIGINS)}, got {origin!r}.")
    obs, names, sizes = _collect_views(views, board, camera_names, image_sizes)
    ref = _reference_index(reference_camera, names)
    obj = board.object_points()
    if min_corners is None:
        min_corners = board.n_corners if isinstance(board, Checkerboard) else 6

    fits = [
        _intrinsics(obs[c], obj, sizes[c], min_corners, lens.cv2_flags, name)
        for c, name in enumerate(names)
    ]
    rms = [fit[0] for fit in fits]
    poses = [fit[3] for fit in fits]
    extrinsics = _initial_extrinsics(poses, ref, names)
    problem = _BundleProblem(
        obs,
        obj,
        [[K[0, 0], K[1, 1], K[0, 2], K[1, 2], *d] for _, K, d, _ in fits],
        extrinsics,
        _initial_board_poses(poses, extrinsics, obs),
        ref=ref,
        free_intrinsics=lens.free,
    )
    ext, intr, adjusted_views, err, result = _bundle_adjust(problem, solver)
    R_all, t_all = _rodrigues(ext[:, :3]), ext[:, 3:]
    if origin == "board":
        R_all, t_all = _board_world(R_all, t_all, adjusted_views[min(poses[ref])])
    cameras = []
    for c, name in enumerate(names):
        fx, fy, cx, cy, *d = intr[c]
        K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
        cameras.append(Camera(name, K, d, R_all[c], t_all[c], size=sizes[c]))
    report = _calibration_report(obs, names, rms, err, problem.c_idx)
    report.attrs.update(
        origin=origin,
        reference_camera=names[ref],
        success=bool(result.success),
        message=str(result.message),
        cost=float(result.cost),
        nfev=int(result.nfev),
    )
    return cameras, report


def _reference_index(reference_camera: int | str, names: list[str]) -> int:
    """The index of the reference camera, given by name or index."""
    if isinstance(reference_camera, str):
        if reference_camera not in names:
            raise ValueError(f"reference_camera {reference_camera!r} is not one of {names}.")
        return names.index(reference_camera)
    ref = int(reference_camera)
    if not 0 <= ref < len(names):
        raise ValueError(
            f"reference_camera {reference_camera} is out of range for {len(names)} cameras."
        )
    return ref


def _board_world(
    R_all: np.ndarray, t_all: np.ndarray, board_pose: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The cameras' extrinsics in the frame of one adjusted board pose (Rodrigues, t).

    The board pose is in the old world (the reference camera's frame) and becomes the world:
    X_old = Rw X_new + tw.
    """
    Rw = _rodrigues(board_pose[None, :3])[0]
    tw = board_pose[3:]
    return R_all @ Rw, np.einsum("cij,j->ci", R_all, tw) + t_all


def _calibration_report(
    obs: np.ndarray, names: list[str], rms: Sequence[float], err: np.ndarray, c_obs: np.ndarray
) -> pd.DataFrame:
    """One row per camera: its views, points and reprojection errors (px)."""
    counts = np.isfinite(obs).all(axis=-1)
    rows = []
    for c in range(len(names)):
        e = err[c_obs == c]
        rows.append(
            {
                "n_views": int(counts[c].any(axis=1).sum()),
                "n_points": int(e.size),
                "intrinsic_rms_px": rms[c],
                "reprojection_error_px": float(e.mean()) if e.size else np.nan,
                "rms_px": float(np.sqrt(np.mean(e**2))) if e.size else np.nan,
                "max_px": float(e.max()) if e.size else np.nan,
            }
        )
    return pd.DataFrame(rows, index=pd.Index(names, name="camera"))
