"""
From a DeepLabCut file of the bottom camera to 3D, and an animation
===================================================================

A lab's everyday job: DeepLabCut has tracked the keypoints in the video of the bottom camera
(under a glass floor), and the 3D poses are wanted.  A :class:`~sklift.lifting.ViewLifter`
trained on frames that were also triangulated from the rig's five cameras gives them from
the bottom camera alone: it reads the camera's pixels, infers each keypoint's height and puts
it back on its line of sight.

Here the paper's rig (a bottom camera and four side cameras, Sarkar et al. 2021) is
simulated around the bundled recording of a real, freely moving mouse (origin:
github.com/talmolab/stac-mjx, ``tests/data/test_mouse_mocap_3600_frames.h5``,
BSD-3-Clause), so the true 3D poses are known.
"""

# %%
# Film the real mouse with the simulated rig
# ------------------------------------------
# :func:`~sklift.datasets.make_rig` builds the five cameras (each a little off nominal, as a
# real rig is), and :func:`~sklift.datasets.simulate_session` films eight of the mouse's
# keypoints with DeepLabCut-like detections: pixel noise, occlusions by the body,
# low-likelihood guesses and a few confident outliers.  The recording's frames 1500 to 2999
# are used (30 s at 50 Hz), whose last fifth holds a few rears.
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from sklift.datasets import (
    load_mouse3d,
    make_rig,
    simulate_calibration_session,
    simulate_session,
)
from sklift.io import read_dlc, write_dlc
from sklift.lifting import make_view_lifter
from sklift.plotting import animate_poses, plot_pose_comparison
from sklift.triangulation import OrthogonalTriangulator
from sklift.utils import make_feature_names

mouse = load_mouse3d()
keypoints = ["Nose", "Ear_L", "Ear_R", "Forepaw_L", "Forepaw_R", "MTP_L", "MTP_R", "Tail_0"]
index = [mouse.keypoints.index(k) for k in keypoints]
frames = slice(1500, 3000)
rig = make_rig(random_state=0)
session = simulate_session(mouse.poses[frames, index], keypoints=keypoints, rig=rig, random_state=0)
n_frames = len(session.poses)
print(session.camera_names, session.detections.shape)

# %%
# The bottom camera's DeepLabCut file
# -----------------------------------
# :func:`~sklift.io.write_dlc` writes the bottom camera's detections as DeepLabCut does (an
# ``.h5`` file with the scorer, keypoint and coordinate levels), and
# :func:`~sklift.io.read_dlc` reads them back, as it reads a lab's real DeepLabCut output:
# one row per video frame, columns ``(keypoint, coord)`` with ``x, y, likelihood``.
folder = Path(tempfile.mkdtemp())
write_dlc(session.detections["bottom"], folder / "mouse_bottom.h5")
bottom = read_dlc(folder / "mouse_bottom.h5")
print(bottom.iloc[:3, :6].round(2))

# %%
# The lifter's input, ``X2d``, is the pixels ``x, y`` of every keypoint (columns
# ``Nose_x, Nose_y, ...``), with an integer frame index: it tells the lifter which rows
# follow each other in time.  Detections with a likelihood below 0.6 are dropped to NaN; the
# :class:`~sklift.lifting.ViewLifter` fills such gaps over time (an exponentially weighted
# moving average, within each sequence).
reliable = {k: bottom[(k, "likelihood")] >= 0.6 for k in keypoints}
X2d = pd.DataFrame(
    {f"{k}_{c}": bottom[(k, c)].where(reliable[k]) for k in keypoints for c in ("x", "y")}
)
X2d.index = pd.RangeIndex(frames.start, frames.stop, name="frame")
print(f"{X2d.isna().to_numpy().mean():.1%} of the bottom camera's detections dropped")

