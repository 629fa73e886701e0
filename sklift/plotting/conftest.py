"""Doctests of sklift.plotting draw on matplotlib's Agg backend and close their figures."""

import pytest

try:
    import matplotlib
except ImportError:  # the optional dependency is missing: skip the examples
    collect_ignore_glob = ["*.py"]
else:
    matplotlib.use("Agg")


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    if "matplotlib.pyplot" in __import__("sys").modules:
        import matplotlib.pyplot as plt

        plt.close("all")
