"""Scikit-learn estimator checks that the camera calibrators cannot pass.

``EXPECTED_FAILED_CHECKS`` maps an estimator class name to ``{check name: reason}``;
``tests/test_common.py`` collects it.  :class:`~sklift.cameras.HeightCalibrator` passes every
check, so the table is empty.
"""

__all__ = ["EXPECTED_FAILED_CHECKS"]

EXPECTED_FAILED_CHECKS: dict = {}
