"""The paper's orthogonal triangulation: x, y from the bottom camera, z from the side cameras."""

from __future__ import annotations

import numbers
import warnings

import numpy as np
import pandas as pd
from sklearn.base import BaseEstimator, TransformerMixin, _fit_context
from sklearn.exceptions import NotFittedError
from sklearn.utils import Bunch
from sklearn.utils._param_validation import HasMethods, Interval, StrOptions
from sklearn.utils.validation import _check_feature_names_in, check_is_fitted, validate_data

from sklift.cameras._camera import Camera
from sklift.cameras._height import (
    FloorHomography,
    HeightCalibrator,
    calibrate_heights,
    fit_floor_homography,
)
from sklift.preprocessing import fill_gaps
from sklift.triangulation._common import flat_to_multiview, resolve_keypoints
from sklift.utils import check_groups, check_multiview, make_feature_names, to_flat
from sklift.utils._threads import one_blas_thread

__all__ = ["OrthogonalTriangulator", "triangulate_orthogonal"]

# The parallax correction iterates x, y <- ray(z), z <- heights(x, y).  Each round shrinks the
# change by about |dz/dxy| * |dxy/dz| ~ 0.06 * 0.3 with the simulated rig, so a few rounds reach
# the tolerance.
_PARALLAX_TOL = 1e-3  # mm
_PARALLAX_MAX_ITER = 10


# --------------------------------------------------------------------------------------------
# The geometry, on validated arrays
# --------------------------------------------------------------------------------------------


def _fill(a, fill, span, max_gap, groups):
    """Fill NaN runs of ``a`` (n_frames, ...) over time, per sequence; ``fill=None``: as is."""
    if fill is None:
        return a
    flat = a.reshape(a.shape[0], -1)
    return fill_gaps(flat, method=fill, span=span, max_gap=max_gap, groups=groups).reshape(a.shape)


def _predict(calibrator, v, xy):
    """Heights from one calibrator for rows ``[v, x, y]``."""
    X = np.column_stack([v, xy])
    names = getattr(calibrator, "feature_names_in_", None)
    if names is not None:
        X = pd.DataFrame(X, columns=names)
    return np.asarray(calibrator.predict(X), dtype=float).reshape(-1)


