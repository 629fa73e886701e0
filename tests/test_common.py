"""scikit-learn's estimator checks over every public sklift estimator."""

import importlib
import pkgutil

import pytest
from sklearn.utils.estimator_checks import parametrize_with_checks

import sklift
from sklift.utils import all_estimators


def _expected_failed_checks_tables():
    """Merge the ``EXPECTED_FAILED_CHECKS`` tables that subpackages keep in ``_common`` modules."""
    merged = {}
    for info in pkgutil.walk_packages(sklift.__path__, prefix="sklift."):
        if info.name.endswith("._common"):
            table = getattr(importlib.import_module(info.name), "EXPECTED_FAILED_CHECKS", {})
            for name, checks in table.items():
                merged.setdefault(name, {}).update(checks)
    return merged


def _instances():
    """One instance per estimator; estimators with a ``_test_instance`` classmethod build their own
    (small networks, required cameras), the others use their defaults."""
    out = []
    for _, cls in all_estimators():
        make = getattr(cls, "_test_instance", None)
        out.append(make() if make is not None else cls())
    return out


EXPECTED = _expected_failed_checks_tables()


def test_all_estimators_are_discovered():
    names = [name for name, _ in all_estimators()]
    assert names == sorted(names)
    assert len(names) == len(set(names))


@parametrize_with_checks(
    _instances(), expected_failed_checks=lambda est: EXPECTED.get(type(est).__name__, {})
)
def test_sklearn_compatible_estimator(estimator, check):
    check(estimator)


@pytest.mark.parametrize("est", _instances(), ids=lambda e: type(e).__name__)
def test_estimator_has_full_docstring(est):
    doc = type(est).__doc__ or ""
    for section in ("Parameters", "Examples"):
        assert section in doc, f"{type(est).__name__} docstring lacks a {section} section"
