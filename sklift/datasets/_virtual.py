"""Virtual cameras: training data for a lifter that works from any calibrated camera."""

from __future__ import annotations

import numbers
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from sklearn.utils import Bunch, check_random_state
from sklearn.utils._param_validation import Interval

from sklift.cameras import Camera
from sklift.utils import check_coordinate_bound, check_groups, sequence_ids, to_flat
from sklift.utils._params import validate_params

__all__ = ["look_at", "make_virtual_views"]

_UP = np.array([0.0, 0.0, 1.0])


def _check_range(value: Any, name: str, low: float, high: float) -> tuple[float, float]:
    lo, hi = (float(v) for v in np.broadcast_to(np.asarray(value, dtype=float), (2,)))
    if not (np.isfinite(lo) and np.isfinite(hi) and low <= lo <= hi <= high):
        raise ValueError(
            f"{name} must be a (low, high) pair with {low} <= low <= high <= {high}; got {value!r}."
        )
    return lo, hi


def look_at(
    center: ArrayLike,
    target: ArrayLike,
    *,
    name: str = "camera",
    K: ArrayLike | None = None,
    dist: ArrayLike | None = None,
    size: tuple[int, int] | None = None,
) -> Camera:
    """A camera at ``center`` whose optical axis points at ``target``, image ``y`` down.

    The image's ``y`` axis points as nearly as it can down the world's ``z`` axis (the world
    is ``z`` up): a side camera sees the floor at the bottom of its image.  A camera looking
    straight up or down has its image ``y`` axis along the world's ``-x``.

    Parameters
    ----------
    center : array-like of shape (3,)
        Optical centre in world coordinates (mm).
    target : array-like of shape (3,)
        The world point on the optical axis (mm); must differ from ``center``.
    name : str, default="camera"
        The camera's name.
    K : array-like of shape (3, 3), default=None
        Intrinsics; None gives ``fx = fy = 1000`` px and the principal point at the centre
        of ``size`` (or at 0).
    dist : array-like of shape (5,), default=None
        Distortion; None is none.
    size : tuple of int (width, height), default=None
        Image size in px.

    Returns
    -------
    camera : :class:`~sklift.cameras.Camera`
        The camera, pinhole with ``K`` and ``dist``, in the world frame of ``center``.

    Examples
    --------
    >>> from sklift.datasets import look_at
    >>> cam = look_at([0, -500, 0], [0, 0, 0])
    >>> cam.project([[0.0, 0.0, 0.0], [0.0, 0.0, 10.0]]).round(1)
    array([[  0.,   0.],
           [  0., -20.]])
    """
    center = np.asarray(center, dtype=float).reshape(3)
    target = np.asarray(target, dtype=float).reshape(3)
    axis = target - center
    norm = np.linalg.norm(axis)
    if not np.isfinite(norm) or norm == 0:
        raise ValueError(
            f"look_at needs a target apart from the centre; got {center} and {target}."
        )
    z = axis / norm
    down = -_UP if abs(z[2]) < 1 - 1e-9 else np.array([-1.0, 0.0, 0.0])
    x = np.cross(down, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    if K is None:
        cx, cy = (0.0, 0.0) if size is None else (size[0] / 2, size[1] / 2)
        K = [[1000.0, 0.0, cx], [0.0, 1000.0, cy], [0.0, 0.0, 1.0]]
    return Camera(name, K=K, dist=dist, R=R, t=-R @ center, size=size)


def _check_poses(poses: ArrayLike) -> np.ndarray:
    """``poses`` as a float array ``(n_frames, n_keypoints, 3)``, checked."""
    P = np.asarray(poses, dtype=float)
    if P.ndim == 2 and P.shape[1] % 3 == 0:
        P = P.reshape(len(P), -1, 3)
    if P.ndim != 3 or P.shape[2] != 3 or P.shape[0] == 0 or P.shape[1] == 0:
        raise ValueError(
            "poses must have shape (n_frames, n_keypoints, 3) or (n_frames, n_keypoints * 3) "
            f"with at least one frame and keypoint; got shape {np.shape(poses)}."
        )
    if np.isinf(P).any():
        raise ValueError("poses must be finite or NaN (a missing keypoint); got inf.")
    check_coordinate_bound(to_flat(P), what="poses")
    return P


def _rig_ranges(
    cameras: Camera | Sequence[Camera] | None,
    target: np.ndarray,
    distance: Any,
    focal_length: Any,
) -> tuple[tuple[float, float], tuple[float, float]]:
    """The ``(low, high)`` ranges of distance and focal length: given, or from ``cameras``."""
    rig = [cameras] if isinstance(cameras, Camera) else list(cameras or [])
    if any(not isinstance(c, Camera) for c in rig):
        raise TypeError("cameras must be a Camera or a list of Camera.")
    if distance is None:
        if rig:
            d = np.linalg.norm(np.stack([c.center for c in rig]) - target, axis=1)
            distance = (0.8 * d.min(), 1.2 * d.max())
        else:
            distance = (300.0, 1000.0)
    if focal_length is None:
        if rig:
            f = np.concatenate([[c.K[0, 0], c.K[1, 1]] for c in rig])
            focal_length = (0.9 * f.min(), 1.1 * f.max())
        else:
            focal_length = (800.0, 2000.0)
    dist_range = _check_range(distance, "distance", 1e-9, np.inf)
    return dist_range, _check_range(focal_length, "focal_length", 1e-9, np.inf)


def _draw_cameras(
    rng: np.random.RandomState,
    n_views: int,
    target: np.ndarray,
    az: tuple[float, float],
    el: tuple[float, float],
    dist_range: tuple[float, float],
    f_range: tuple[float, float],
) -> tuple[list[Camera], np.ndarray, np.ndarray, np.ndarray]:
    """``n_views`` cameras aimed at ``target``, and their azimuths, elevations, distances."""
    azim = rng.uniform(*az, size=n_views)
    # Uniform over the sphere's band between the two elevations, not in angle.
    sin_el = rng.uniform(*np.sin(np.radians(el)), size=n_views)  # type: ignore[call-overload]
    elev = np.degrees(np.arcsin(sin_el))
    dist = np.exp(rng.uniform(*np.log(dist_range), size=n_views))  # type: ignore[call-overload]
    focal = rng.uniform(*f_range, size=n_views)
    a, e = np.radians(azim), np.radians(elev)
    offsets = np.stack([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)], axis=1)
    centers = target + dist[:, None] * offsets
    size = (1280, 1024)
    views = [
        look_at(
            centers[i],
            target,
            name=f"virtual{i}",
            K=[[focal[i], 0.0, size[0] / 2], [0.0, focal[i], size[1] / 2], [0.0, 0.0, 1.0]],
            size=size,
        )
        for i in range(n_views)
    ]
    return views, azim, elev, dist


