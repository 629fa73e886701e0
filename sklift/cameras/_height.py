"""The paper's height calibration: a polynomial per side camera (the floor map is in _floor).

The paper's rig cannot show one checkerboard to every camera, so its cameras are calibrated
separately: the bottom camera maps image points to the floor (a homography from marks on the
floor), and each side camera gets a polynomial that turns its pixel row ``v`` into a height in
mm, given where on the floor the point stands.  A cylinder with markers at three known heights,
moved over the arena, gives the training data (the paper's Fig. 3).

Physical model.  A side camera with a horizontal optical axis ``a`` (a unit vector in the floor
plane), centre ``c`` at height ``z_c``, focal length ``f`` and principal row ``v_c`` sees a point
at floor position ``p`` and height ``z`` at the row ``v = v_c - f (z - z_c) / depth`` with
``depth = (p - c) . a``, so

    z = z_c + (v_c - v) ((p - c) . a) / f = b0 + b1 v + b2 x + b3 y + b4 v x + b5 v y,

a polynomial of degree 2 in ``(v, x, y)`` whose only second-order terms are the interactions
``v x`` and ``v y``.  A tilted camera makes ``z`` a ratio of two such expressions and lens
distortion bends the rows a little; higher terms of the polynomial absorb both.  With
``distance="camera_distance"`` the polynomial is in ``(v, d)`` instead, ``d`` the horizontal
distance of the point to the camera (the paper's Fig. 3); that equals the depth only on the
optical axis, so points off the axis get a small error (measured in the tests).
"""

from __future__ import annotations

import numbers
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike
from sklearn.base import BaseEstimator, RegressorMixin, _fit_context, clone
from sklearn.frozen import FrozenEstimator
from sklearn.model_selection import GroupKFold, cross_val_predict
from sklearn.preprocessing import PolynomialFeatures
from sklearn.utils import Bunch
from sklearn.utils._param_validation import Interval, StrOptions
from sklearn.utils.validation import _check_sample_weight, check_is_fitted, validate_data

from sklift.cameras._camera import Camera
from sklift.cameras._floor import FloorHomography
from sklift.cameras._height_data import (
    _calibration_data,
    _check_enough,
    _min_heights,
    _Recording,
)
from sklift.cameras._height_dict import HeightDictMixin
from sklift.utils import check_multiview

__all__ = ["HeightCalibrator", "calibrate_heights"]


# --------------------------------------------------------------------------------------------
# Height calibrator
# --------------------------------------------------------------------------------------------


def _camera_xy(position: Any, name: str = "camera_position") -> np.ndarray:
    if isinstance(position, Camera):
        return np.asarray(position.center[:2], dtype=float)
    arr = np.asarray(position, dtype=float).ravel()
    if arr.size not in (2, 3) or not np.isfinite(arr).all():
        raise ValueError(
            f"{name} must be a Camera or the camera's (x, y) or (x, y, z) position in mm, got "
            f"{position!r}."
        )
    return arr[:2]


def _varies(Z: np.ndarray) -> bool:
    """Whether any column of ``Z`` takes more than one value (up to rounding)."""
    spread = np.ptp(Z, axis=0)
    return bool(np.any(spread > 1e-9 * (np.abs(Z).max(axis=0) + 1.0)))


def _design(Z: np.ndarray, powers: np.ndarray) -> np.ndarray:
    """Polynomial terms ``prod_j Z[:, j] ** powers[t, j]`` of each row, shape (n, n_terms)."""
    degree = int(powers.max(initial=0))
    Zp = np.ones((degree + 1, *Z.shape))
    for k in range(1, degree + 1):  # a loop over the degree, not over samples
        Zp[k] = Zp[k - 1] * Z
    # Zp[powers[t, j], :, j] for every term t and input j: shape (n_terms, n_inputs, n).
    return np.prod(Zp[powers, :, np.arange(Z.shape[1])], axis=1).T


