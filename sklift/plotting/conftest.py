"""Doctests of sklift.plotting draw on matplotlib's Agg backend and close their figures.

Importing this module has no side effects (it imports neither pytest nor matplotlib): tools that
walk the package, such as :func:`sklift.utils.all_estimators`, may import it.
"""

import importlib.util
import sys

# Without the optional dependency, the examples are not collected.
collect_ignore_glob = [] if importlib.util.find_spec("matplotlib") else ["*.py"]


def pytest_configure(config):
    """Select the non-interactive Agg backend before any example runs."""
    if importlib.util.find_spec("matplotlib"):
        import matplotlib

        matplotlib.use("Agg")


def pytest_runtest_teardown(item, nextitem):
    """Close the figures an example left open."""
    if "matplotlib.pyplot" in sys.modules:
        sys.modules["matplotlib.pyplot"].close("all")
