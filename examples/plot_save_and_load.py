"""
Train once, save safely, lift new sessions from the bottom camera alone
=======================================================================

The paper's use case: a five-camera rig gives triangulated 3D poses to train a lift-pose model;
later experiments film with the bottom camera only, and the model restores the height of every
keypoint.  This example trains a :class:`~sklift.lifting.ViewLifter` on the bottom camera's
pixels, saves it with :func:`sklift.utils.save_model` (the model holds the bottom camera's
calibration) in a file that loading cannot run code from, and then runs the analysis script a
lab would run on a new session: load the file, read a DeepLabCut file of the bottom camera,
lift, and get 3D poses in the arena.

Both sessions are simulated (:func:`sklift.datasets.simulate_session`), so the true 3D poses of
the new session are known.
"""

# %%
# Training: triangulate a five-camera session
# -------------------------------------------
# The rig is calibrated on a cylinder recording, then a 3000-frame session (a minute at 50 Hz)
# is triangulated.  The bottom camera's centre, measured once with a ruler, turns on the
# parallax correction: a keypoint above the floor is seen away from the point below it.
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from sklift.datasets import simulate_calibration_session, simulate_session
from sklift.lifting import make_view_lifter
from sklift.triangulation import OrthogonalTriangulator
from sklift.utils import make_feature_names, save_model

calib = simulate_calibration_session(random_state=0)
tri = OrthogonalTriangulator.from_calibration(
    calib, parallax_correction=True, bottom_camera=calib.rig["bottom"].center
)
train_session = simulate_session(n_frames=3000, random_state=1)
keypoints = train_session.keypoints
Y3d = pd.DataFrame(
    tri.fit_transform(train_session.detections),
    columns=make_feature_names(keypoints, ("x", "y", "z")),
)
Y3d.index.name = "frame"
print(Y3d.shape, keypoints)


# %%
# The model's input: the bottom camera's pixels
# ---------------------------------------------
# The lifter learns from what the bottom camera alone will give later: the pixels ``x, y`` of
# each keypoint, with unreliable detections (likelihood below 0.6) as gaps, which the
# :class:`~sklift.lifting.ViewLifter` fills over time.  The same function prepares the new
# sessions in the analysis script.
def bottom_pixels(detections, keypoints, threshold=0.6):
    """The bottom camera's pixels as a DataFrame ``{k}_x, {k}_y``; unreliable ones NaN."""
    columns = {}
    for k in keypoints:
        reliable = detections[(k, "likelihood")] >= threshold
        for c in ("x", "y"):
            columns[f"{k}_{c}"] = detections[(k, c)].where(reliable)
    return pd.DataFrame(columns, index=detections.index)


X2d = bottom_pixels(train_session.detections["bottom"], keypoints)
print(f"{X2d.isna().to_numpy().mean():.1%} of the bottom camera's detections are gaps")

# %%
# Train the lifter and save it
# ----------------------------
# :func:`~sklift.lifting.make_view_lifter` makes a :class:`~sklift.lifting.ViewLifter` around
# a :class:`~sklift.nn.TemporalConvLifter` (small here, to train in seconds).  With
# ``camera=tri`` it reads the bottom camera's pixels: it maps them to the floor with the
# triangulator's floor map and puts each lifted keypoint back on its line of sight.  So the
# one fitted estimator is everything the analysis needs, and one file holds it.
#
# :func:`~sklift.utils.save_model` writes a ``.skops`` file: a zip of a JSON description and
# numpy arrays, the network's weights included, and the versions of sklift, scikit-learn and
# torch that wrote it.  It is written whole or not at all.
model = make_view_lifter(
    "xy",
    "temporal",
    camera=tri,
    preset="small",
    window=27,
    channels=64,
    max_epochs=15,
    batch_size=256,
    random_state=0,
)
model.fit(X2d, Y3d)

folder = Path(tempfile.mkdtemp())
path = save_model(model, folder / "bottom_lifter.skops")
size = Path(path).stat().st_size
print(f"saved {Path(path).name}: {size / 1e6:.2f} MB, {model.lifter_.n_params_} weights")

# %%
# The file holds one fitted :class:`~sklift.lifting.ViewLifter`, the format that the command
# line's ``sklift fit`` writes and ``sklift lift`` reads.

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
# Everything below needs only the two files: the saved model and the DeepLabCut output.
# :func:`~sklift.utils.load_model` checks every type the file names before it builds
# anything, and builds only scikit-learn's and sklift's classes: a model file from a
# colleague cannot run code on this machine.  The model fills the gaps over time, aligns each
# frame from the 2D keypoints, lifts the heights and returns 3D poses in the arena, in mm.  A
# model trained on a GPU loads here too, on the CPU.
from sklift.io import read_dlc
from sklift.utils import load_model

model = load_model(folder / "bottom_lifter.skops")
keypoints = model.keypoints_

bottom = read_dlc(folder / "session7_bottom.h5")  # columns (keypoint, coord)
X_new = bottom_pixels(bottom, keypoints)
model.set_output(transform="pandas")
poses3d = model.predict(X_new)  # nose_x, nose_y, nose_z, ... in mm
print(poses3d.shape)
print(poses3d.iloc[:3, :6].round(1))

# %%
# A pickle is refused
# -------------------
# ``joblib.dump`` still saves any sklift model, and ``joblib.load`` loads it, but **loading a
# pickle runs code**: whatever its author put in it runs the moment it is loaded.  Use joblib
# only for files you (or your lab) wrote.  :func:`~sklift.utils.load_model` tells a pickle
# from its first bytes, whatever its name, and refuses it without reading it.
import joblib

joblib.dump(model, folder / "bottom_lifter.joblib")
try:
    load_model(folder / "bottom_lifter.joblib")
except ValueError as error:
    print(error)

# %%
# How good are the lifted poses?
# ------------------------------
# The simulation knows the truth.  The lifted 3D poses are compared with the true poses, and
# the lifted height with a model that knows no pose (each keypoint at its mean training
# height).  The lifted height follows the rear (at about 12 s) and the forepaw's strokes
# while the mouse grooms (1.5 to 5.5 s), but puts the head up to 15 mm too high during the
# grooming, and it jitters with the pixel noise: the network is small and saw one minute of
# behaviour.
truth = new_session.poses
lifted = poses3d.to_numpy().reshape(truth.shape)
z_columns = [f"{k}_z" for k in keypoints]
mean_height = Y3d[z_columns].mean().to_numpy()
error = np.linalg.norm(lifted - truth, axis=-1)
print(f"3D error, lifted:              {np.nanmean(error):.2f} mm")
print(f"height error, lifted:          {np.nanmean(np.abs(lifted - truth)[..., 2]):.2f} mm")
print(f"height error, mean baseline:   {np.nanmean(np.abs(mean_height - truth[..., 2])):.2f} mm")

t = np.arange(len(lifted)) / new_session.fps
fig, axes = plt.subplots(2, 1, figsize=(7, 5), sharex=True, layout="constrained")
for ax, name in zip(axes, ["nose", "forepaw_left"], strict=True):
    k = keypoints.index(name)
    ax.plot(t, truth[:, k, 2], label="true", color="k", lw=1)
    ax.plot(t, lifted[:, k, 2], label="lifted from the bottom camera", color="C1", lw=1)
    ax.set_ylabel(f"{name} z (mm)")
axes[-1].set_xlabel("time (s)")
axes[0].set_ylim(top=1.35 * axes[0].get_ylim()[1])
axes[0].legend(loc="upper left", ncols=2)
axes[0].set_title("A new session: height of the nose and a forepaw")
plt.show()
