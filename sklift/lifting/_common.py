"""Estimator checks of scikit-learn that the pose lifters cannot pass, with the reason.

``tests/test_common.py`` collects ``EXPECTED_FAILED_CHECKS`` from every ``_common`` module.
"""

__all__ = ["EXPECTED_FAILED_CHECKS"]

_NOT_POSES = (
    "scikit-learn's check data are not poses: the check fits on X whose columns are not two "
    "per keypoint of at least two keypoints (nose and tail base), or on a y that is not three "
    "columns (x, y, z) per keypoint of X (a 1-D y, for most checks); ViewLifter says which in "
    "a clear ValueError. tests/test_view_lifter.py runs what the check verifies on real poses"
)

_VIEW_LIFTER_CHECKS = [
    "check_dict_unchanged",
    "check_dont_overwrite_parameters",
    "check_dtype_object",
    "check_estimators_dtypes",
    "check_estimators_fit_returns_self",
    "check_estimators_overwrite_params",
    "check_estimators_pickle",
    "check_f_contiguous_array_estimator",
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
    "check_regressor_data_not_an_array",
    "check_regressor_multioutput",
    "check_regressors_int",
    "check_regressors_no_decision_function",
    "check_regressors_train",
]

_NOT_POSES_CAMERA = (
    "scikit-learn's check data are not poses: CameraLifter fits pixels (two columns per "
    "keypoint) to 3D poses (three columns per keypoint of X); the checks pass a 1-D y, or "
    "random values whose 'frames' have no spread to place on lines of sight, and CameraLifter "
    "says which in a clear ValueError. tests/test_camera_lifter.py runs what the check "
    "verifies on real poses"
)

EXPECTED_FAILED_CHECKS = {
    "ViewLifter": dict.fromkeys(_VIEW_LIFTER_CHECKS, _NOT_POSES),
    "CameraLifter": dict.fromkeys([*_VIEW_LIFTER_CHECKS, "check_fit2d_1sample"], _NOT_POSES_CAMERA),
}