class HeightCalibrator(HeightDictMixin, RegressorMixin, BaseEstimator):
    """Height (mm) of a point from one side camera's pixel row and the point's floor position.

    A polynomial of degree ``degree`` (all terms, interactions included), fitted by weighted
    least squares after standardising its inputs.  ``X``'s first column is the side camera's
    pixel row ``v``; the others give where the point stands on the floor:

    - ``distance="floor_position"``: the polynomial is in all columns of ``X``, which for the
      triangulator are ``[v, x, y]`` (floor position in mm, from the bottom camera).  For an
      ideal, level camera ``z`` is exactly a degree-2 polynomial in ``(v, x, y)`` (see the
      module notes), so the default degree has no model error for a pinhole camera;
    - ``distance="camera_distance"``: ``X`` must be ``[v, x, y]`` and the polynomial is in
      ``(v, d)``, ``d = |(x, y) - camera_position|`` the horizontal distance to the camera, as
      in the paper's Fig. 3.  It needs ``camera_position``, and is exact only on the camera's
      optical axis.

    Data that cannot determine the model is refused with a ValueError: fewer than three
    distinct heights (two for ``degree=1``), pixel rows that do not vary, or every point at one
    floor position (one distance).  A fit with fewer samples than polynomial terms warns and
    returns the minimum-norm solution.

    Parameters
    ----------
    degree : int, default=2
        Degree of the polynomial, at least 1.
    distance : {"floor_position", "camera_distance"}, default="floor_position"
        What the polynomial takes besides ``v``, see above.
    camera_position : Camera or array-like of shape (2,) or (3,), default=None
        The side camera's position (its centre, only ``x, y`` are used) in mm, for
        ``distance="camera_distance"``.

    Attributes
    ----------
    coef_ : ndarray of shape (n_terms,)
        Coefficients of the polynomial terms (of the standardised inputs), bias first.
    powers_ : ndarray of shape (n_terms, n_inputs)
        Exponents of each term (:attr:`sklearn.preprocessing.PolynomialFeatures.powers_`).
    mean_, scale_ : ndarray of shape (n_inputs,)
        Standardisation of the polynomial's inputs (``v, x, y`` or ``v, d``).
    residuals_ : ndarray of shape (n_samples,)
        Training residuals ``y - predict(X)`` in mm.
    rmse_ : float
        Root mean square training residual in mm (samples with positive weight).
    rank_ : int
        Rank of the least-squares problem.
    n_features_in_ : int
    feature_names_in_ : ndarray of str
        Only for a DataFrame ``X`` with string column names.

    See Also
    --------
    height_calibration_data : The training data from a calibration recording.
    calibrate_heights : One fitted calibrator per side camera.
    sklift.triangulation.OrthogonalTriangulator : Uses them.

    Examples
    --------
    >>> from sklift.cameras import (HeightCalibrator, fit_floor_homography,
    ...                             height_calibration_data)
    >>> from sklift.datasets import simulate_calibration_session
    >>> calib = simulate_calibration_session(random_state=0)
    >>> floor = fit_floor_homography(calib.floor_pixels, calib.floor_points)
    >>> X, y = height_calibration_data(calib.detections, "side1", floor, calib.heights)
    >>> X.shape[1]
    3
    >>> model = HeightCalibrator(degree=2).fit(X, y)
    >>> bool(model.rmse_ < 1.0)
    True
    """

    _parameter_constraints: dict = {
        "degree": [Interval(numbers.Integral, 1, None, closed="left")],
        "distance": [StrOptions({"floor_position", "camera_distance"})],
        "camera_position": [Camera, "array-like", None],
    }

    def __init__(
        self,
        degree: int = 2,
        distance: str = "floor_position",
        camera_position: Camera | ArrayLike | None = None,
    ) -> None:
        self.degree = degree
        self.distance = distance
        self.camera_position = camera_position

    @classmethod
    def _test_instance(cls) -> HeightCalibrator:
        """The instance scikit-learn's estimator checks run on: ``degree=1``.

        The checks' targets often take only two distinct values, and a degree-2 calibration
        refuses data with fewer than three distinct heights; degree 1 needs two.
        """
        return cls(degree=1)

    def _inputs(self, X: np.ndarray) -> np.ndarray:
        """The polynomial's inputs: X itself, or ``[v, d]``."""
        if self.distance == "floor_position":
            return X
        if X.shape[1] != 3:
            raise ValueError(
                "HeightCalibrator(distance='camera_distance') expects X with the 3 columns "
                f"[v, x, y] (pixel row, floor position in mm), got {X.shape[1]} column(s)."
            )
        if self.camera_position is None:
            raise ValueError(
                "HeightCalibrator(distance='camera_distance') needs camera_position, the side "
                "camera's (x, y) position in mm (or its Camera), to compute distances."
            )
        d = np.hypot(*(X[:, 1:3] - _camera_xy(self.camera_position)).T)
        return np.column_stack([X[:, 0], d])

    @_fit_context(prefer_skip_nested_validation=True)
    def fit(
        self,
        X: pd.DataFrame | ArrayLike,
        y: ArrayLike,
        sample_weight: ArrayLike | None = None,
    ) -> HeightCalibrator:
        """Fit the polynomial.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            ``[v, x, y]`` per marker detection: the side camera's pixel row and the marker's
            floor position in mm (more or fewer position columns are allowed with
            ``distance="floor_position"``).
        y : array-like of shape (n_samples,)
            The markers' heights in mm.
        sample_weight : array-like of shape (n_samples,), default=None
            Weights of the least-squares fit.

        Returns
        -------
        self : HeightCalibrator
            The fitted estimator.
        """
        X, y = validate_data(self, X, y, y_numeric=True, dtype=np.float64)
        w = _check_sample_weight(sample_weight, X, dtype=np.float64)
        n = X.shape[0]
        if n < 3:
            raise ValueError(
                f"HeightCalibrator needs markers at 3 or more heights, got {n} sample(s)."
            )
        Z = self._inputs(X)
        used = w > 0
        min_heights = _min_heights(self.degree)
        n_heights = np.unique(y[used]).size  # type: ignore[index]
        if n_heights < min_heights:
            raise ValueError(
                f"HeightCalibrator(degree={self.degree}) needs markers at {min_heights} or more "
                f"distinct heights to determine the polynomial, got {n_heights} "
                f"({np.unique(y[used]).tolist()[:5]})."  # type: ignore[index]
            )
        if not _varies(Z[used, :1]):
            raise ValueError(
                "The pixel rows v (first column of X) are all equal; the heights cannot be "
                "calibrated from them."
            )
        if Z.shape[1] > 1 and not _varies(Z[used, 1:]):
            what = (
                "distance to the camera"
                if self.distance == "camera_distance"
                else "floor position (columns 1 and beyond of X)"
            )
            raise ValueError(
                f"Every marker is at one {what}; the polynomial needs markers at several "
                "positions over the arena to tell how the height depends on it."
            )
        wsum = w.sum()
        mean = (w @ Z) / wsum
        scale = np.sqrt((w @ (Z - mean) ** 2) / wsum)
        scale[~(scale > 0)] = 1.0
        powers = PolynomialFeatures(self.degree).fit(np.zeros((1, Z.shape[1]))).powers_
        A = _design((Z - mean) / scale, powers)
        if A.shape[1] > used.sum():
            warnings.warn(
                f"HeightCalibrator(degree={self.degree}) has {A.shape[1]} polynomial terms but "
                f"only {int(used.sum())} samples; the fit is underdetermined (minimum-norm "
                "solution). Use more marker positions or a lower degree.",
                UserWarning,
                stacklevel=2,
            )
        sw = np.sqrt(w)
        coef, _, rank, _ = np.linalg.lstsq(A * sw[:, None], y * sw, rcond=None)
        self.mean_, self.scale_ = mean, scale
        self.powers_ = powers
        self.coef_ = coef
        self.rank_ = int(rank)
        self.residuals_ = y - A @ coef
        self.rmse_ = float(np.sqrt(np.mean(self.residuals_[used] ** 2)))
        return self

    def predict(self, X: pd.DataFrame | ArrayLike) -> np.ndarray:
        """Heights in mm.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            ``[v, x, y]`` rows as in :meth:`fit`.

        Returns
        -------
        z : ndarray of shape (n_samples,)
            Heights in mm.
        """
        check_is_fitted(self)
        X = validate_data(self, X, reset=False, dtype=np.float64)
        return _design((self._inputs(X) - self.mean_) / self.scale_, self.powers_) @ self.coef_


