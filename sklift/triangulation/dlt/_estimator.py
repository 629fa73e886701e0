"""Likelihood-weighted DLT triangulation, robust by default: the function and the transformer."""

from __future__ import annotations

import numbers
import os
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike
from sklearn.base import BaseEstimator, TransformerMixin, _fit_context
from sklearn.utils._param_validation import validate_params
from sklearn.utils.validation import check_is_fitted, validate_data

from sklift.cameras._camera import Camera
from sklift.triangulation._common import (
    PosesOutMixin,
    check_cameras,
    detection_blocks,
    detection_keypoints,
    flat_detection_blocks,
)
from sklift.triangulation.dlt._pipeline import (
    check_weights,
    triangulate_blocks,
    warn_no_detections,
)
from sklift.triangulation.dlt._settings import DLTSettings
from sklift.utils._validation import to_flat

if TYPE_CHECKING:
    from sklearn.utils import Bunch

    from sklift.triangulation._blocks import DetectionBlocks

__all__ = ["DLTTriangulator", "triangulate_dlt"]

# Threads; 0 and booleans are refused by _check_n_jobs, with joblib's meaning in the message.
_N_JOBS = [numbers.Integral, None]


def _check_n_jobs(n_jobs: int | None) -> None:
    if n_jobs is not None and (isinstance(n_jobs, bool) or n_jobs == 0):
        raise ValueError(f"n_jobs must be None or a non-zero integer, got {n_jobs!r}.")


@validate_params(
    {
        "pixels": ["array-like"],
        "cameras": ["array-like", str, os.PathLike, Camera],
        "weights": ["array-like", None],
        "settings": [DLTSettings, None],
        "n_jobs": _N_JOBS,
    },
    prefer_skip_nested_validation=True,
)
def triangulate_dlt(
    pixels: pd.DataFrame | ArrayLike,
    cameras: Any,
    weights: ArrayLike | None = None,
    *,
    settings: DLTSettings | None = None,
    n_jobs: int | None = None,
    **params: Any,
) -> Bunch:
    """Triangulate multi-view detections by likelihood-weighted DLT, robust to outlier views.

    Every frame and keypoint is solved at once: pixels are undistorted for all cameras
    together (Newton's method on OpenCV's model, as :meth:`Camera.normalize`, to about 1e-10 in
    normalized coordinates), each camera that sees a point reliably adds two linear equations,
    weighted by the likelihood (views below ``likelihood_threshold`` or NaN get weight zero),
    and the stacked systems are solved together without a loop over points. By default each
    point is then refined on the robust reprojection error in px (``refine``), and a view that
    stays further than ``outlier_threshold`` px from the point is left out (``views_used`` and
    ``views_rejected`` say which). The detections are read in blocks of whole frames and never
    copied whole nor written.

    Parameters
    ----------
    pixels : DataFrame or array-like of shape (n_frames, n_cameras, n_keypoints, 3)
        Detections ``x, y, likelihood`` in px (a last axis of 2 means likelihood 1), of any
        real dtype. A DataFrame has column MultiIndex ``(camera, keypoint, coord)``; its
        cameras must be the calibration's, and are taken in the calibration's order. An
        array's cameras are in the order of ``cameras``.
    cameras : list of Camera, str or path-like, or array-like of shape (n_cameras, 3, 4)
        Calibrated cameras, an anipose calibration TOML, or projection matrices ``K [R | t]``.
    weights : array-like of shape (n_frames, n_cameras, n_keypoints), default=None
        Non-negative weights that replace the likelihoods (``likelihood_threshold`` applies to
        them; NaN is 0).
    settings : DLTSettings, default=None
        The method's settings (``likelihood_threshold``, ``min_cameras``, ``solver``,
        ``refine``, ``loss``, ``f_scale``, ``outlier_threshold``, ``max_iter``), each
        described in :class:`DLTSettings`; None is the defaults, those of
        :class:`DLTTriangulator`.
    n_jobs : int, default=None
        Threads that share the blocks of points (numpy releases the GIL); None means 1 (unless
        in a :func:`joblib.parallel_config` context), -1 all cores, never more than the cores this
        process may use.  On 2 shared cores 2 threads ran at 0.23-0.33 times one thread's
        speed (``benchmarks/bench_threads.py``): -1 helps on a quiet machine with more cores,
        where measured.  Threads take larger
        blocks, so the points agree with one thread's to rounding (a relative 1e-12), as they
        do for other input layouts and machines; the same call gives the same bits.
    **params
        Settings by name, over ``settings``: any field of :class:`DLTSettings`
        (``triangulate_dlt(pixels, cameras, refine=False, outlier_threshold=None)`` is the
        plain DLT).  A name that is not a setting is a TypeError that lists them.

    Returns
    -------
    result : Bunch
        ``points`` ndarray of shape (n_frames, n_keypoints, 3), mm, NaN where not triangulated;
        ``reprojection_error`` ndarray of shape (n_frames, n_keypoints), px, the mean distance
        over the used views between the reprojected point (with distortion) and the
        detections; ``views_used`` ndarray of bool of shape (n_frames, n_cameras,
        n_keypoints), the views the point was solved from: at or above the likelihood
        threshold and not rejected as outliers; ``views_rejected``, of the same shape, the
        views above the threshold that ``outlier_threshold`` left out; ``n_cameras`` ndarray
        of int of shape (n_frames, n_keypoints), ``views_used.sum(axis=1)`` (a NaN point with
        ``n_cameras < min_cameras`` had too few reliable views); ``degenerate`` ndarray of
        bool of shape (n_frames, n_keypoints), True where the views do not fix a point
        (cameras that share an optical centre); those points are NaN; ``cameras`` and
        ``keypoints``, lists of names; ``cameras_without_detections``, the cameras that had no
        usable view at all (a warning says so too).

    Raises
    ------
    ValueError
        For detections that do not match the calibration (camera names or count), inf pixels
        or likelihoods, negative weights, or settings out of range.
    TypeError
        For a keyword that is neither a parameter nor a setting.

    See Also
    --------
    DLTTriangulator : The same as a scikit-learn transformer.
    DLTSettings : The settings, described in full.

    Examples
    --------
    >>> import numpy as np
    >>> from sklift.cameras import Camera
    >>> from sklift.triangulation import triangulate_dlt
    >>> K = [[800, 0, 320], [0, 800, 240], [0, 0, 1]]
    >>> cams = [Camera("left", K, None, [0, 0.3, 0], [0, 0, 500]),
    ...         Camera("mid", K, None, [0, 0, 0], [0, 0, 500]),
    ...         Camera("right", K, None, [0, -0.3, 0], [0, 0, 500])]
    >>> X = np.array([[[10.0, 20.0, 30.0]]])                 # 1 frame, 1 keypoint
    >>> pixels = np.stack([c.project(X) for c in cams], axis=1)  # (1, 3, 1, 2)
    >>> pixels[0, 1, 0] += 40.0                                # "mid" is 40 px off
    >>> result = triangulate_dlt(pixels, cams)
    >>> result.points.round(6)
    array([[[10., 20., 30.]]])
    >>> result.views_used[0, :, 0], result.n_cameras
    (array([ True, False,  True]), array([[2]]))
    """
    settings = DLTSettings.check(params, base=settings, caller="triangulate_dlt")
    _check_n_jobs(n_jobs)
    cameras = check_cameras(cameras)
    names = [c.name for c in cameras]
    blocks: DetectionBlocks = detection_blocks(pixels, names)
    if weights is not None:
        weights = check_weights(weights, (blocks.n_frames, blocks.n_cameras, blocks.n_keypoints))
    out = triangulate_blocks(blocks, cameras, settings, weights=weights, n_jobs=n_jobs)
    out.cameras_without_detections = warn_no_detections(out, names)
    out.cameras = names
    out.keypoints = blocks.keypoints
    return out


