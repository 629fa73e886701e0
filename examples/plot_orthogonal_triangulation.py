"""
Orthogonal triangulation of a five-camera session from DeepLabCut files
=======================================================================

The paper's triangulation takes ``x, y`` of every keypoint from the bottom camera and its
height ``z`` from whichever side camera detects it reliably (likelihood above 0.95), and fills
the rest over time.  This example runs it the way an experiment does: one DeepLabCut file per
camera, read into multi-view detections, a triangulator calibrated on a cylinder recording,
and the coverage report that says what was measured and what was filled.

The session is simulated (:func:`sklift.datasets.simulate_session`): a mouse walking, rearing
and grooming in the paper's five-camera rig, with a detector model that loses keypoints hidden
behind the body, so the true 3D poses are known.
"""

# %%
# Write the detections as DeepLabCut files
# ----------------------------------------
# One ``.h5`` file per camera, as DeepLabCut writes them (columns ``scorer, bodyparts,
# coords``), in a temporary folder.  Replace this cell with the paths of your own files.
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from sklift.datasets import coverage_report, simulate_calibration_session, simulate_session
from sklift.io import read_dlc, write_dlc
from sklift.metrics import mpjpe, per_keypoint_error
from sklift.plotting import plot_coverage, plot_error_per_keypoint, plot_trajectories
from sklift.triangulation import OrthogonalTriangulator

session = simulate_session(n_frames=1500, random_state=1)
folder = Path(tempfile.mkdtemp())
files = write_dlc(session.detections, str(folder / "mouse_{camera}.h5"))
print([Path(f).name for f in files])

# %%
# Read them back as multi-view detections
# ---------------------------------------
# :func:`~sklift.io.read_dlc` takes a dict ``{camera: file}`` and returns one DataFrame with a
# column MultiIndex ``(camera, keypoint, coord)``; it refuses cameras that differ in frame
# count or keypoints.
cameras = ["bottom", "side1", "side2", "side3", "side4"]
detections = read_dlc({camera: folder / f"mouse_{camera}.h5" for camera in cameras})
print(detections.shape)
print(detections["side1"].iloc[:3].round(2))

# %%
# How often does a side camera see each keypoint?
# -----------------------------------------------
# :func:`~sklift.datasets.coverage_report` counts the detections above the paper's likelihood
# threshold, per camera and for any side camera.  Its last row, ``"(all)"``, is the fraction of
# frames in which every keypoint is covered; the paper reports 86 %.  A paw behind the body is
# hidden from some side cameras, rarely from all four.
report = coverage_report(detections, threshold=0.95)
print(report.round(2))
print(f"frames with every keypoint seen by a side camera: {report.loc['(all)', 'any_side']:.0%}")

fig, ax = plt.subplots(figsize=(7, 4), layout="constrained")
plot_coverage(report, kind="heatmap", ax=ax)
ax.set_title("Reliable detections (likelihood > 0.95) per camera")

# %%
# Calibrate and triangulate
# -------------------------
# The triangulator is calibrated on a cylinder recording of the same rig (see the height
# calibration example).  ``parallax_correction`` moves each point along the bottom camera's
# line of sight to its height, which needs the bottom camera's optical centre.
calib = simulate_calibration_session(rig=session.rig, random_state=0)
tri = OrthogonalTriangulator.from_calibration(
    calib, bottom_camera=session.rig["bottom"], parallax_correction=True
)
poses = tri.fit_transform(detections)
print(poses.shape, tri.get_feature_names_out()[:3])

# %%
# The coverage report of the triangulation
# ----------------------------------------
# ``triangulate`` returns the poses with a table of what was measured (both ``x, y`` and ``z``
# from a camera), filled over time, or left missing, per keypoint; ``z_from_<camera>`` says how
# often each side camera contributed a height.
result = tri.triangulate(detections)
coverage = result.coverage
print(coverage[["xy_measured", "z_measured", "measured", "filled", "missing"]].round(3))
print(coverage.filter(like="z_from_").round(3))

fig, ax = plt.subplots(figsize=(7, 4), layout="constrained")
plot_coverage(coverage[["measured", "filled", "missing"]], ax=ax)
fig.suptitle("Triangulated points: measured, filled over time, missing")