# --------------------------------------------------------------------------------------------
# Training data and one calibrator per camera
# --------------------------------------------------------------------------------------------


def calibrate_heights(
    calibration_detections: pd.DataFrame | ArrayLike,
    heights: Mapping[str, float] | ArrayLike,
    floor_map: FloorHomography,
    *,
    cameras: str | Sequence[str] | None = None,
    bottom: str = "bottom",
    base: str = "base",
    calibrator: HeightCalibrator | None = None,
    camera_positions: Mapping[str, Camera | ArrayLike] | None = None,
    likelihood_threshold: float = 0.95,
    cv: int | None = 5,
) -> Bunch:
    """Fit one :class:`HeightCalibrator` per side camera from a calibration recording.

    Each side camera gets a clone of ``calibrator`` (:func:`sklearn.base.clone`, as
    :class:`sklearn.multioutput.MultiOutputRegressor` clones its estimator per output),
    fitted on that camera's data; the template itself is left as it is.

    Parameters
    ----------
    calibration_detections : DataFrame or array-like of shape (n_frames, n_cameras, n_keypoints, 3)
        Multi-view detections of the cylinder (see :func:`height_calibration_data`).
    heights : dict of str to float, or array-like of shape (n_markers,)
        Marker heights in mm: a mapping ``{marker keypoint: height}``, which names the markers
        (in any order), or an array in the order of the detections' keypoints other than
        ``base``.
    floor_map : FloorHomography
        Bottom-camera pixels to floor mm.
    cameras : str or sequence of str, default=None
        Side cameras to calibrate; default every camera but ``bottom``.
    bottom : str, default="bottom"
        The bottom camera, whose view of the base ``floor_map`` places on the floor.
    base : str, default="base"
        The keypoint of the cylinder's base.
    calibrator : HeightCalibrator, default=None
        The unfitted template of every side camera's calibrator (its ``degree`` and
        ``distance``); default ``HeightCalibrator()``.  With
        ``distance="camera_distance"`` each clone gets its camera's ``camera_position`` from
        ``camera_positions`` (the template's own serves a single side camera).
    camera_positions : dict of str to Camera or array-like of shape (2,) or (3,), default=None
        Each side camera's position (needed when ``calibrator`` has
        ``distance="camera_distance"``).
    likelihood_threshold : float, default=0.95
        Detections at or below it are left out (see :func:`height_calibration_data`).
    cv : int or None, default=5
        Number of folds of a cross-validation grouped by cylinder position (``GroupKFold``),
        which measures the error on positions the fit has not seen; None skips it.

    Returns
    -------
    result : :class:`~sklearn.utils.Bunch`
        - ``calibrators``: dict camera -> fitted :class:`HeightCalibrator`, wrapped in
          :class:`sklearn.frozen.FrozenEstimator` (attributes such as ``residuals_`` reach
          through), so that clones of a triangulator that holds them keep the calibration.
        - ``report``: DataFrame indexed by camera, columns ``n_samples``, ``n_positions``,
          ``rmse_mm``, ``median_abs_mm``, ``p95_abs_mm``, ``max_abs_mm`` (training residuals)
          and ``cv_rmse_mm``, ``cv_p95_abs_mm`` (held-out positions; NaN without ``cv``).

    Raises
    ------
    TypeError
        If ``calibrator`` is not a :class:`HeightCalibrator`.
    ValueError
        If a camera, marker or the base is not in the detections, the heights do not match
        the markers, or a side camera's data cannot determine its polynomial.  When
        ``likelihood_threshold`` is what leaves a side camera too few detections (fewer
        distinct heights than the polynomial needs; ``likelihood_threshold=1.0`` leaves
        none), the message says how many of its detections passed, the highest likelihoods
        seen, and to lower the threshold.

    See Also
    --------
    HeightCalibrator : The model.
    sklift.triangulation.OrthogonalTriangulator.from_calibration : Calibrate and build the
        triangulator in one call.

    Examples
    --------
    >>> from sklift.cameras import calibrate_heights, fit_floor_homography
    >>> from sklift.datasets import simulate_calibration_session
    >>> calib = simulate_calibration_session(random_state=0)
    >>> floor = fit_floor_homography(calib.floor_pixels, calib.floor_points)
    >>> result = calibrate_heights(calib.detections, calib.heights, floor)
    >>> sorted(result.calibrators)
    ['side1', 'side2', 'side3', 'side4']
    >>> bool((result.report["cv_rmse_mm"] < 1.5).all())
    True

    A template sets the polynomial of every camera; the heights may name their markers:

    >>> result = calibrate_heights(
    ...     calib.detections, {"marker_2": 70.0, "marker_0": 10.0, "marker_1": 40.0}, floor,
    ...     calibrator=HeightCalibrator(degree=3), cv=None)
    >>> sorted({cal.degree for cal in result.calibrators.values()})
    [3]
    """
    values, names, keypoints = check_multiview(calibration_detections)
    recording = _Recording(values, names, keypoints, heights, bottom, base, None)
    side = _side_cameras(names, cameras, bottom)
    settings = _HeightFit(floor_map, _check_template(calibrator), likelihood_threshold, cv)
    settings.check(side, camera_positions)
    calibrators, rows = {}, []
    for cam in side:  # a loop over the side cameras only
        model, rows_cam = settings.fit(recording, cam, settings.model(cam, camera_positions))
        calibrators[cam] = FrozenEstimator(model)
        rows.append(rows_cam)
    report = pd.DataFrame(rows, index=pd.Index(side, name="camera"))
    return Bunch(calibrators=calibrators, report=report)