@validate_params(
    {
        "poses": ["array-like"],
        "n_views": [Interval(numbers.Integral, 1, None, closed="left")],
        "cameras": [Camera, list, tuple, None],
        "azimuth": [tuple, list],
        "elevation": [tuple, list],
        "distance": [tuple, list, None],
        "focal_length": [tuple, list, None],
        "noise": [Interval(numbers.Real, 0, None, closed="left")],
        "groups": ["array-like", None],
        "random_state": ["random_state"],
    },
    prefer_skip_nested_validation=True,
)
def make_virtual_views(
    poses: ArrayLike,
    *,
    n_views: int = 16,
    cameras: Camera | Sequence[Camera] | None = None,
    azimuth: tuple[float, float] = (-180.0, 180.0),
    elevation: tuple[float, float] = (-90.0, 85.0),
    distance: tuple[float, float] | None = None,
    focal_length: tuple[float, float] | None = None,
    noise: float = 0.0,
    groups: ArrayLike | None = None,
    random_state: int | np.random.RandomState | None = None,
) -> Bunch:
    """See 3D poses through random virtual cameras: 2D training data for any camera.

    Each virtual camera stands still, as a real one does, at a random azimuth and elevation
    around the animal's arena and a random distance from it, and looks at the centre of
    ``poses`` (the mean keypoint position, returned as ``target``); the animal moves in its
    field of view.  Every pose is projected through every camera
    (pinhole, no distortion).  With the 3D poses as targets, the result trains a
    :class:`~sklift.lifting.CameraLifter`, which then lifts from any calibrated camera,
    including cameras of a rig it never saw.

    Parameters
    ----------
    poses : array-like of shape (n_frames, n_keypoints, 3) or (n_frames, n_keypoints * 3)
        3D poses in mm in the arena frame (``z`` up, the floor at ``z = 0``); NaN keypoints
        project to NaN.
    n_views : int, default=16
        Number of virtual cameras.
    cameras : :class:`~sklift.cameras.Camera` or list of Camera, default=None
        A real rig to draw around: the distances span its cameras' distances to the centre
        of ``poses`` (from 0.8 times the smallest to 1.2 times the largest) and the focal
        lengths theirs (0.9 to 1.1 times).  Their positions and orientations are *not*
        reused: the virtual cameras stand anywhere in ``azimuth`` and ``elevation``.
    azimuth : (low, high), default=(-180, 180)
        Range of the cameras' azimuths about the vertical axis through the centre of
        ``poses``, degrees.
    elevation : (low, high), default=(-90, 85)
        Range of the cameras' elevations above the floor plane seen from the centre of
        ``poses``, degrees: -90 looks straight up through a glass floor, 0 from the side, 90
        straight down.
    distance : (low, high), default=None
        Range of the distances to that centre in mm, drawn log-uniformly.  None: from
        ``cameras``, else ``(300, 1000)``.
    focal_length : (low, high), default=None
        Range of ``fx = fy`` in px.  None: from ``cameras``, else ``(800, 2000)``.  Only the
        pixel ``noise`` depends on it: a lifter sees normalised camera coordinates.
    noise : float, default=0.0
        Standard deviation of Gaussian noise added to every pixel coordinate (px).
    groups : array-like of shape (n_frames,), default=None
        Sequence ids of the frames (see :func:`sklift.utils.sequence_ids`); None is one
        sequence in time order.
    random_state : int, RandomState instance or None, default=None
        Draws the cameras and the noise.

    Returns
    -------
    data : :class:`~sklearn.utils.Bunch`
        - ``X`` : ndarray of shape (n_views * n_frames, n_keypoints * 2), the pixels, view
          after view (``x, y`` per keypoint).
        - ``y`` : ndarray of shape (n_views * n_frames, n_keypoints * 3), the 3D poses in the
          arena frame (each frame once per view).
        - ``camera_index`` : ndarray of int of shape (n_views * n_frames,), each row's
          camera in ``cameras``.
        - ``groups`` : ndarray of int of shape (n_views * n_frames,), sequence ids: one
          sequence per camera and input sequence, so that a temporal lifter never takes a
          window across two cameras.
        - ``cameras`` : list of ``n_views`` :class:`~sklift.cameras.Camera`, ``virtual0``, ...
        - ``azimuth``, ``elevation``, ``distance`` : ndarray of shape (n_views,), each
          camera's placement (degrees, degrees, mm).
        - ``target`` : ndarray of shape (3,), the point every camera looks at: the mean
          keypoint position of ``poses`` (to aim elsewhere, shift the poses: every camera's
          placement is relative to it).

    See Also
    --------
    sklift.lifting.CameraLifter : Lifts from any calibrated camera; trains on these views.
    look_at : One camera aimed at a point.

    Examples
    --------
    >>> from sklift.datasets import load_mouse3d, make_virtual_views
    >>> mouse = load_mouse3d()
    >>> views = make_virtual_views(mouse.poses[:100], n_views=4, random_state=0)
    >>> views.X.shape, views.y.shape, len(views.cameras)
    ((400, 68), (400, 102), 4)
    """
    P = _check_poses(poses)
    seq = sequence_ids(P.reshape(len(P), -1), check_groups(groups, len(P)))
    target = _aim(P)
    az = _check_range(azimuth, "azimuth", -360.0, 360.0)
    el = _check_range(elevation, "elevation", -90.0, 90.0)
    dist_range, f_range = _rig_ranges(cameras, target, distance, focal_length)
    rng = check_random_state(random_state)
    views, azim, elev, dist = _draw_cameras(rng, n_views, target, az, el, dist_range, f_range)
    data = _film_views(P, views, seq, noise, rng)
    return Bunch(**data, cameras=views, azimuth=azim, elevation=elev, distance=dist, target=target)