class DLTTriangulator(PosesOutMixin, TransformerMixin, BaseEstimator):
    """Triangulate multi-view detections into 3D poses by robust likelihood-weighted DLT.

    ``fit`` resolves the calibration and checks the detections against it (camera names,
    keypoints); ``transform`` triangulates every frame and keypoint at once (see
    :func:`triangulate_dlt`): a linear DLT, refined on the robust reprojection error in px,
    with outlier views left out. :meth:`triangulate` gives the per-point report (reprojection
    error, cameras used, which views were used and which rejected) as well; ``transform``
    never changes the fitted state.

    The parameters from ``likelihood_threshold`` to ``solver`` are the fields of
    :class:`DLTSettings`, where each is described in full (the constraints are that class's).

    Parameters
    ----------
    cameras : list of Camera, str or path-like, or array-like of shape (n_cameras, 3, 4)
        Calibrated cameras (:class:`sklift.cameras.Camera`), the path of an anipose
        calibration TOML, or projection matrices ``P = K [R | t]`` (named ``cam0, ...``).
    likelihood_threshold : float in [0, 1], default=0.5
        Views with a lower likelihood (or NaN pixels) are not used.
    min_cameras : int >= 2, default=2
        Points seen reliably by fewer cameras are NaN.
    refine : bool, default=True
        Refine each point on the robust reprojection error in px; False with
        ``outlier_threshold=None`` is the plain DLT, the fastest option.
    loss : {"linear", "soft_l1", "huber", "cauchy"}, default="huber"
        Robust loss of the refinement.
    f_scale : float, default=3.0
        Residual (px) where the robust loss starts to down-weight a view.
    outlier_threshold : float or None, default=15.0
        In px: a point's view further than this from the fit is left out, one view at a time,
        while more than ``max(2, min_cameras)`` remain; None keeps every reliable view.
    max_iter : int, default=20
        Most refinement iterations per point.
    solver : {"linear", "eigh", "svd"}, default="linear"
        Linear solver of the first solution.
    n_jobs : int, default=None
        Threads that share the blocks of points; None means 1, -1 all cores (never more than
        the cores this process may use; see :func:`triangulate_dlt`).  The points agree
        with one thread's to rounding (see :func:`triangulate_dlt`).
    keypoints : sequence of str, default=None
        Keypoint names for an array ``X`` (default ``kp0, kp1, ...``), or the keypoints to use
        from a DataFrame, in this order (default all, in its order; then a DataFrame given to
        ``transform`` must have no other keypoints).

    Attributes
    ----------
    cameras_ : list of Camera
        The calibration, in the order of the detections' camera axis.
    camera_names_ : list of str
        Their names.
    keypoints_ : list of str
        Keypoint names of the output, in order.
    n_features_in_ : int
        ``n_cameras * n_keypoints * 3``.
    feature_names_in_ : ndarray of str
        Only when ``X`` was a DataFrame with string column names.

    See Also
    --------
    triangulate_dlt : The function behind it.
    DLTSettings : The settings, described in full.

    Notes
    -----
    ``X`` may be a DataFrame with column MultiIndex ``(camera, keypoint, coord)`` (from
    :func:`sklift.io.read_dlc`), an array ``(n_frames, n_cameras, n_keypoints, 3)``, or a flat
    array ``(n_frames, n_cameras * n_keypoints * 3)`` whose columns are camera-major, then
    keypoint, then ``x, y, likelihood`` (the DataFrame's column order), of any real dtype.
    ``transform`` reads views of it block by block, casting each block to float64: it copies
    neither a 4D array, nor a float32 one, nor a DataFrame's numeric columns. The output is
    ``(n_frames, n_keypoints * 3)`` in mm, with feature names ``{keypoint}_x, _y, _z``.

    Examples
    --------
    >>> import numpy as np
    >>> from sklift.cameras import Camera
    >>> from sklift.triangulation import DLTTriangulator
    >>> K = [[800, 0, 320], [0, 800, 240], [0, 0, 1]]
    >>> cams = [Camera("left", K, None, [0, 0.3, 0], [0, 0, 500]),
    ...         Camera("right", K, None, [0, -0.3, 0], [0, 0, 500])]
    >>> poses = np.array([[[0.0, 0, 0], [10, 20, 30]]])        # 1 frame, 2 keypoints
    >>> px = np.stack([c.project(poses) for c in cams], axis=1)  # (1, 2, 2, 2)
    >>> X = np.concatenate([px, np.ones(px.shape[:-1] + (1,))], axis=-1)
    >>> tri = DLTTriangulator(cams, keypoints=["nose", "tail"]).fit(X)
    >>> tri.transform(X).round(6) + 0.0                    # + 0.0: no "-0."
    array([[ 0.,  0.,  0., 10., 20., 30.]])
    >>> tri.get_feature_names_out().tolist()
    ['nose_x', 'nose_y', 'nose_z', 'tail_x', 'tail_y', 'tail_z']
    >>> tri.triangulate(X).views_used.shape                # (n_frames, n_cameras, n_keypoints)
    (1, 2, 2)
    """

    _parameter_constraints: dict = {
        "cameras": ["array-like", str, os.PathLike],
        # The settings, their defaults and constraints: spelled once, in DLTSettings.
        **DLTSettings._parameter_constraints,
        "n_jobs": _N_JOBS,
        "keypoints": ["array-like", None],
    }

    # One keyword per hyper-parameter (scikit-learn's convention for an estimator).
    def __init__(  # noqa: PLR0913
        self,
        cameras: Any,
        *,
        likelihood_threshold: float = 0.5,
        min_cameras: int = 2,
        refine: bool = True,
        loss: str = "huber",
        f_scale: float = 3.0,
        outlier_threshold: float | None = 15.0,
        max_iter: int = 20,
        solver: str = "linear",
        n_jobs: int | None = None,
        keypoints: Sequence[str] | None = None,
    ) -> None:
        self.cameras = cameras
        self.likelihood_threshold = likelihood_threshold
        self.min_cameras = min_cameras
        self.refine = refine
        self.loss = loss
        self.f_scale = f_scale
        self.outlier_threshold = outlier_threshold
        self.max_iter = max_iter
        self.solver = solver
        self.n_jobs = n_jobs
        self.keypoints = keypoints

    @classmethod
    def _test_instance(cls) -> DLTTriangulator:
        """A two-camera instance for scikit-learn's estimator checks."""
        K: list[list[float]] = [[100.0, 0, 0], [0, 100, 0], [0, 0, 1]]
        return cls(
            [
                Camera("a", K, None, [0, 0.2, 0], [0, 0, 50]),
                Camera("b", K, None, [0, -0.2, 0], [0, 0, 50]),
            ]
        )

    def _validate(
        self, X: pd.DataFrame | ArrayLike, reset: bool
    ) -> tuple[DetectionBlocks, list[str]]:
        """Detections -> (DetectionBlocks, keypoints); sets / checks ``n_features_in_``.

        Nothing is copied: a 4D array and a DataFrame's columns are read as they are, a flat
        array goes through ``validate_data`` without a dtype (float32 stays float32).
        """
        names = self.camera_names_
        if isinstance(X, pd.DataFrame) and isinstance(X.columns, pd.MultiIndex):
            kps = self.keypoints if reset else self.keypoints_
            kps = None if kps is None else [str(k) for k in kps]
            blocks: DetectionBlocks = detection_blocks(X, names, kps)
            self._check_width(blocks, reset)
            return blocks, detection_keypoints(self, X, blocks.n_keypoints, reset, blocks.keypoints)
        if isinstance(X, pd.DataFrame):
            ndim = 2
        else:
            ndim = X.ndim if hasattr(X, "ndim") else np.asarray(X).ndim
        if ndim == 4:
            blocks = detection_blocks(X, names)
            self._check_width(blocks, reset)
        else:
            flat = validate_data(self, X, reset=reset, ensure_all_finite=False, dtype="numeric")
            blocks = flat_detection_blocks(flat, names)
        return blocks, detection_keypoints(self, X, blocks.n_keypoints, reset)

    def _check_width(self, blocks: DetectionBlocks, reset: bool) -> None:
        # n_features_in_ of the flat equivalent, checked on a stub that takes no memory.
        stub = np.broadcast_to(np.float64(0.0), (1, blocks.n_features))
        validate_data(self, stub, reset=reset, skip_check_array=True)

    @_fit_context(prefer_skip_nested_validation=True)
    def fit(self, X: pd.DataFrame | ArrayLike, y: None = None) -> DLTTriangulator:
        """Resolve the calibration and check the detections against it.

        Parameters
        ----------
        X : DataFrame or array-like of shape (n_frames, n_cameras * n_keypoints * 3)
            Detections, see the class notes; also an array
            ``(n_frames, n_cameras, n_keypoints, 3)``.
        y : None
            Ignored.

        Returns
        -------
        self : DLTTriangulator
            The fitted triangulator.
        """
        _check_n_jobs(self.n_jobs)
        self.cameras_ = check_cameras(self.cameras)
        self.camera_names_ = [c.name for c in self.cameras_]
        blocks, self.keypoints_ = self._validate(X, reset=True)
        blocks.check_values()
        return self

    def triangulate(self, X: pd.DataFrame | ArrayLike) -> Bunch:
        """Triangulate and report per point and per view.

        Parameters
        ----------
        X : DataFrame or array-like of shape (n_frames, n_cameras * n_keypoints * 3)
            Detections as in :meth:`fit`.

        Returns
        -------
        result : Bunch
            ``points`` (n_frames, n_keypoints, 3) mm, ``reprojection_error`` (n_frames,
            n_keypoints) px, ``views_used`` and ``views_rejected`` (n_frames, n_cameras,
            n_keypoints) bool, ``n_cameras`` (n_frames, n_keypoints), ``degenerate``,
            ``cameras``, ``keypoints``, ``cameras_without_detections``; see
            :func:`triangulate_dlt`.
        """
        return self._run(X, report=True)

    def _run(self, X: pd.DataFrame | ArrayLike, report: bool) -> Bunch:
        check_is_fitted(self)
        blocks, kps = self._validate(X, reset=False)
        settings = DLTSettings.from_params(self.get_params(deep=False))
        out = triangulate_blocks(blocks, self.cameras_, settings, report=report, n_jobs=self.n_jobs)
        out.cameras_without_detections = warn_no_detections(out, self.camera_names_)
        out.cameras = list(self.camera_names_)
        out.keypoints = list(kps)
        return out

    def transform(self, X: pd.DataFrame | ArrayLike) -> np.ndarray:
        """Triangulate detections into flat 3D poses.

        Parameters
        ----------
        X : DataFrame or array-like of shape (n_frames, n_cameras * n_keypoints * 3)
            Detections as in :meth:`fit`.

        Returns
        -------
        poses : ndarray of shape (n_frames, n_keypoints * 3)
            In mm, columns ``[kp_x, kp_y, kp_z, ...]`` keypoint-major; NaN where a keypoint
            had fewer than ``min_cameras`` reliable views.
        """
        return to_flat(self._run(X, report=False).points)
