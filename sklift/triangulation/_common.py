"""Checks of scikit-learn's suite that the triangulators cannot pass, with the reason for each."""

from sklift.triangulation._orthogonal import EXPECTED_FAILED_CHECKS_ORTHO

EXPECTED_FAILED_CHECKS = {**EXPECTED_FAILED_CHECKS_ORTHO}
