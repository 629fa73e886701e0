"""What the triangulators share: the cameras argument and the checks they cannot pass."""

from __future__ import annotations

import os
import warnings

import numpy as np

from sklift.cameras._camera import Camera

__all__ = ["EXPECTED_FAILED_CHECKS", "check_cameras", "flat_to_multiview", "resolve_keypoints"]


# scikit-learn's checks feed arbitrary numeric X with 1 to 10 columns. A triangulator reads its
# columns as ``n_cameras * n_keypoints * 3`` detections (camera-major, then keypoint, then x, y,
# likelihood), so with the two cameras of ``_test_instance`` any X whose number of columns is not a
# multiple of 6 is rejected at ``fit`` with a clear ValueError, and every check that needs a
# successful fit on such an X cannot pass. The triangulators' own tests run the same contracts
# (clone, pickle, idempotent fit, sample order, set_output, pipelines) on valid detections.
_COLUMNS = (
    "X must have n_cameras * n_keypoints * 3 columns; the check's X has a number of columns "
    "that is not a multiple of 3 * n_cameras, which fit rejects with a ValueError"
)
_COLUMN_CHECKS = [
    "check_dict_unchanged",
    "check_dont_overwrite_parameters",
    "check_dtype_object",
    "check_estimators_dtypes",
    "check_estimators_fit_returns_self",
    "check_estimators_overwrite_params",
    "check_estimators_pickle",
    "check_f_contiguous_array_estimator",
    "check_fit2d_1feature",
    "check_fit2d_1sample",
    "check_fit2d_predict1d",
    "check_fit_check_is_fitted",
    "check_fit_idempotent",
    "check_fit_score_takes_y",
    "check_methods_sample_order_invariance",
    "check_methods_subset_invariance",
    "check_n_features_in",
    "check_n_features_in_after_fitting",
    "check_pipeline_consistency",
    "check_positive_only_tag_during_fit",
    "check_readonly_memmap_input",
    "check_transformer_data_not_an_array",
    "check_transformer_general",
    "check_transformer_preserve_dtypes",
]

_ORDER = (
    "; besides, the orthogonal method fills a gap from neighbouring frames, so with gaps the "
    "output of a row depends on the other rows and their order"
)

EXPECTED_FAILED_CHECKS = {
    "OrthogonalTriangulator": {
        check: _COLUMNS + (_ORDER if "invariance" in check else "") for check in _COLUMN_CHECKS
    },
    "DLTTriangulator": {
        **dict.fromkeys(_COLUMN_CHECKS, _COLUMNS),
        "check_transformer_n_iter": (
            _COLUMNS + "; besides, max_iter bounds the refinement in transform, fit does no "
            "iterations and sets no n_iter_"
        ),
    },
}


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
        from sklift.io._anipose import read_anipose_calibration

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
            from sklift.cameras._calibration import cameras_from_projection_matrices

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
            stacklevel=3,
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
    from sklift.utils import check_multiview

    n_cams, n_cols = len(camera_names), flat.shape[1]
    if n_cols % (3 * n_cams):
        raise ValueError(
            f"X must have n_cameras * n_keypoints * 3 columns (x, y, likelihood per camera and "
            f"keypoint, camera-major) for the {n_cams} cameras {camera_names}; got {n_cols} "
            f"column(s), not a multiple of {3 * n_cams}."
        )
    values = flat.reshape(flat.shape[0], n_cams, -1, 3)
    return check_multiview(values)[0] if clean else values


def resolve_keypoints(estimator, X, n_keypoints, reset, frame_keypoints=None):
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
