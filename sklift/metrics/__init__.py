"""Pose errors (MPJPE and its aligned variants) and sequence-aware scorers."""

from sklift.metrics._pose import mpjpe, n_mpjpe, p_mpjpe, per_keypoint_error
from sklift.metrics._scorer import (
    get_scorer,
    make_sequence_scorer,
    mpjpe_scorer,
    n_mpjpe_scorer,
    p_mpjpe_scorer,
)

__all__ = [
    "get_scorer",
    "make_sequence_scorer",
    "mpjpe",
    "mpjpe_scorer",
    "n_mpjpe",
    "n_mpjpe_scorer",
    "p_mpjpe",
    "p_mpjpe_scorer",
    "per_keypoint_error",
]
