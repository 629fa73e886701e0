"""Repository-wide pytest set-up: figures draw on matplotlib's Agg backend and are closed."""

import importlib.util
import sys

# Without the optional dependency, the plotting examples are not collected.
collect_ignore_glob = [] if importlib.util.find_spec("matplotlib") else ["sklift/plotting/*.py"]


def pytest_configure(config):
    """Select the non-interactive Agg backend before any example runs."""
    if importlib.util.find_spec("matplotlib"):
        import matplotlib

        matplotlib.use("Agg")


def pytest_runtest_teardown(item, nextitem):
    """Close the figures an example left open."""
    plt = sys.modules.get("matplotlib.pyplot")
    if plt is not None:  # a test may block the module by setting it to None
        plt.close("all")