def _side_heights(v, side_ok, xy, calibrators, outlier_threshold=None):
    """Mean height over the side cameras with a reliable view.

    Parameters
    ----------
    v : ndarray of shape (n_frames, n_side, n_keypoints)
        Pixel rows in the side cameras.
    side_ok : ndarray of shape (n_frames, n_side, n_keypoints), bool
        Reliable side views.
    xy : ndarray of shape (n_frames, n_keypoints, 2)
        Floor positions used by the calibrators (NaN: no height).
    calibrators : list of fitted regressors, one per side camera
        Height calibrators on ``[v, x, y]``.
    outlier_threshold : float, default=None
        With three or more views, a view whose height is further than this (mm) from their
        median is left out; two views further apart than this are both left out.

    Returns
    -------
    z : ndarray of shape (n_frames, n_keypoints)
        NaN where no side camera gives a height.
    used : ndarray of shape (n_frames, n_side, n_keypoints), bool
        Which camera gave a height.
    rejected : ndarray of shape (n_frames, n_side, n_keypoints), bool
        Reliable views left out as outliers.
    """
    has_xy = np.isfinite(xy).all(axis=-1)
    used = side_ok & has_xy[:, None]
    heights = np.zeros(used.shape)
    for s, calibrator in enumerate(calibrators):  # a loop over the side cameras only
        ok = used[:, s]
        if ok.any():
            heights[:, s][ok] = _predict(calibrator, v[:, s][ok], xy[ok])
    rejected = np.zeros(used.shape, dtype=bool)
    count = used.sum(axis=1)
    if outlier_threshold is not None and np.any(count >= 2):
        with np.errstate(invalid="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN slices: no view
            median = np.nanmedian(np.where(used, heights, np.nan), axis=1)
            deviation = np.abs(heights - median[:, None])
        # Two views: each lies half their difference from the median.
        limit = np.where(count >= 3, outlier_threshold, outlier_threshold / 2)
        rejected = used & (count >= 2)[:, None] & (deviation > limit[:, None])
        used = used & ~rejected
        count = used.sum(axis=1)
    total = np.where(used, heights, 0.0).sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        z = np.where(count > 0, total / np.maximum(count, 1), np.nan)
    return z, used, rejected


def _parallax(floor, z, center):
    """Points at height ``z`` on the bottom camera's rays through the floor points ``floor``.

    The ray from the camera centre ``c`` through the floor point ``p`` (``z = 0``) reaches height
    ``z`` at ``c + (p - c) (z - c_z) / (0 - c_z)``.  Where ``z`` is NaN the floor point is kept.
    """
    scale = (z - center[2]) / (-center[2])
    scale = np.where(np.isfinite(scale), scale, 1.0)
    return center[:2] + (floor - center[:2]) * scale[..., None]


def _orthogonal(
    values,
    bottom_index,
    side_index,
    floor_map,
    calibrators,
    *,
    likelihood_threshold,
    bottom_threshold,
    fill,
    span,
    max_gap,
    groups,
    center,
    outlier_threshold=None,
):
    """Orthogonal triangulation of validated detections (n_frames, n_cameras, n_keypoints, 3)."""
    n_frames, _, n_kp, _ = values.shape
    bottom = values[:, bottom_index]  # (F, K, 3)
    with np.errstate(invalid="ignore"):
        xy_ok = (bottom[..., 2] > bottom_threshold) & np.isfinite(bottom[..., :2]).all(axis=-1)
    floor = np.asarray(floor_map.transform(bottom[..., :2]), dtype=float).reshape(n_frames, n_kp, 2)
    xy_ok &= np.isfinite(floor).all(axis=-1)
    floor = np.where(xy_ok[..., None], floor, np.nan)
    floor = _fill(floor, fill, span, max_gap, groups)

    side = values[:, side_index]  # (F, S, K, 3)
    with np.errstate(invalid="ignore"):
        side_ok = (side[..., 2] > likelihood_threshold) & np.isfinite(side[..., :2]).all(axis=-1)
    v = side[..., 1]

    xy = floor
    z_meas, used, rejected = _side_heights(v, side_ok, xy, calibrators, outlier_threshold)
    z = _fill(z_meas, fill, span, max_gap, groups)
    n_iter = 0
    while center is not None and n_iter < _PARALLAX_MAX_ITER:
        xy_new = _parallax(floor, z, center)
        delta = np.nanmax(np.abs(xy_new - xy), initial=0.0)
        xy = xy_new
        z_meas, used, rejected = _side_heights(v, side_ok, xy, calibrators, outlier_threshold)
        z = _fill(z_meas, fill, span, max_gap, groups)
        n_iter += 1
        if not delta > _PARALLAX_TOL:
            break
    poses = np.concatenate([xy, z[..., None]], axis=-1)
    z_ok = np.isfinite(z_meas)
    measured = xy_ok & z_ok
    finite = np.isfinite(poses).all(axis=-1)
    return Bunch(
        poses=poses,
        measured=measured,
        xy_measured=xy_ok,
        z_measured=z_ok,
        filled=finite & ~measured,
        n_side_cameras=used.sum(axis=1),
        n_side_rejected=rejected.sum(axis=1),
        side_used=used,
        n_parallax_iterations=n_iter,
    )


def _coverage(result, keypoints, side_cameras):
    """The coverage table of a triangulation result."""
    columns = {
        "xy_measured": result.xy_measured,
        "z_measured": result.z_measured,
        "measured": result.measured,
        "filled": result.filled,
        "missing": ~np.isfinite(result.poses).all(axis=-1),
        "side_rejected": result.n_side_rejected > 0,
    }
    for s, cam in enumerate(side_cameras):
        columns[f"z_from_{cam}"] = result.side_used[:, s]
    n_frames = result.poses.shape[0]
    data = {
        name: np.append(mask.mean(axis=0), mask.mean()) if n_frames else np.nan
        for name, mask in columns.items()
    }
    return pd.DataFrame(data, index=pd.Index([*keypoints, "(all)"], name="keypoint"))


# --------------------------------------------------------------------------------------------
# Validation of the calibration and the detections
# --------------------------------------------------------------------------------------------


def _check_calibrators(height_calibrators, bottom):
    if not isinstance(height_calibrators, dict) or not height_calibrators:
        raise ValueError(
            "height_calibrators must be a non-empty dict {side camera name: fitted "
            f"HeightCalibrator}}, got {height_calibrators!r}."
        )
    names = [str(k) for k in height_calibrators]
    if bottom in names:
        raise ValueError(
            f"The bottom camera {bottom!r} cannot also be a side camera in height_calibrators."
        )
    calibrators = list(height_calibrators.values())
    for name, cal in zip(names, calibrators, strict=True):
        if not hasattr(cal, "predict"):
            raise ValueError(
                f"height_calibrators[{name!r}] must be a fitted regressor (HeightCalibrator), "
                f"got {type(cal).__name__}."
            )
        try:
            check_is_fitted(cal)
        except NotFittedError as err:
            raise ValueError(
                f"height_calibrators[{name!r}] is not fitted. Fit it on calibration data "
                "(calibrate_heights). A clone of a triangulator copies its calibrators unfitted "
                "unless they are wrapped in sklearn.frozen.FrozenEstimator, as "
                "calibrate_heights and OrthogonalTriangulator.from_calibration do."
            ) from err
        n_in = getattr(cal, "n_features_in_", 3)
        if n_in != 3:
            raise ValueError(
                f"height_calibrators[{name!r}] was fitted on {n_in} column(s); the triangulator "
                "gives it the 3 columns [v, x, y] (pixel row, floor position in mm)."
            )
    return names, calibrators


def _check_center(bottom_camera, parallax_correction):
    if bottom_camera is None:
        if parallax_correction:
            raise ValueError(
                "parallax_correction=True needs bottom_camera: the bottom camera (a Camera) or "
                "its optical centre (x, y, z) in mm in the floor's frame."
            )
        return None
    center = (
        bottom_camera.center
        if isinstance(bottom_camera, Camera)
        else np.asarray(bottom_camera, dtype=float).ravel()
    )
    if center.shape != (3,) or not np.isfinite(center).all():
        raise ValueError(
            "bottom_camera must be a Camera or the camera centre (x, y, z) in mm, got "
            f"{bottom_camera!r}."
        )
    if not center[2] < 0:
        raise ValueError(
            f"The bottom camera's centre must be below the floor (z < 0), got z = {center[2]}."
        )
    return np.array(center, dtype=float) if parallax_correction else None


def _resolve_layout(X, cameras, bottom, side, keypoints, fitted_keypoints=None):
    """Detections -> (values (F, C, K, 3) with cameras [bottom, *side], keypoints, flat)."""
    wanted = [bottom, *side]
    kps = fitted_keypoints if fitted_keypoints is not None else keypoints
    if isinstance(X, pd.DataFrame) and isinstance(X.columns, pd.MultiIndex):
        present = list(dict.fromkeys(X.columns.remove_unused_levels().get_level_values(0)))
        missing = [c for c in wanted if c not in present]
        if missing:
            raise ValueError(
                f"Camera(s) {missing} of the calibration (bottom {bottom!r}, side cameras "
                f"{side}) are not in the detections, which have cameras {present}."
            )
        values, _, kps = check_multiview(X, cameras=wanted, keypoints=kps)
        return values, list(kps), values.reshape(values.shape[0], -1)
    names = wanted if cameras is None else [str(c) for c in cameras]
    missing = [c for c in wanted if c not in names]
    if missing:
        raise ValueError(
            f"Camera(s) {missing} of the calibration (bottom {bottom!r}, side cameras {side}) are "
            f"not among cameras={names}, the names of the detections' camera axis."
        )
    if isinstance(X, pd.DataFrame):
        ndim = 2
    else:
        ndim = X.ndim if hasattr(X, "ndim") else np.asarray(X).ndim
    if ndim == 4:
        values, _, _ = check_multiview(X, cameras=names)
        flat = values.reshape(values.shape[0], -1)
    else:
        flat = X
        values = None
    return values, kps, flat


class OrthogonalTriangulator(TransformerMixin, BaseEstimator):
    """The paper's orthogonal triangulation: x, y from the bottom view, z from the side views.

    For every frame and keypoint:

    - ``x, y``: the bottom camera's detection, mapped to the floor by ``floor_map``, if its
      likelihood exceeds ``bottom_threshold``;
    - ``z``: each side camera whose detection's likelihood exceeds ``likelihood_threshold``
      (the paper: ``p > 0.95``) turns its pixel row into a height with its calibrator, given
      ``x, y``; the heights are averaged over those cameras;
    - points without a reliable bottom view (their ``x, y``) or without any reliable side view
      (their ``z``) are filled over time with an exponentially weighted moving average
      (``fill="ewma"``, :func:`sklift.preprocessing.fill_gaps`), never across a sequence
      boundary (``groups``).  The paper fills its 14 % of frames without a side view this way.

    The bottom camera sees a point above the floor where its line of sight crosses the floor,
    so ``x, y`` taken on the floor are off by the parallax (a point at height ``z`` and
    distance ``r`` from the camera's axis lies ``r z / h`` further out, ``h`` the camera's
    depth below the floor: 2.5 mm for ``r = 100`` mm, ``z = 15`` mm, ``h = 600`` mm).
    ``parallax_correction=True`` moves each point along the bottom camera's ray to its height,
    and iterates, since the height depends on ``x, y`` through the calibration.  It needs the
    bottom camera's optical centre (``bottom_camera``), which the floor homography alone
    cannot give for a camera that looks straight at the floor (focal length and distance
    trade off).

    ``transform`` returns the poses; :meth:`triangulate` also returns which points were
    measured and filled and a coverage table; neither changes the fitted state.

    Parameters
    ----------
    floor_map : FloorHomography
        Bottom-camera pixels to floor ``x, y`` in mm (any object with ``transform``).
    height_calibrators : dict of str to fitted HeightCalibrator
        One per side camera, keyed by camera name, each fitted on ``[v, x, y]`` (see
        :func:`~sklift.cameras.calibrate_heights`, which wraps them in
        :class:`~sklearn.frozen.FrozenEstimator` so that clones keep them).
    bottom : str, default="bottom"
        Name of the bottom camera.
    cameras : sequence of str, default=None
        Names of the cameras on the camera axis of array input (default
        ``[bottom, *height_calibrators]``); ignored for a DataFrame, whose cameras are found by
        name (others are ignored).
    keypoints : sequence of str, default=None
        Keypoint names for array input (default ``kp0, kp1, ...``), or the keypoints to use from
        a DataFrame (default all).
    likelihood_threshold : float in [0, 1], default=0.95
        A side-camera detection is used when its likelihood exceeds it.
    bottom_threshold : float in [0, 1], default=0.6
        A bottom-camera detection is used when its likelihood exceeds it; others are filled.
        The paper states none.  With the simulated detector, a low-likelihood bottom detection
        is mostly an occluded guess about 15 px (7 mm) off, worse than a fill, while a hard
        detection (likelihood 0.5 to 0.95, three times the noise, e.g. a fast paw) is still
        better than a fill.  Over three simulated sessions of 2000 frames (parallax corrected)
        the mean 3D error over all points was 1.84, 1.48, 1.46, 1.49, 1.59 and 1.64 mm for
        thresholds 0, 0.5, 0.6, 0.7, 0.8 and 0.95 (p95 9.4, 5.3, 5.1, 5.0, 5.1 and 5.6 mm;
        ``benchmarks/bench_orthogonal.py``), hence 0.6.  ``None`` uses
        ``likelihood_threshold``.
    fill : {"ewma", "linear"} or None, default="ewma"
        How points without a reliable view are filled over time; None leaves them NaN.
    span : float, default=5
        Span in frames of the EWMA.
    max_gap : int, default=None
        Longest gap (frames) that is filled; None fills all.
    parallax_correction : bool, default=False
        Correct ``x, y`` for the bottom camera's parallax; needs ``bottom_camera``.
    bottom_camera : Camera or array-like of shape (3,), default=None
        The bottom camera, or its optical centre in mm (world frame: floor ``z = 0``, ``z``
        up, so its ``z`` is negative); only the centre is used.
    outlier_threshold : float, default=None
        Leave out side views that disagree (mm), beyond the paper: with three or more reliable
        side views, a view whose height is further than this from their median; with two,
        both when they are further apart than this (the height is then filled over time).
        A confident wrong detection (a left/right swap, a jump of tens of px) passes any
        likelihood threshold, and averaging spreads it over the point. None (the paper's
        method) averages every reliable view.  On the simulator (2000 frames, 0.5 % confident
        outliers, parallax corrected), 5 mm takes the error of the points that a side camera
        got wrong from 2.74 to 0.91 mm median (p95 10.2 to 3.0 mm), and of all measured
        points from 2.07 to 1.81 mm p95, with no view left out of noise-free detections
        (``benchmarks/bench_orthogonal.py``).

    Attributes
    ----------
    camera_names_ : list of str
        ``[bottom, *side_cameras_]``.
    side_cameras_ : list of str
        Side cameras, in the order of ``height_calibrators``.
    keypoints_ : list of str
        Keypoint names of the output.
    bottom_center_ : ndarray of shape (3,) or None
        The centre used for the parallax correction.
    n_features_in_ : int
    feature_names_in_ : ndarray of str
        Only for a flat DataFrame X with string column names.

    See Also
    --------
    triangulate_orthogonal : The function twin.
    sklift.cameras.calibrate_heights : The height calibrators.
    sklift.cameras.fit_floor_homography : The floor map.
    sklift.datasets.coverage_report : How often each camera detects each keypoint reliably.

    Notes
    -----
    ``X`` is a DataFrame with column MultiIndex ``(camera, keypoint, coord)``, coord ``x, y,
    likelihood`` (:func:`sklift.io.read_dlc`), an array ``(n_frames, n_cameras, n_keypoints,
    3)``, or a flat array ``(n_frames, n_cameras * n_keypoints * 3)`` in the DataFrame's column
    order.  Rows are frames in time order; ``groups`` (a sequence id per row) is passed to
    :meth:`transform`; with metadata routing enabled, ``transform`` requests it by default.

    Examples
    --------
    >>> from sklift.datasets import simulate_calibration_session, simulate_session
    >>> from sklift.triangulation import OrthogonalTriangulator
    >>> calib = simulate_calibration_session(random_state=0)
    >>> tri = OrthogonalTriangulator.from_calibration(calib)
    >>> session = simulate_session(n_frames=200, random_state=0)
    >>> poses = tri.fit_transform(session.detections)
    >>> poses.shape
    (200, 24)
    >>> tri.get_feature_names_out()[:3].tolist()
    ['nose_x', 'nose_y', 'nose_z']
    >>> result = tri.triangulate(session.detections)
    >>> result.coverage.columns[:5].tolist()
    ['xy_measured', 'z_measured', 'measured', 'filled', 'missing']
    """

    _parameter_constraints: dict = {
        "floor_map": [HasMethods(["transform"])],
        "height_calibrators": [dict],
        "bottom": [str],
        "cameras": ["array-like", None],
        "keypoints": ["array-like", None],
        "likelihood_threshold": [Interval(numbers.Real, 0, 1, closed="both")],
        "bottom_threshold": [Interval(numbers.Real, 0, 1, closed="both"), None],
        "fill": [StrOptions({"ewma", "linear"}), None],
        "span": [Interval(numbers.Real, 1, None, closed="left")],
        "max_gap": [Interval(numbers.Integral, 1, None, closed="left"), None],
        "parallax_correction": ["boolean"],
        "bottom_camera": [Camera, "array-like", None],
        "outlier_threshold": [Interval(numbers.Real, 0, None, closed="neither"), None],
    }

    # Sequence ids reach transform whenever metadata routing passes them: a fill must never
    # cross a sequence boundary.
    __metadata_request__transform = {"groups": True}

    def __init__(
        self,
        floor_map,
        height_calibrators,
        *,
        bottom="bottom",
        cameras=None,
        keypoints=None,
        likelihood_threshold=0.95,
        bottom_threshold=0.6,
        fill="ewma",
        span=5,
        max_gap=None,
        parallax_correction=False,
        bottom_camera=None,
        outlier_threshold=None,
    ):
        self.floor_map = floor_map
        self.height_calibrators = height_calibrators
        self.bottom = bottom
        self.cameras = cameras
        self.keypoints = keypoints
        self.likelihood_threshold = likelihood_threshold
        self.bottom_threshold = bottom_threshold
        self.fill = fill
        self.span = span
        self.max_gap = max_gap
        self.parallax_correction = parallax_correction
        self.bottom_camera = bottom_camera
        self.outlier_threshold = outlier_threshold

    @classmethod
    def _test_instance(cls):
        """A bottom and one side camera, for scikit-learn's estimator checks."""
        from sklearn.frozen import FrozenEstimator

        rng = np.random.default_rng(0)
        X = rng.uniform([0, -100, -100], [1000, 100, 100], size=(30, 3))
        y = 80.0 - 0.08 * X[:, 0] + 0.01 * X[:, 1]
        calibrator = FrozenEstimator(HeightCalibrator(degree=1).fit(X, y))
        return cls(FloorHomography(np.eye(3)), {"side": calibrator})

    @classmethod
    def from_calibration(
        cls,
        calibration_detections,
        heights=None,
        floor_points=None,
        floor_pixels=None,
        *,
        bottom="bottom",
        side_cameras=None,
        base="base",
        markers=None,
        degree=2,
        distance="floor_position",
        camera_positions=None,
        calibration_threshold=0.95,
        bottom_camera=None,
        **params,
    ):
        """Calibrate from a cylinder recording and build the triangulator in one call.

        Fits the floor homography on the floor marks (undistorting with ``bottom_camera`` when
        it is a :class:`~sklift.cameras.Camera`) and one height calibrator per side camera
        (:func:`~sklift.cameras.calibrate_heights`).

        Parameters
        ----------
        calibration_detections : DataFrame, array-like or Bunch
            Multi-view detections of the calibration cylinder, or the Bunch of
            :func:`sklift.datasets.simulate_calibration_session` (then ``heights``,
            ``floor_points`` and ``floor_pixels`` default to its own).
        heights : array-like of shape (n_markers,)
            Marker heights in mm.
        floor_points : array-like of shape (n_marks, 2) or (n_marks, 3)
            Floor marks in mm.
        floor_pixels : array-like of shape (n_marks, 2)
            Their pixels in the bottom camera.
        bottom : str, default="bottom"
            The bottom camera.
        side_cameras : sequence of str, default=None
            Side cameras to calibrate; default every camera but ``bottom``.
        base : str, default="base"
            The keypoint of the cylinder's base.
        markers : sequence of str, default=None
            The marker keypoints, in the order of ``heights``; default every keypoint but
            ``base``.
        degree : int, default=2
            Polynomial degree of the height calibrators.
        distance : {"floor_position", "camera_distance"}, default="floor_position"
            What the height calibrators regress on besides the pixel row (see
            :class:`~sklift.cameras.HeightCalibrator`).
        camera_positions : dict of str to Camera or array-like of shape (2,) or (3,), \
default=None
            Each side camera's position, needed with ``distance="camera_distance"``.
        calibration_threshold : float, default=0.95
            Likelihood above which calibration detections are used.
        bottom_camera : Camera or array-like of shape (3,), default=None
            Passed to the triangulator (parallax correction); a Camera also undistorts the
            floor marks.
        **params
            Other parameters of the triangulator.

        Returns
        -------
        triangulator : OrthogonalTriangulator
            Not fitted yet (``fit`` checks the detections against the calibration).

        See Also
        --------
        sklift.io.write_orthogonal_calibration : Save the calibration as a JSON file.

        Examples
        --------
        >>> from sklift.datasets import simulate_calibration_session
        >>> from sklift.triangulation import OrthogonalTriangulator
        >>> calib = simulate_calibration_session(n_positions=30, random_state=0)
        >>> tri = OrthogonalTriangulator.from_calibration(calib, heights=calib.heights)
        >>> sorted(tri.height_calibrators)
        ['side1', 'side2', 'side3', 'side4']
        >>> bool(tri.floor_map.rmse < 1.0)   # mm, on the floor marks
        True
        """
        if isinstance(calibration_detections, dict) and "detections" in calibration_detections:
            calib = calibration_detections
            heights = calib["heights"] if heights is None else heights
            floor_points = calib["floor_points"] if floor_points is None else floor_points
            floor_pixels = calib["floor_pixels"] if floor_pixels is None else floor_pixels
            calibration_detections = calib["detections"]
        missing = [
            n
            for n, v in (
                ("heights", heights),
                ("floor_points", floor_points),
                ("floor_pixels", floor_pixels),
            )
            if v is None
        ]
        if missing:
            raise ValueError(f"from_calibration needs {', '.join(missing)}.")
        camera = bottom_camera if isinstance(bottom_camera, Camera) else None
        floor_map = fit_floor_homography(floor_pixels, floor_points, camera=camera)
        result = calibrate_heights(
            calibration_detections,
            heights,
            floor_map,
            cameras=side_cameras,
            bottom=bottom,
            base=base,
            markers=markers,
            degree=degree,
            distance=distance,
            camera_positions=camera_positions,
            likelihood_threshold=calibration_threshold,
            cv=None,
        )
        return cls(
            floor_map,
            result.calibrators,
            bottom=bottom,
            bottom_camera=bottom_camera,
            **params,
        )

    def _check_setup(self):
        side, calibrators = _check_calibrators(self.height_calibrators, self.bottom)
        center = _check_center(self.bottom_camera, self.parallax_correction)
        return side, calibrators, center

    def _validate(self, X, reset, side):
        """Detections -> (values (F, 1 + n_side, K, 3), keypoints); sets n_features_in_."""
        kp_param = None if self.keypoints is None else [str(k) for k in self.keypoints]
        wanted = [self.bottom, *side]
        names = wanted if self.cameras is None else [str(c) for c in self.cameras]
        values, kps, flat = _resolve_layout(
            X,
            self.cameras,
            self.bottom,
            side,
            kp_param,
            fitted_keypoints=None if reset else self.keypoints_,
        )
        is_frame = isinstance(X, pd.DataFrame) and isinstance(X.columns, pd.MultiIndex)
        if values is None:  # flat 2D input
            flat = validate_data(
                self, flat, reset=reset, ensure_all_finite="allow-nan", dtype=np.float64
            )
            values = flat_to_multiview(flat, names)
        else:
            validate_data(self, flat, reset=reset, ensure_all_finite="allow-nan")
        if not is_frame:
            values = values[:, [names.index(c) for c in wanted]]
        return values, resolve_keypoints(
            self, X, values.shape[2], reset, frame_keypoints=kps if is_frame else None
        )

    @_fit_context(prefer_skip_nested_validation=True)
    def fit(self, X, y=None):
        """Check the calibration and the detections against each other.

        Parameters
        ----------
        X : DataFrame or array-like of shape (n_frames, n_cameras * n_keypoints * 3)
            Detections, see the class notes.
        y : None
            Ignored.

        Returns
        -------
        self : OrthogonalTriangulator
            The fitted estimator.
        """
        side, _, center = self._check_setup()
        values, keypoints = self._validate(X, reset=True, side=side)
        if not np.isfinite(values[:, 0, :, :2]).any():
            raise ValueError(
                f"The bottom camera {self.bottom!r} has no detection at all (every x, y is "
                "NaN); the orthogonal method takes x, y from it."
            )
        threshold = self._bottom_threshold()
        with np.errstate(invalid="ignore"):
            if not (values[:, 0, :, 2] > threshold).any():
                warnings.warn(
                    f"No detection of the bottom camera {self.bottom!r} has a likelihood above "
                    f"bottom_threshold={threshold}; every x, y will be NaN.",
                    UserWarning,
                    stacklevel=2,
                )
            reliable = (values[:, 1:, :, 2] > self.likelihood_threshold).any(axis=(0, 2))
        silent = [c for c, ok in zip(side, reliable, strict=True) if not ok]
        if silent:
            warnings.warn(
                f"Side camera(s) {silent} have no detection with a likelihood above "
                f"likelihood_threshold={self.likelihood_threshold}; they give no height (the "
                "coverage table of triangulate shows z_from_<camera> = 0).",
                UserWarning,
                stacklevel=2,
            )
        self.side_cameras_ = side
        self.camera_names_ = [self.bottom, *side]
        self.bottom_center_ = center
        self.keypoints_ = keypoints
        return self

    def _bottom_threshold(self):
        return self.likelihood_threshold if self.bottom_threshold is None else self.bottom_threshold

    def triangulate(self, X, groups=None):
        """Triangulate, and report what was measured and what was filled.

        Parameters
        ----------
        X : DataFrame or array-like of shape (n_frames, n_cameras * n_keypoints * 3)
            Detections as in :meth:`fit`.
        groups : array-like of shape (n_frames,), default=None
            Sequence id per row; no fill crosses a sequence boundary.

        Returns
        -------
        result : :class:`~sklearn.utils.Bunch`
            - ``poses``: ndarray of shape (n_frames, n_keypoints, 3), mm.
            - ``measured``: (n_frames, n_keypoints) bool, ``x, y`` and ``z`` both measured.
            - ``xy_measured``, ``z_measured``: the same per coordinate (``z`` is measured when a
              side camera gives it, also on filled ``x, y``).
            - ``filled``: finite but not fully measured.
            - ``n_side_cameras``: (n_frames, n_keypoints) int, side cameras averaged for ``z``.
            - ``n_side_rejected``: (n_frames, n_keypoints) int, reliable side views left out as
              outliers (``outlier_threshold``).
            - ``coverage``: DataFrame indexed by keypoint and ``"(all)"`` (all points pooled),
              columns ``xy_measured, z_measured, measured, filled, missing`` (fractions of
              frames; the last three add up to 1), ``side_rejected`` (some side view left
              out) and ``z_from_<camera>`` per side camera.
            - ``keypoints``, ``side_cameras``, ``n_parallax_iterations``.
        """
        check_is_fitted(self)
        values, kps = self._validate(X, reset=False, side=self.side_cameras_)
        groups = check_groups(groups, values.shape[0])
        _, calibrators = _check_calibrators(self.height_calibrators, self.bottom)
        with one_blas_thread():
            result = _orthogonal(
                values,
                0,
                list(range(1, values.shape[1])),
                self.floor_map,
                calibrators,
                likelihood_threshold=self.likelihood_threshold,
                bottom_threshold=self._bottom_threshold(),
                fill=self.fill,
                span=self.span,
                max_gap=self.max_gap,
                groups=groups,
                center=self.bottom_center_,
                outlier_threshold=self.outlier_threshold,
            )
        result.coverage = _coverage(result, kps, self.side_cameras_)
        result.keypoints = list(kps)
        result.side_cameras = list(self.side_cameras_)
        del result["side_used"]
        return result

    def transform(self, X, groups=None):
        """Triangulate detections into flat 3D poses.

        Parameters
        ----------
        X : DataFrame or array-like of shape (n_frames, n_cameras * n_keypoints * 3)
            Detections as in :meth:`fit`.
        groups : array-like of shape (n_frames,), default=None
            Sequence id per row.

        Returns
        -------
        poses : ndarray of shape (n_frames, n_keypoints * 3)
            ``[kp_x, kp_y, kp_z, ...]`` in mm.
        """
        return to_flat(self.triangulate(X, groups=groups).poses)

    def fit_transform(self, X, y=None, groups=None):
        """Fit, then triangulate.

        Parameters
        ----------
        X : DataFrame or array-like of shape (n_frames, n_cameras * n_keypoints * 3)
            Detections.
        y : None
            Ignored.
        groups : array-like of shape (n_frames,), default=None
            Sequence id per row.

        Returns
        -------
        poses : ndarray of shape (n_frames, n_keypoints * 3)
            The triangulated poses in mm.
        """
        return self.fit(X).transform(X, groups=groups)

    def get_feature_names_out(self, input_features=None):
        """Output feature names ``{keypoint}_x, {keypoint}_y, {keypoint}_z``.

        Parameters
        ----------
        input_features : array-like of str, default=None
            Checked against ``feature_names_in_`` when given; not used otherwise.

        Returns
        -------
        names : ndarray of str of shape (n_keypoints * 3,)
            Output feature names.
        """
        check_is_fitted(self)
        _check_feature_names_in(self, input_features, generate_names=False)
        return make_feature_names(self.keypoints_)

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.input_tags.allow_nan = True
        tags.requires_fit = True
        return tags


def triangulate_orthogonal(
    detections,
    floor_map,
    height_calibrators,
    *,
    bottom="bottom",
    cameras=None,
    keypoints=None,
    likelihood_threshold=0.95,
    bottom_threshold=0.6,
    fill="ewma",
    span=5,
    max_gap=None,
    parallax_correction=False,
    bottom_camera=None,
    outlier_threshold=None,
    groups=None,
):
    """Orthogonal triangulation of multi-view detections (the function twin).

    Parameters
    ----------
    detections : DataFrame or array-like of shape (n_frames, n_cameras, n_keypoints, 3)
        Multi-view detections, see :class:`OrthogonalTriangulator`.
    floor_map : FloorHomography
        Bottom-camera pixels to floor ``x, y`` in mm (any object with ``transform``).
    height_calibrators : dict of str to fitted HeightCalibrator
        One per side camera, keyed by camera name, such as
        ``calibrate_heights(...).calibrators``.
    bottom : str, default="bottom"
        Name of the bottom camera.
    cameras : sequence of str, default=None
        Names of the cameras on the camera axis of array input (default
        ``[bottom, *height_calibrators]``); ignored for a DataFrame.
    keypoints : sequence of str, default=None
        Keypoint names for array input (default ``kp0, kp1, ...``), or the keypoints to use
        from a DataFrame (default all).
    likelihood_threshold : float in [0, 1], default=0.95
        A side-camera detection is used when its likelihood exceeds it.
    bottom_threshold : float in [0, 1], default=0.6
        A bottom-camera detection is used when its likelihood exceeds it; None uses
        ``likelihood_threshold`` (see :class:`OrthogonalTriangulator` for the choice of 0.6).
    fill : {"ewma", "linear"} or None, default="ewma"
        How points without a reliable view are filled over time; None leaves them NaN.
    span : float, default=5
        Span in frames of the EWMA.
    max_gap : int, default=None
        Longest gap (frames) that is filled; None fills all.
    parallax_correction : bool, default=False
        Correct ``x, y`` for the bottom camera's parallax; needs ``bottom_camera``.
    bottom_camera : Camera or array-like of shape (3,), default=None
        The bottom camera, or its optical centre in mm (floor ``z = 0``, ``z`` up); only the
        centre is used, for the parallax correction.
    outlier_threshold : float, default=None
        Leave out side views whose heights disagree by more than this (mm); see
        :class:`OrthogonalTriangulator`.
    groups : array-like of shape (n_frames,), default=None
        Sequence id per row.

    Returns
    -------
    result : :class:`~sklearn.utils.Bunch`
        See :meth:`OrthogonalTriangulator.triangulate`.

    See Also
    --------
    OrthogonalTriangulator : The transformer.

    Examples
    --------
    >>> from sklift.cameras import calibrate_heights, fit_floor_homography
    >>> from sklift.datasets import simulate_calibration_session, simulate_session
    >>> from sklift.triangulation import triangulate_orthogonal
    >>> calib = simulate_calibration_session(random_state=0)
    >>> floor = fit_floor_homography(calib.floor_pixels, calib.floor_points)
    >>> heights = calibrate_heights(calib.detections, calib.heights, floor).calibrators
    >>> session = simulate_session(n_frames=100, random_state=1)
    >>> result = triangulate_orthogonal(session.detections, floor, heights)
    >>> result.poses.shape
    (100, 8, 3)
    """
    tri = OrthogonalTriangulator(
        floor_map,
        height_calibrators,
        bottom=bottom,
        cameras=cameras,
        keypoints=keypoints,
        likelihood_threshold=likelihood_threshold,
        bottom_threshold=bottom_threshold,
        fill=fill,
        span=span,
        max_gap=max_gap,
        parallax_correction=parallax_correction,
        bottom_camera=bottom_camera,
        outlier_threshold=outlier_threshold,
    )
    return tri.fit(detections).triangulate(detections, groups=groups)
