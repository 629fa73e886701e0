"""Array conventions, validation helpers, estimator discovery and safe model files."""

from sklift.utils._discovery import all_estimators
from sklift.utils._guards import COORDINATE_BOUND, check_coordinate_bound, check_numeric_cells
from sklift.utils._persistence import TRUSTED_TYPES, load_model, save_model
from sklift.utils._sequences import check_groups, sequence_bounds, sequence_ids
from sklift.utils._validation import (
    COORDS_2D,
    COORDS_3D,
    DETECTION_COORDS,
    check_keypoint_indices,
    check_multiview,
    check_n_dims,
    make_feature_names,
    multiview_to_frame,
    parse_feature_names,
    to_flat,
    to_pose_array,
)

__all__ = [
    "COORDINATE_BOUND",
    "check_coordinate_bound",
    "COORDS_2D",
    "COORDS_3D",
    "DETECTION_COORDS",
    "TRUSTED_TYPES",
    "all_estimators",
    "check_groups",
    "check_numeric_cells",
    "check_keypoint_indices",
    "check_multiview",
    "check_n_dims",
    "load_model",
    "make_feature_names",
    "multiview_to_frame",
    "parse_feature_names",
    "save_model",
    "sequence_bounds",
    "sequence_ids",
    "to_flat",
    "to_pose_array",
]