def _aim(P: np.ndarray) -> np.ndarray:
    """The point the cameras look at, ``(3,)``: the mean keypoint position of the poses."""
    if np.isnan(P).all():
        raise ValueError("poses are all NaN: no pose to aim the cameras at.")
    return np.nanmean(P, axis=(0, 1))


def _film_views(
    P: np.ndarray, views: list[Camera], seq: np.ndarray, noise: float, rng: np.random.RandomState
) -> dict[str, np.ndarray]:
    """``X``, ``y``, ``camera_index`` and ``groups``: every pose seen by every camera."""
    n, n_keypoints = P.shape[:2]
    n_views = len(views)
    # (n_views, n, K, 2): one matrix product per camera, all frames at once.
    X = np.stack([cam.project(P) for cam in views])
    if noise > 0:
        X += rng.normal(scale=noise, size=X.shape)
    seq_ids = np.unique(seq, return_inverse=True)[1]
    n_seq = int(seq_ids.max()) + 1
    camera_index = np.repeat(np.arange(n_views), n)
    return {
        "X": X.reshape(n_views * n, n_keypoints * 2),
        "y": np.tile(P.reshape(n, n_keypoints * 3), (n_views, 1)),
        "camera_index": camera_index,
        "groups": camera_index * n_seq + np.tile(seq_ids, n_views),
    }
