"""CameraLifter: 3D poses from the pixels of any calibrated camera, one model for a whole rig."""

from __future__ import annotations

import numbers
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike
from sklearn.base import BaseEstimator, RegressorMixin, _fit_context, clone
from sklearn.exceptions import ConvergenceWarning
from sklearn.preprocessing import StandardScaler
from sklearn.utils import check_random_state
from sklearn.utils._param_validation import HasMethods, Interval
from sklearn.utils.validation import check_is_fitted, validate_data

from sklift.cameras import Camera
from sklift.datasets import look_at
from sklift.lifting._camera_features import CameraGeometry, decode, encode_inputs, encode_targets
from sklift.lifting._columns import keypoint_names, match_columns
from sklift.lifting._output import PoseOutputMixin
from sklift.lifting._poses3d import check_poses3d
from sklift.lifting._stream import _CameraStream
from sklift.lifting._trust import (
    DISTANCE_SPREAD,
    MIN_CALIBRATION_FRAMES,
    calibration_rows_per_camera,
    depth_std,
    distance_prior,
    fit_depth_std,
    height_profile,
    novelty,
    on_the_floor,
    receptive_field,
    reference_rows,
)
from sklift.metrics import mpjpe, takes_groups
from sklift.nn import LinearLifter
from sklift.utils import (
    check_coordinate_bound,
    parse_feature_names,
    sequence_ids,
    to_flat,
    to_pose_array,
)

__all__ = ["CameraLifter"]


def _default_lifter(random_state: int | np.random.RandomState | None = None) -> LinearLifter:
    """A frame-wise residual MLP sized for tens of thousands of virtual-view frames."""
    return LinearLifter(
        hidden_size=512,
        n_blocks=2,
        dropout=0.1,
        max_epochs=30,
        batch_size=256,
        lr=1e-3,
        lr_decay=0.95,
        random_state=random_state,
    )


def _check_camera(camera: Any, what: str) -> Camera:
    if not isinstance(camera, Camera):
        raise TypeError(
            f"{what} must be a sklift.cameras.Camera (e.g. from read_anipose_calibration or "
            f"make_virtual_views); got {type(camera).__name__}."
        )
    return camera


def _camera_list(camera: Any) -> list[Any]:
    """``camera`` (one Camera, or a list or tuple of them) as a list, or a clear TypeError."""
    if isinstance(camera, Camera):
        return [camera]
    if isinstance(camera, (list, tuple)):
        return list(camera)
    expected = (
        "camera must be a sklift.cameras.Camera, or a list of Cameras with camera_index (the "
        "camera of each frame, as make_virtual_views returns)"
    )
    if isinstance(camera, dict):
        kinds = sorted({type(v).__name__ for v in camera.values()})
        keys = list(camera)[:6]
        raise TypeError(
            f"{expected}; got a dict of {len(camera)} entries (keys {keys}, values of type "
            f"{kinds}). For a dict of cameras by name pass one of them, e.g. "
            f"camera=cameras[{keys[0] if keys else 'name'!r}]; for a camera's parameters make "
            "the camera first: Camera.from_dict(...)."
        )
    raise TypeError(f"{expected}; got {type(camera).__name__}.")