def _side_cameras(names: list[str], cameras: Any, bottom: str) -> list[str]:
    """The side cameras to calibrate, checked against the detections' ``names``."""
    if bottom not in names:
        raise ValueError(
            f"The bottom camera {bottom!r} is not in the calibration detections, which have "
            f"cameras {names}."
        )
    if cameras is None:
        side = [c for c in names if c != bottom]
    else:
        side = [cameras] if isinstance(cameras, str) else [str(c) for c in cameras]
        unknown = [c for c in side if c not in names]
        if unknown:
            raise ValueError(
                f"Camera(s) {unknown} are not in the calibration detections, which have "
                f"cameras {names}."
            )
    if not side:
        raise ValueError("No side camera to calibrate.")
    return side


def _check_template(calibrator: Any) -> HeightCalibrator:
    """The template calibrator: ``HeightCalibrator()`` for None, else an unfitted one."""
    if calibrator is None:
        return HeightCalibrator()
    if not isinstance(calibrator, HeightCalibrator):
        raise TypeError(
            "calibrator must be a HeightCalibrator, the template of every side camera's "
            f"calibrator (such as HeightCalibrator(degree=3)), got {type(calibrator).__name__}."
        )
    return calibrator


@dataclass(frozen=True)
class _HeightFit:
    """How :func:`calibrate_heights` fits and cross-validates each side camera."""

    floor_map: Any
    template: HeightCalibrator
    likelihood_threshold: float
    cv: int | None

    def check(self, side: list[str], camera_positions: Any) -> None:
        """Refuse a ``cv`` that is no fold count, and missing positions the distance needs."""
        cv = self.cv
        if cv is not None and (
            isinstance(cv, bool) or not isinstance(cv, numbers.Integral) or cv < 2
        ):
            raise ValueError(f"cv must be an integer >= 2 or None, got {cv!r}.")
        if self.template.distance != "camera_distance":
            return
        missing = [c for c in side if camera_positions is None or c not in camera_positions]
        if self.template.camera_position is not None and len(missing) <= 1:
            return  # the template's own position serves one camera
        if missing:
            raise ValueError(
                "calibrator=HeightCalibrator(distance='camera_distance') needs "
                f"camera_positions for every side camera; missing {missing}."
            )

    def model(self, camera: str, camera_positions: Any) -> HeightCalibrator:
        """An unfitted clone of the template, with the camera's position where it needs one."""
        model = clone(self.template)
        if (
            model.distance == "camera_distance"
            and camera_positions is not None
            and camera in camera_positions
        ):
            model.set_params(camera_position=camera_positions[camera])
        return model

    def fit(
        self, recording: _Recording, camera: str, model: HeightCalibrator
    ) -> tuple[HeightCalibrator, dict[str, Any]]:
        """``model`` (unfitted) fitted on ``camera``'s data, and its row of the report."""
        X, y, groups = _calibration_data(
            recording, camera, self.floor_map, self.likelihood_threshold
        )
        _check_enough(recording, camera, self.likelihood_threshold, y, model.degree)
        try:
            model.fit(X, y)
        except ValueError as err:
            raise ValueError(f"Height calibration of camera {camera!r} failed: {err}") from err
        cv_res = np.full(y.shape, np.nan)
        n_pos = np.unique(groups).size
        if self.cv is not None and n_pos >= self.cv:
            pred = cross_val_predict(model, X, y, groups=groups, cv=GroupKFold(n_splits=self.cv))
            cv_res = y - pred
        res = np.abs(model.residuals_)
        return model, {
            "n_samples": y.size,
            "n_positions": n_pos,
            "rmse_mm": model.rmse_,
            "median_abs_mm": float(np.median(res)),
            "p95_abs_mm": float(np.percentile(res, 95)),
            "max_abs_mm": float(res.max()),
            "cv_rmse_mm": float(np.sqrt(np.mean(cv_res**2))),
            "cv_p95_abs_mm": float(np.percentile(np.abs(cv_res), 95))
            if np.isfinite(cv_res).all()
            else np.nan,
        }
