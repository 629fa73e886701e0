"""
Train once, save with joblib, lift new sessions from the bottom camera alone
============================================================================

The paper's use case: a five-camera rig gives triangulated 3D poses to train a lift-pose model;
later experiments film with the bottom camera only, and the model restores the height of every
keypoint.  This example trains the model, saves it with :mod:`joblib` together with the bottom
camera's floor map, and then runs the analysis script a lab would run on a new session: load the
file, read a DeepLabCut file of the bottom camera, lift, and get 3D poses in the arena.

Both sessions are simulated (:func:`sklift.datasets.simulate_session`), so the true 3D poses of
the new session are known.
"""

# %%
# Training: triangulate a five-camera session
# -------------------------------------------
# The rig is calibrated on a cylinder recording, then a 3000-frame session (a minute at 50 Hz)
# is triangulated.  Parallax correction is left off: a bottom camera alone gives the floor
# position a keypoint is seen at, so the model is trained on that too.
import tempfile
from pathlib import Path

import joblib
import matplotlib.pyplot as plt
import numpy as np

from sklift.datasets import simulate_calibration_session, simulate_session
from sklift.model_selection import make_lifter, make_lifting_data
from sklift.triangulation import OrthogonalTriangulator

calib = simulate_calibration_session(random_state=0)
tri = OrthogonalTriangulator.from_calibration(calib)
train_session = simulate_session(n_frames=3000, random_state=1)
poses = tri.fit_transform(train_session.detections)
keypoints = train_session.keypoints
print(poses.shape, keypoints)

# %%
# Train the lifter and save it
# ----------------------------
# :func:`~sklift.model_selection.make_lifting_data` aligns the poses egocentrically and splits
# them into the bottom view ``(x, y)`` and the height; :func:`~sklift.model_selection.make_lifter`
# is the paper's z-scored pipeline around a :class:`~sklift.nn.TemporalConvLifter` (small here,
# to train in seconds).  One joblib file holds everything the analysis needs: the model, the
# bottom camera's floor map and the keypoint order.
X2d, height = make_lifting_data(poses, keypoints, scenario="xy")
model = make_lifter(
    "temporal",
    preset="small",
    window=27,
    channels=64,
    max_epochs=15,
    batch_size=256,
    random_state=0,
)
model.fit(X2d, height)

folder = Path(tempfile.mkdtemp())
path = folder / "bottom_lifter.joblib"
joblib.dump({"model": model, "floor_map": tri.floor_map, "keypoints": keypoints}, path, compress=3)
print(f"saved {path.name}: {path.stat().st_size / 1e6:.2f} MB")

# %%
# A new session, filmed from below
# --------------------------------
# The new experiment records the bottom camera only; DeepLabCut writes one file.
from sklift.io import write_dlc

new_session = simulate_session(n_frames=1000, random_state=7)
write_dlc(new_session.detections["bottom"], folder / "session7_bottom.h5")

# %%
# The analysis script
# -------------------
# Everything below needs only the two files: the saved model and the DeepLabCut output.  It
# keeps reliable detections, maps them to the floor (mm), fills the gaps over time, aligns
# each frame, lifts the height and puts it back with the arena ``x, y``.  The egocentric
# alignment turns about the vertical axis only, so the lifted height is the height in the
# arena.  A model trained on a GPU loads here too, on the CPU.
import joblib
import pandas as pd

from sklift.io import read_dlc
from sklift.preprocessing import align_egocentric, fill_gaps
from sklift.utils import make_feature_names, to_flat, to_pose_array

saved = joblib.load(folder / "bottom_lifter.joblib")
model, floor_map, keypoints = saved["model"], saved["floor_map"], saved["keypoints"]

bottom = read_dlc(folder / "session7_bottom.h5")  # columns (keypoint, coord)
detections = to_pose_array(bottom[keypoints].to_numpy(), 3)  # (n_frames, n_keypoints, x y lik.)
pixels = np.where(detections[..., 2:] > 0.6, detections[..., :2], np.nan)  # unreliable: gaps

xy = floor_map.transform(pixels)  # (n_frames, n_keypoints, 2), mm on the floor
xy = to_pose_array(fill_gaps(to_flat(xy), method="ewma"), 2)
aligned = align_egocentric(xy, keypoints=keypoints, return_transform=False)
X_new = pd.DataFrame(to_flat(aligned), columns=make_feature_names(keypoints, ("x", "y")))
z = model.predict(X_new)  # (n_frames, n_keypoints), mm

poses3d = np.concatenate([xy, z[..., None]], axis=-1)  # arena x, y from the floor, lifted z
print(poses3d.shape)

# %%
# How good is the lifted height?
# ------------------------------
# The simulation knows the truth.  The lifted height is compared with the true height, and with
# a model that knows no pose (each keypoint at its mean training height).  The lifted height
# follows the rear (at about 12 s) and the forepaw's strokes while the mouse grooms (2 to 5 s),
# at times a few mm off: the network is small and saw one minute of behaviour.
truth = new_session.poses
error = np.abs(z - truth[..., 2])
baseline = np.abs(height.mean().to_numpy() - truth[..., 2])
print(f"height error, lifted:        {error.mean():.2f} mm")
print(f"height error, mean baseline: {baseline.mean():.2f} mm")

t = np.arange(len(z)) / new_session.fps
fig, axes = plt.subplots(2, 1, figsize=(7, 5), sharex=True, layout="constrained")
for ax, name in zip(axes, ["nose", "forepaw_left"], strict=True):
    k = keypoints.index(name)
    ax.plot(t, truth[:, k, 2], label="true", color="k", lw=1)
    ax.plot(t, z[:, k], label="lifted from the bottom camera", color="C1", lw=1)
    ax.set_ylabel(f"{name} z (mm)")
axes[-1].set_xlabel("time (s)")
axes[0].set_ylim(top=1.35 * axes[0].get_ylim()[1])
axes[0].legend(loc="upper left", ncols=2)
axes[0].set_title("A new session: height of the nose and a forepaw")
plt.show()