# %%
# Against the truth
# -----------------
# The simulation knows the true poses.  The error is largest for the keypoints the bottom
# camera loses most often (the ears, which the head hides from below): their ``x, y`` is then
# filled over time, and a fill cannot follow a fast movement.
print(f"MPJPE: {mpjpe(session.poses, result.poses):.2f} mm")
errors = pd.Series(per_keypoint_error(session.poses, result.poses), index=session.keypoints)

fig, ax = plt.subplots(figsize=(6, 3.5), layout="constrained")
plot_error_per_keypoint(errors, ax=ax)
ax.set_title("3D error of the triangulation per keypoint")

# %%
# Side views that disagree
# ------------------------
# A confident wrong detection in a side camera (the simulated detector makes 0.5 % of them: a
# left/right swap or a jump of tens of pixels, with a high likelihood) passes the likelihood
# threshold, and the paper's average spreads it over the point's height.  Beyond the paper,
# ``outlier_threshold`` (mm) leaves out a side view whose height is that far from the median of
# the point's side views (or both of two that disagree by more).  The simulation knows which
# detections were wrong, so we can look at those points alone.
robust = (
    OrthogonalTriangulator.from_calibration(
        calib, bottom_camera=session.rig["bottom"], parallax_correction=True, outlier_threshold=5.0
    )
    .fit(detections)
    .triangulate(detections)
)
side = [session.camera_names.index(c) for c in tri.side_cameras_]
wrong = session.outliers[:, side].any(axis=1) & result.measured
for name, res in (("average of all side views", result), ("outlier_threshold=5", robust)):
    err = np.linalg.norm(res.poses[wrong] - session.poses[wrong], axis=-1)
    print(f"{name:26s}: median {np.median(err):.2f} mm, p95 {np.percentile(err, 95):.2f} mm")
print(f"side views left out: {int(robust.n_side_rejected.sum())}")

# %%
# Bottom views that the side cameras or the speed contradict
# ----------------------------------------------------------
# The bottom camera's detector makes the same kind of confident mistakes, and a wrong ``x, y``
# moves the point by centimetres.  By default the triangulator rejects a bottom detection
# that the side cameras put elsewhere (``side_tolerance``, mm across their lines of sight:
# ``fit`` learns where across each side view a point on the floor appears) or that jumps away
# and back faster than an animal moves (``max_speed``, mm per frame), and fills it like a
# missing one.  ``side_tolerance=None, max_speed=None`` is the paper's method.
paper = (
    OrthogonalTriangulator.from_calibration(
        calib,
        bottom_camera=session.rig["bottom"],
        parallax_correction=True,
        side_tolerance=None,
        max_speed=None,
    )
    .fit(detections)
    .triangulate(detections)
)
wrong_xy = session.outliers[:, session.camera_names.index("bottom")]
for name, res in (("paper's method", paper), ("bottom outliers rejected", result)):
    err = np.linalg.norm(res.poses[wrong_xy] - session.poses[wrong_xy], axis=-1)
    print(f"{name:26s}: median {np.median(err):.2f} mm, p95 {np.percentile(err, 95):.2f} mm")
print(
    f"bottom detections rejected: {int(result.bottom_rejected_side.sum())} by the side "
    f"cameras, {int(result.bottom_rejected_speed.sum())} as jumps (the simulator made "
    f"{int(wrong_xy.sum())} confident bottom outliers; the side test also rejects occluded "
    "guesses that pass the likelihood threshold)"
)

# %%
# The nose over ten seconds: measured stretches follow the truth within a millimetre or two;
# while the mouse rears (between 3 and 6 s) the bottom camera loses the nose, and its ``x, y``
# are interpolated, as the straight dashed stretches show.
fig, axes = plt.subplots(3, 1, figsize=(7, 6), sharex=True, layout="constrained")
plot_trajectories(
    {"true": session.poses[:500, [0]], "triangulated": result.poses[:500, [0]]},
    keypoints=["nose"],
    ax=axes,
    fps=session.fps,
)
fig.suptitle("The nose, true and triangulated")
plt.show()