class CameraLifter(_CameraStream, PoseOutputMixin, RegressorMixin, BaseEstimator):
    """Lift the pixels of any calibrated camera to 3D poses in the arena frame.

    One model serves every camera of a rig and cameras it has never seen: train it on 3D
    poses seen through many virtual cameras (:func:`sklift.datasets.make_virtual_views`),
    then ``predict(pixels, camera=...)`` with a real camera's calibration.  Inside:

    1. the pixels become rays: intrinsics and distortion are removed
       (:meth:`~sklift.cameras.Camera.normalize`) and the camera's roll about its optical axis
       is turned away, so that the world's up points up the image;
    2. each frame's rays are centred and divided by their spread ``s``; the lifter is given
       that shape, a visibility channel per keypoint, the centre, ``log s``, and the
       camera's pitch and height above the floor (known from its calibration);
    3. the lifter infers each keypoint's ray (which fills a missing keypoint) and its depth
       times ``s`` (about constant for an animal of a given size, however far the camera);
    4. each keypoint is put on its line of sight at the lifted depth, and the camera's
       extrinsics bring the pose to the arena frame.

    Parameters
    ----------
    lifter : regressor, default=None
        Maps the z-scored features ``(n_frames, 3 * n_keypoints + 5)`` to the z-scored targets
        ``(n_frames, 3 * n_keypoints)``; cloned in :meth:`fit`.  ``groups`` reaches its
        ``fit`` and ``predict`` when they take it (a :class:`~sklift.nn.TemporalConvLifter`
        then sees each camera's frames as their own sequences).  None: a
        :class:`~sklift.nn.LinearLifter` (512 units, 2 blocks, 30 epochs, batches of 256),
        seeded by ``random_state``.
    camera : :class:`~sklift.cameras.Camera`, default=None
        The camera of ``X`` when :meth:`fit` or :meth:`predict` is not given one (a model for
        one camera: ``CameraLifter(camera=cam).fit(X, y)``).
    keypoints : list of str or dict, default=None
        Keypoint names for array input; default the names of a DataFrame's columns
        (``nose_x, nose_y, ...``), else ``kp0, kp1, ...``.  A dict maps your keypoint
        names to the model's (``{"snout": "Nose"}``): DataFrame columns are renamed with it
        in :meth:`fit` and :meth:`predict` (``set_params(keypoints=...)`` on a fitted model
        lifts files that name the keypoints your way).

        A DataFrame given to :meth:`predict` or :meth:`score` is matched to the columns of
        :meth:`fit` (``feature_names_in_``, or the ``keypoints`` given for an array) by
        name, then in any case: in any order, other columns left out with a warning, a
        missing one a ValueError naming it.  An array is taken by position.
    keypoint_dropout : float, default=0.0
        In :meth:`fit`, hide each keypoint of each frame with this probability (drawn from
        ``random_state``), so that the model learns to lift frames with occluded keypoints.
    height_prior : bool, default=True
        Use what a calibrated arena gives that one image does not: each keypoint's typical
        height.  One image cannot tell how far the animal is along the lines of sight; so
        each lifted pose is moved along them (scaled about the camera's centre, which keeps
        every pixel) to where its keypoints' heights best match their median training
        heights, each weighted by how little its height varies (the paws and the tail base,
        which touch the floor, most; the nose, which rears, little), against the lifted
        distance weighted by how well the lifter places poses (measured on the held-out
        frames of ``calibration_fraction``, else taken as 3 %).  Huber-weighted least
        squares per frame (a few closed-form steps for all frames at once), so that a
        keypoint far from its typical height in a frame (a paw lifted, the animal rearing)
        pulls the distance little.  False: the lifter's distance.
    calibration_fraction : float, default=0.2
        For ``predict(X, return_std=True)``: the last fraction of each camera's rows (its
        later frames), after a gap of the lifter's receptive field, is held out of a first
        fit, and the errors there calibrate the standard deviations (see
        :meth:`ViewLifter.predict <sklift.lifting.ViewLifter.predict>`); the lifter kept is
        then fitted on every row, so ``fit`` trains twice.  0: one fit, no std.
    random_state : int, RandomState instance or None, default=None
        Seeds the default lifter and ``keypoint_dropout``.

    Attributes
    ----------
    lifter_ : regressor
        The fitted lifter.
    input_scaler_, target_scaler_ : :class:`~sklearn.preprocessing.StandardScaler`
        The z-scoring of the features and of the targets.
    keypoints_ : list of str
        The keypoints, in column order.
    n_features_in_ : int
        ``n_keypoints * 2``.
    feature_names_in_ : ndarray of str
        Column names of a DataFrame ``X``.
    n_calibration_frames_ : int
        Rows held out to calibrate ``return_std`` (0: the model has no std).
    height_median_, height_weight_ : ndarray of shape (n_keypoints,)
        The keypoints' median training heights (mm) and their weights in ``height_prior``.
    distance_prior_ : float
        The weight of the lifted distance in ``height_prior``: one over the squared relative
        error of the lifter's distance along the lines of sight.

    See Also
    --------
    sklift.datasets.make_virtual_views : Training data from 3D poses alone.
    ViewLifter : The bottom camera (or a side view) of one rig, as in the paper.

    Notes
    -----
    :meth:`score` is the negative MPJPE in mm of the arena-frame poses.  A frame with fewer
    than two keypoints seen cannot be placed and predicts NaN.

    On the bundled mouse put in the arena of DANNCE's real six-camera rig, trained on 24
    virtual cameras and the first 80 % of the recording, tested on the last 20 % through each
    real camera (``benchmarks/bench_cameras.py``, mean over 3 seeds), one model lifts every
    camera to 5.1 to 9.6 mm in the arena frame (11.2 to 19.0 mm without ``height_prior``, seed
    0), 0.43 to 0.99 times the error of the same network trained for that camera, and with a
    smaller pose error on every camera (4.1 to 7.4 mm against 7.9 to 16.8 mm, relative to the
    centroid).  A seed (the virtual cameras drawn, the network's initialisation) moves a
    camera's error by up to 3.5 mm (std): compare models over several seeds.

    Examples
    --------
    Real mouse (origin: github.com/talmolab/stac-mjx, BSD-3-Clause), tiny settings:

    >>> from sklift.datasets import load_mouse3d, look_at, make_virtual_views
    >>> from sklift.lifting import CameraLifter
    >>> from sklift.nn import LinearLifter
    >>> mouse = load_mouse3d()
    >>> views = make_virtual_views(mouse.poses[:800], n_views=3, random_state=0)
    >>> model = CameraLifter(LinearLifter(hidden_size=32, max_epochs=2, random_state=0))
    >>> model = model.fit(views.X, views.y, camera=views.cameras,
    ...                   camera_index=views.camera_index)
    >>> side = look_at([400.0, 0.0, 100.0], [0.0, 0.0, 20.0], size=(1280, 1024))
    >>> pixels = side.project(mouse.poses[3000:]).reshape(600, -1)   # (frames, keypoints * 2)
    >>> poses = model.predict(pixels, camera=side)
    >>> poses.shape
    (600, 102)
    """

    _parameter_constraints: dict = {
        "lifter": [HasMethods(["fit", "predict"]), None],
        "camera": [Camera, None],
        "keypoints": [list, tuple, dict, None],
        "keypoint_dropout": [Interval(numbers.Real, 0, 1, closed="left")],
        "height_prior": ["boolean"],
        "calibration_fraction": [Interval(numbers.Real, 0, 0.5, closed="left")],
        "random_state": ["random_state"],
    }

    __metadata_request__fit = {"groups": True, "camera": True, "camera_index": True}
    __metadata_request__predict = {"groups": True, "camera": True}
    __metadata_request__score = {"groups": True, "camera": True}

    def __init__(
        self,
        lifter: Any = None,
        *,
        camera: Camera | None = None,
        keypoints: list[str] | tuple[str, ...] | dict[str, str] | None = None,
        keypoint_dropout: float = 0.0,
        height_prior: bool = True,
        calibration_fraction: float = 0.2,
        random_state: int | np.random.RandomState | None = None,
    ) -> None:
        self.lifter = lifter
        self.camera = camera
        self.keypoints = keypoints
        self.keypoint_dropout = keypoint_dropout
        self.height_prior = height_prior
        self.calibration_fraction = calibration_fraction
        self.random_state = random_state

    @classmethod
    def _test_instance(cls) -> CameraLifter:
        """A small, fast instance for scikit-learn's estimator checks."""
        lifter = LinearLifter(hidden_size=16, n_blocks=1, max_epochs=2, num_threads=1)
        cam = look_at([0.0, -500.0, 100.0], [0.0, 0.0, 0.0], size=(640, 480))
        return cls(lifter, camera=cam, random_state=0)

    def __sklearn_tags__(self) -> Any:
        tags = super().__sklearn_tags__()
        tags.input_tags.allow_nan = True
        tags.target_tags.required = True
        tags.target_tags.multi_output = True
        tags.target_tags.single_output = False
        tags.regressor_tags.poor_score = True  # score is the negative MPJPE (<= 0), not R^2
        return tags

    # ---------------------------------------------------------------- validation
    def _cameras(
        self, camera: Any, camera_index: ArrayLike | None, n_frames: int
    ) -> tuple[list[CameraGeometry], np.ndarray]:
        """The cameras and each row's camera: (list of CameraGeometry, int array (n,))."""
        camera = self.camera if camera is None else camera
        if camera is None:
            raise ValueError(
                "CameraLifter needs the camera of X: pass camera=... (a Camera, or a list of "
                "Cameras with camera_index, as make_virtual_views returns) to fit/predict, or "
                "set CameraLifter(camera=...)."
            )
        cams = _camera_list(camera)
        for i, c in enumerate(cams):
            _check_camera(c, f"camera[{i}]" if len(cams) > 1 else "camera")
        if camera_index is None:
            if len(cams) != 1:
                raise ValueError(
                    f"camera holds {len(cams)} cameras: pass camera_index, the camera of each "
                    "row of X (as make_virtual_views returns)."
                )
            index = np.zeros(n_frames, dtype=np.intp)
        else:
            index = np.asarray(camera_index)
            if index.shape != (n_frames,) or not np.issubdtype(index.dtype, np.integer):
                raise ValueError(
                    f"camera_index must be integers of shape ({n_frames},), one per row of X; "
                    f"got {index.dtype} of shape {index.shape}."
                )
            if n_frames and (index.min() < 0 or index.max() >= len(cams)):
                raise ValueError(
                    f"camera_index must lie in [0, {len(cams) - 1}] ({len(cams)} cameras); got "
                    f"values in [{index.min()}, {index.max()}]."
                )
        return [CameraGeometry(c) for c in cams], index

    def _check_X(self, X: Any, reset: bool) -> np.ndarray:
        values = validate_data(
            self,
            X,
            reset=reset,
            dtype=np.float64,
            ensure_all_finite="allow-nan",
            ensure_min_features=4,
        )
        if np.isinf(values).any():
            raise ValueError("X holds inf: pixels must be finite, or NaN for a missing keypoint.")
        check_coordinate_bound(values, what="X", columns=getattr(X, "columns", None))
        if reset:
            if values.shape[1] % 2:
                raise ValueError(
                    "X must be pixels with 2 columns (x, y) per keypoint, keypoint-major; got "
                    f"{values.shape[1]} columns."
                )
            self.keypoints_ = self._keypoint_names(X, values.shape[1] // 2)
        return to_pose_array(values, 2)

    def _keypoint_names(self, X: Any, n_keypoints: int) -> list[str]:
        keypoints = keypoint_names(self.keypoints)
        if keypoints is not None:
            names = [str(k) for k in keypoints]
            if len(names) != n_keypoints:
                raise ValueError(
                    f"keypoints names {len(names)} keypoints, but X has {n_keypoints} "
                    f"({2 * n_keypoints} columns)."
                )
            return names
        if hasattr(self, "feature_names_in_"):
            try:
                return parse_feature_names(list(self.feature_names_in_), n_dims=2)[0]
            except ValueError:
                pass
        return [f"kp{i}" for i in range(n_keypoints)]

    def _check_y(self, y: Any, n_frames: int) -> np.ndarray:
        """Y as (n_frames, n_keypoints, 3): a DataFrame's columns matched by name, as X's."""
        if y is None:
            raise ValueError(
                "CameraLifter requires y to be passed, but the target y is None: pass the 3D "
                "poses of the frames of X (arena frame, mm)."
            )
        poses = check_poses3d(y, n_frames, self.keypoints_, names=("y", "X"))
        if np.isinf(poses).any():
            raise ValueError("y holds inf: 3D poses must be finite, or NaN for a missing one.")
        return poses

    # ------------------------------------------------------------------ the steps
    def _encode(
        self,
        pixels: np.ndarray,
        geometries: list[CameraGeometry],
        index: np.ndarray,
        seen: np.ndarray,
        poses: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, Any]:
        """Features (and targets) of all rows, each camera's rows at once."""
        n, K = pixels.shape[:2]
        features = np.empty((n, 3 * K + 5))
        rays = np.empty((n, K, 2))
        center, spread = np.empty((n, 2)), np.empty(n)
        targets: Any = None if poses is None else np.empty((n, 3 * K))
        for c, geometry in enumerate(geometries):
            rows = np.flatnonzero(index == c)
            if rows.size == 0:
                continue
            f, r, m, s = encode_inputs(pixels[rows], geometry, seen[rows])
            features[rows], rays[rows], center[rows], spread[rows] = f, r, m, s
            if poses is not None:
                targets[rows] = encode_targets(poses[rows], geometry, m, s)
        return features, rays, center, spread, targets

    @_fit_context(prefer_skip_nested_validation=False)
    def fit(
        self,
        X: pd.DataFrame | ArrayLike,
        y: pd.DataFrame | ArrayLike,
        *,
        camera: Camera | Sequence[Camera] | None = None,
        camera_index: ArrayLike | None = None,
        groups: ArrayLike | None = None,
    ) -> CameraLifter:
        """Learn to lift the rays of any camera.

        Parameters
        ----------
        X : DataFrame or array-like of shape (n_frames, n_keypoints * 2)
            Pixels, keypoint-major (``nose_x, nose_y, ...``); NaN for a missing keypoint.
        y : DataFrame or array-like of shape (n_frames, n_keypoints * 3)
            3D poses of the same frames in the arena frame (mm, ``z`` up, the floor at
            ``z = 0``), columns in the keypoint order of ``X``; NaN is left out of the loss.
        camera : Camera or list of Camera, default=None
            The camera of the rows (None: the ``camera`` parameter); a list with
            ``camera_index``.
        camera_index : array-like of int of shape (n_frames,), default=None
            Each row's camera in ``camera``.
        groups : array-like of shape (n_frames,), default=None
            Sequence id of each row (for a temporal lifter).

        Returns
        -------
        self : CameraLifter
            The fitted estimator.
        """
        if y is None:
            self._check_y(y, 0)
        X = match_columns(self, X, coords=("x", "y"), reset=True, who="CameraLifter.fit")
        seq = sequence_ids(X, groups)
        pixels = self._check_X(X, reset=True)
        poses = self._check_y(y, len(pixels))
        self._fit_output(y)  # predict gives y's columns back, in y's order
        self.height_median_, self.height_weight_ = height_profile(poses)
        self.distance_prior_ = 1.0 / DISTANCE_SPREAD**2
        geometries, index = self._cameras(camera, camera_index, len(pixels))
        seen = np.isfinite(pixels).all(axis=2)
        if self.keypoint_dropout > 0:
            rng = check_random_state(self.random_state)
            seen &= rng.random_sample(seen.shape) >= self.keypoint_dropout
        features, rays, center, spread, targets = self._encode(
            pixels, geometries, index, seen, poses
        )
        ok = np.isfinite(spread)
        if not ok.any():
            raise ValueError("No frame of X has two or more keypoints seen: nothing to learn from.")
        self.input_scaler_ = StandardScaler().fit(features[ok])
        self.target_scaler_ = StandardScaler().fit(targets[ok])
        # A constant feature (one camera's pitch and height) has scale 1: it stays 0.
        Z = self.input_scaler_.transform(features[ok])
        T = self.target_scaler_.transform(targets[ok])
        lifter = _default_lifter(self.random_state) if self.lifter is None else clone(self.lifter)
        seq_ok = np.asarray(seq)[ok]
        self.std_log_scale_ = self.std_power_ = self.std_reference_ = None
        train, held = calibration_rows_per_camera(
            index[ok], self.calibration_fraction, receptive_field(lifter)
        )
        self.n_calibration_frames_ = int(held.sum())
        if self.n_calibration_frames_ >= MIN_CALIBRATION_FRAMES:
            # A first fit without the later frames of each camera; its errors there give
            # the std.  The lifter kept then sees every row.
            first = clone(lifter)
            fit_params = {"groups": seq_ok[train]} if takes_groups(first, "fit") else {}
            with warnings.catch_warnings():
                # The fit that follows, with the same settings, says it if they fall short.
                warnings.simplefilter("ignore", ConvergenceWarning)
                first.fit(Z[train], T[train], **fit_params)
            self.lifter_ = first
            rows = np.flatnonzero(ok)[held]
            params = {"groups": seq_ok[held]} if takes_groups(first, "predict") else {}
            T_held = self.target_scaler_.inverse_transform(first.predict(Z[held], **params))
            lifted = np.empty((rows.size, len(self.keypoints_), 3))
            for c, geometry in enumerate(geometries):  # each camera's rows at once
                mine = index[rows] == c
                if mine.any():
                    r = rows[mine]
                    lifted[mine] = decode(T_held[mine], geometry, rays[r], center[r], spread[r])
            if self.height_prior:
                centers = np.stack([g.camera.center for g in geometries])[index[rows]]
                self.distance_prior_ = distance_prior(lifted, poses[rows], centers)
                lifted = on_the_floor(
                    lifted, centers, self.height_median_, self.height_weight_, self.distance_prior_
                )
            errors = to_flat(lifted - poses[rows])
            rng = check_random_state(self.random_state)
            self.std_reference_ = reference_rows(Z[train], rng)
            self.std_log_scale_, self.std_power_ = fit_depth_std(
                errors, novelty(self.std_reference_, Z[held])
            )
        params = {"groups": seq_ok} if takes_groups(lifter, "fit") else {}
        self.lifter_ = lifter.fit(Z, T, **params)
        return self

    def _lift(self, X: Any, camera: Any, groups: ArrayLike | None) -> tuple[np.ndarray, np.ndarray]:
        check_is_fitted(self, "lifter_")
        X = match_columns(self, X, coords=("x", "y"))
        seq = sequence_ids(X, groups)
        pixels = self._check_X(X, reset=False)
        geometries, index = self._cameras(camera, None, len(pixels))
        seen = np.isfinite(pixels).all(axis=2)
        features, rays, center, spread, _ = self._encode(pixels, geometries, index, seen)
        ok = np.isfinite(spread)
        Z = self.input_scaler_.transform(np.where(ok[:, None], features, 0.0))
        params = {"groups": seq} if takes_groups(self.lifter_, "predict") else {}
        T = self.target_scaler_.inverse_transform(self.lifter_.predict(Z, **params))
        poses = decode(T, geometries[0], rays, center, spread)
        if self.height_prior and hasattr(self, "height_median_"):
            poses = on_the_floor(
                poses,
                geometries[0].camera.center,
                self.height_median_,
                self.height_weight_,
                self.distance_prior_,
            )
        if not ok.all():
            warnings.warn(
                f"{int((~ok).sum())} of {len(ok)} frames have fewer than two keypoints seen: "
                "their poses are NaN.",
                UserWarning,
                stacklevel=3,
            )
        return poses, Z

    def _pose_std(self, Z: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
        """Standard deviation (n, K, 3) of each lifted arena-frame coordinate, in mm."""
        if getattr(self, "std_log_scale_", None) is None:
            raise ValueError(
                f"return_std=True needs the errors of later frames held out of a first fit, "
                f"and this CameraLifter held out {getattr(self, 'n_calibration_frames_', 0)} "
                f"rows (at least {MIN_CALIBRATION_FRAMES} are needed): fit it with "
                "calibration_fraction > 0 (default 0.2) on enough frames per camera."
            )
        std = depth_std(self.std_log_scale_, self.std_power_, novelty(self.std_reference_, Z))  # type: ignore[arg-type]
        return std.reshape(shape)

    def predict(
        self,
        X: pd.DataFrame | ArrayLike,
        *,
        camera: Camera | None = None,
        groups: ArrayLike | None = None,
        return_std: bool = False,
    ) -> np.ndarray | pd.DataFrame | tuple[Any, Any]:
        """Lift a camera's pixels to 3D poses in the arena frame.

        Parameters
        ----------
        X : DataFrame or array-like of shape (n_frames, n_keypoints * 2)
            The camera's pixels, as in :meth:`fit`; NaN for a missing keypoint (lifted from
            the others).
        camera : Camera, default=None
            The camera (its calibration, in the arena frame); None: the ``camera``
            parameter.
        groups : array-like of shape (n_frames,), default=None
            Sequence id of each row (for a temporal lifter).
        return_std : bool, default=False
            Also return the standard deviation of each lifted coordinate (mm, arena frame):
            per keypoint and coordinate, from the errors on the later frames of each camera
            that :meth:`fit` held out (``calibration_fraction``), scaled per frame by how far
            its features are from the training frames', calibrated so that 90 % of those
            errors lie within ``1.645 * std``.

        Returns
        -------
        poses : ndarray or DataFrame of shape (n_frames, n_keypoints * 3)
            3D poses in mm, ``nose_x, nose_y, nose_z, ...``; a DataFrame with ``X``'s index
            after ``set_output(transform="pandas")``.
        std : ndarray or DataFrame of shape (n_frames, n_keypoints * 3)
            Only with ``return_std=True``: the standard deviation of each coordinate of
            ``poses``, in the same container and columns.
        """
        P, Z = self._lift(X, camera, groups)
        out = self._as_output(X, to_flat(P))
        if not return_std:
            return out
        return out, self._as_output(X, to_flat(self._pose_std(Z, P.shape)))

    def score(
        self,
        X: pd.DataFrame | ArrayLike,
        y: pd.DataFrame | ArrayLike,
        sample_weight: ArrayLike | None = None,
        *,
        camera: Camera | None = None,
        groups: ArrayLike | None = None,
    ) -> float:
        """Negative MPJPE (mm) of the lifted 3D poses: greater is better, 0 is perfect.

        Parameters
        ----------
        X : DataFrame or array-like of shape (n_frames, n_keypoints * 2)
            The camera's pixels.
        y : DataFrame or array-like of shape (n_frames, n_keypoints * 3)
            True 3D poses (arena frame); NaN keypoints are left out.
        sample_weight : array-like of shape (n_frames,), default=None
            Weight of each frame.
        camera : Camera, default=None
            The camera; None: the ``camera`` parameter.
        groups : array-like of shape (n_frames,), default=None
            Sequence id of each row.

        Returns
        -------
        score : float
            ``-mpjpe(y, self.predict(X, camera=camera))``, in mm.
        """
        P, _ = self._lift(X, camera, groups)
        Y = self._check_y(y, len(P))
        return -float(mpjpe(Y, P, sample_weight=sample_weight))
