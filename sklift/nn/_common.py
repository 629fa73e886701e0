"""Estimator checks of scikit-learn that the lifters cannot pass, with the reason.

The lifters' ``_test_instance()`` class methods give the small, fast instances to check.
"""

__all__ = ["EXPECTED_FAILED_CHECKS"]

_TIME_ORDER = (
    "rows are frames in time order: a frame's prediction depends on its neighbouring rows, "
    "so predicting a subset or a permutation of the rows changes it by design"
)
_FLOAT32_BATCH = (
    "torch computes in float32 and its matrix products round differently for different "
    "batch sizes (one row against twenty): predictions agree to about 1e-6 relative, not to "
    "the check's 1e-7"
)

EXPECTED_FAILED_CHECKS = {
    "LinearLifter": {"check_methods_subset_invariance": _FLOAT32_BATCH},
    "TemporalConvLifter": {
        "check_methods_subset_invariance": _TIME_ORDER,
        "check_methods_sample_order_invariance": _TIME_ORDER,
    },
}