# %%
# The 3D training poses: triangulated from the five cameras
# ---------------------------------------------------------
# The 3D poses the lifter learns from come from the whole rig, as in the paper: the rig is
# calibrated on a recording of a marked cylinder, and the orthogonal method
# (:class:`~sklift.triangulation.OrthogonalTriangulator`) takes ``x, y`` from the bottom
# camera and the height from the side cameras.  Triangulated poses are not the truth; the
# simulation knows the truth, so their error is measured too.
calib = simulate_calibration_session(rig, n_positions=60, random_state=1)
tri = OrthogonalTriangulator.from_calibration(
    calib, parallax_correction=True, bottom_camera=rig["bottom"].center
)
Y3d = pd.DataFrame(
    tri.fit_transform(session.detections),
    index=X2d.index,
    columns=make_feature_names(keypoints, ("x", "y", "z")),
)
truth = session.poses  # (n_frames, n_keypoints, 3), the simulator's ground truth in mm
triangulated = Y3d.to_numpy().reshape(truth.shape)
print(f"triangulation error: {np.linalg.norm(triangulated - truth, axis=-1).mean():.2f} mm")

# %%
# Train on the first 80 %, lift the last 20 %
# -------------------------------------------
# ``camera=rig["bottom"]`` is the calibrated bottom camera (a :class:`~sklift.cameras.Camera`,
# as a checkerboard calibration gives): the lifter sees where each keypoint's line of sight
# crosses the floor and puts the lifted keypoint on that line at the lifted height.  (The
# triangulator ``tri``, its floor map and the bottom camera's centre, works as well.)  The
# model trains on the first 80 % of the frames, less a gap of one temporal window, and lifts
# the held-out last fifth from the bottom camera's pixels alone.  The lifter is the
# ``"quick"`` preset's :class:`~sklift.nn.TemporalConvLifter` (a window of 9 frames, 256
# channels, 20 epochs), which trains in seconds on a CPU.
model = make_view_lifter("xy", "temporal", camera=rig["bottom"], random_state=0)
window = model.get_params()["lifter__window"]
n_test = n_frames // 5
train = slice(0, n_frames - n_test - window)
test = slice(n_frames - n_test, n_frames)
model.fit(X2d.iloc[train], Y3d.iloc[train])
lifted = model.predict(X2d.iloc[test]).to_numpy().reshape(-1, len(keypoints), 3)  # mm, arena
true_test = truth[test]

# A baseline that knows no pose: every keypoint at its mean training height.
mean_height = Y3d.iloc[train][[f"{k}_z" for k in keypoints]].mean().to_numpy()
print(f"held-out 3D error, lifted:     {np.linalg.norm(lifted - true_test, axis=-1).mean():.2f} mm")
print(f"held-out height error, lifted: {np.abs(lifted - true_test)[..., 2].mean():.2f} mm")
print(f"height error, mean pose:       {np.abs(mean_height - true_test[..., 2]).mean():.2f} mm")

# %%
# The lifted 3D error includes the error of ``x, y``: the pixels are noisy, and a
# wrong height moves a keypoint along its line of sight.  The mean pose is a strong baseline
# for the paws, which stay near the floor; the lift pays off where the height changes, above
# all at the head when the mouse rears.

# %%
# Three held-out frames
# ---------------------
# The truth (solid) and the pose lifted from the bottom camera (dashed), at the held-out
# frame with the highest nose (a rear) and two others.
rear = int(np.argmax(true_test[:, keypoints.index("Nose"), 2]))
shown = sorted({0, n_test // 2, rear})
fig = plt.figure(figsize=(12, 4.5), layout="constrained")
for i, f in enumerate(shown):
    ax = fig.add_subplot(1, len(shown), i + 1, projection="3d")
    plot_pose_comparison(true_test[f], lifted[f], keypoints, ax=ax, labels=("true", "lifted"))
    error = np.linalg.norm(lifted[f] - true_test[f], axis=-1).mean()
    ax.set_title(f"frame {X2d.index[test][f]}: error {error:.1f} mm")
    ax.view_init(elev=15, azim=-70)

# %%
# An animation of the lifted frames
# ---------------------------------
# :func:`~sklift.plotting.animate_poses` writes the truth and the lifted poses overlaid, on
# axes that follow the animal, as a GIF (Pillow; ``.mp4`` needs ffmpeg): every second frame of
# the first 40 held-out frames, with each frame's error in the title.  Open the file it prints in a web browser or an image
# viewer.
gif = animate_poses(
    true_test,
    lifted,
    folder / "lifted.gif",
    keypoints=keypoints,
    frames=slice(0, 40, 2),
    fps=25,
    titles=("truth", "lifted from the bottom camera"),
    dpi=60,
)
print(f"wrote {gif} ({gif.stat().st_size / 1e3:.0f} kB)")
plt.show()
