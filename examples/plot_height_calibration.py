"""
Height calibration of the orthogonal rig with a marked cylinder
===============================================================

The paper's rig films the mouse from below, through a glass floor, and from four side cameras
that look horizontally at the arena.  No checkerboard is visible to all of them at once, so
Sarkar et al. (2021) calibrate each side camera on its own: a cylinder with markers at three
known heights is moved over the arena; the bottom camera sees where it stands, each side camera
sees at which pixel row each marker appears.  A polynomial then turns a pixel row into a height,
given the floor position (the paper's Fig. 3).

This example simulates that recording with the five-camera rig of
:func:`sklift.datasets.make_rig`, fits the floor homography and the height calibrators, and
checks them on cylinder positions the fit has not seen.
"""

# %%
# The rig and the calibration recording
# -------------------------------------
# The cylinder stands at 60 random places; its markers are at 10, 40 and 70 mm.  The
# detections have the layout of DeepLabCut output for several cameras: a column MultiIndex
# ``(camera, keypoint, coord)`` with keypoints ``base``, ``marker_0``, ``marker_1``,
# ``marker_2``.  The bottom camera also detects a grid of marks on the floor, 50 mm apart.
import matplotlib.pyplot as plt
import numpy as np

from sklift.cameras import (
    HeightCalibrator,
    calibrate_heights,
    fit_floor_homography,
    height_calibration_data,
)
from sklift.datasets import simulate_calibration_session
from sklift.plotting import plot_height_calibration, plot_rig

calib = simulate_calibration_session(n_positions=60, heights=(10.0, 40.0, 70.0), random_state=0)
print(calib.rig)
print(calib.detections["side1"].iloc[:3].round(1))

fig = plt.figure(figsize=(6.5, 5))
ax = fig.add_subplot(projection="3d")
plot_rig(calib.rig, ax=ax)
ax.scatter(*calib.positions.T, 0.0, s=8, color="k", label="cylinder positions")
ax.legend(loc="upper left")
ax.set_title("The five-camera rig and the 60 cylinder positions")

# %%
# The floor homography of the bottom camera
# -----------------------------------------
# The bottom camera's pixels map to the floor (``z = 0``) by a homography fitted on the floor
# marks.  Given the camera's intrinsics, the pixels are undistorted first.
floor = fit_floor_homography(calib.floor_pixels, calib.floor_points, camera=calib.rig["bottom"])
print(floor)

# %%
# One height calibrator per side camera
# -------------------------------------
# :func:`~sklift.cameras.calibrate_heights` collects, for every side camera, one row
# ``[v, x, y]`` per reliable marker detection (the marker's pixel row and the cylinder's floor
# position from the bottom camera) with its known height, fits a clone of the template
# ``calibrator`` (here a degree-2 polynomial, the default) and cross-validates it grouped by
# cylinder position: ``cv_rmse_mm`` is the error at positions the fit has not seen.  The
# heights may also name their markers, ``{"marker_0": 10.0, "marker_1": 40.0, ...}``.
result = calibrate_heights(
    calib.detections, calib.heights, floor, calibrator=HeightCalibrator(degree=2)
)
print(
    result.report[["n_samples", "n_positions", "rmse_mm", "cv_rmse_mm", "cv_p95_abs_mm"]].round(3)
)

# %%
# The paper's Fig. 3: pixel row against height
# --------------------------------------------
# Each dot is one marker detection in ``side1``, at its pixel row and its known height, coloured
# by the cylinder's distance to the camera.  A marker lower in the image (a larger row) is
# lower in the arena; the nearer the cylinder, the more rows one millimetre spans, so the lines
# of the fitted polynomial, drawn at three distances, are steeper far from the camera.
X, y = height_calibration_data(calib.detections, "side1", floor, calib.heights)
fig, ax = plt.subplots(figsize=(6.5, 4.5), layout="constrained")
plot_height_calibration(result.calibrators["side1"], X, y, camera=calib.rig["side1"], ax=ax)
ax.set_title("Height calibration of side1 (paper Fig. 3)")

# %%
# Check on new positions
# ----------------------
# A second recording, with other cylinder positions and a fourth marker height the calibration
# never saw (55 mm), tests the calibrators where it matters: the height of any point.
test = simulate_calibration_session(n_positions=30, heights=(25.0, 55.0), random_state=1)
for camera in ["side1", "side2", "side3", "side4"]:
    X_new, y_new = height_calibration_data(test.detections, camera, floor, test.heights)
    error = result.calibrators[camera].predict(X_new) - y_new
    print(f"{camera}: RMSE {np.sqrt(np.mean(error**2)):.2f} mm on {len(y_new)} new markers")
plt.show()
