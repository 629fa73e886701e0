"""scikit-learn's estimator checks over every public sklift estimator."""

import pytest
from sklearn.utils.estimator_checks import (
    _check_name,
    estimator_checks_generator,
    parametrize_with_checks,
)

from sklift.utils import all_estimators
from sklift.utils._test_common import EXPECTED_FAILED_CHECKS, expected_failed_checks


def _instances():
    """One instance per estimator; estimators with a ``_test_instance`` classmethod build their own
    (small networks, required cameras), the others use their defaults."""
    out = []
    for _, cls in all_estimators():
        make = getattr(cls, "_test_instance", None)
        out.append(make() if make is not None else cls())
    return out


def test_all_estimators_are_discovered():
    names = [name for name, _ in all_estimators()]
    assert names == sorted(names)
    assert len(names) == len(set(names))


def test_expected_failed_checks_name_real_estimators_and_checks():
    # A stale entry (an estimator renamed, a check scikit-learn dropped) would never run, and
    # strict xfail could not catch it.
    assert set(EXPECTED_FAILED_CHECKS) <= {name for name, _ in all_estimators()}
    for est in _instances():
        listed = set(expected_failed_checks(est))
        run = {_check_name(check) for _, check in estimator_checks_generator(est)}
        assert listed <= run, (type(est).__name__, sorted(listed - run))


@parametrize_with_checks(_instances(), expected_failed_checks=expected_failed_checks)
def test_sklearn_compatible_estimator(estimator, check):
    check(estimator)


@pytest.mark.parametrize("est", _instances(), ids=lambda e: type(e).__name__)
def test_estimator_has_full_docstring(est):
    doc = type(est).__doc__ or ""
    for section in ("Parameters", "Examples"):
        assert section in doc, f"{type(est).__name__} docstring lacks a {section} section"
