"""Figures of poses, calibration, coverage and evaluation (matplotlib, an optional dependency).

Importing :mod:`sklift.plotting` does not import matplotlib; each function does when called and
raises an ImportError that says ``pip install matplotlib`` when it is missing.  No function calls
``plt.show()``: each takes an ``ax=`` to draw on and returns the Axes, so figures compose.
"""

from sklift.plotting._animation import animate_poses
from sklift.plotting._calibration import plot_height_calibration, plot_rig
from sklift.plotting._evaluation import (
    plot_coverage,
    plot_error_per_keypoint,
    plot_evaluation,
    plot_window_sweep,
)
from sklift.plotting._pose import plot_pose_3d, plot_pose_comparison, plot_trajectories
from sklift.plotting._skeleton import get_skeleton

__all__ = [
    "animate_poses",
    "get_skeleton",
    "plot_coverage",
    "plot_error_per_keypoint",
    "plot_evaluation",
    "plot_height_calibration",
    "plot_pose_3d",
    "plot_pose_comparison",
    "plot_rig",
    "plot_trajectories",
    "plot_window_sweep",
]
