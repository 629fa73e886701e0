"""
Quickstart: lift the height of a real mouse from its bottom view
================================================================

A lift-pose model infers the coordinate a single camera cannot see.  Here a bottom camera sees
``x, y`` of every keypoint, and a temporal convolution model (Pavllo et al. 2019), trained on
3D poses, infers the height ``z``, as in the first scenario of Sarkar et al. (2021).

The 3D poses are the bundled recording of a real, freely moving mouse: 3600 frames of 34
keypoints in mm (origin: github.com/talmolab/stac-mjx,
``tests/data/test_mouse_mocap_3600_frames.h5``, BSD-3-Clause).
"""

# %%
# Load the poses and make the lifting data
# ----------------------------------------
# :func:`~sklift.model_selection.make_lifting_data` aligns each frame egocentrically (the body
# centre at ``x = y = 0``, the tail base -> nose vector along ``+x``; the model then learns the
# shape of the body, not where the mouse is in the arena) and splits it into the bottom view's
# coordinates ``X2d`` and the height ``depth`` that the model must infer.  It is
# :class:`~sklift.preprocessing.EgocentricAligner` followed by
# :func:`~sklift.preprocessing.split_view`.
import matplotlib.pyplot as plt
import numpy as np
from sklearn.compose import TransformedTargetRegressor
from sklearn.pipeline import make_pipeline

from sklift.datasets import load_mouse3d
from sklift.metrics import mpjpe
from sklift.model_selection import make_lifting_data
from sklift.nn import TemporalConvLifter
from sklift.plotting import plot_pose_comparison, plot_trajectories
from sklift.preprocessing import PoseScaler, merge_view

mouse = load_mouse3d()
X2d, depth = make_lifting_data(mouse.poses, mouse.keypoints, scenario="xy")
print(X2d.shape, depth.shape)
print(list(X2d.columns[:4]), list(depth.columns[:2]))

# %%
# Train on the first 80 % of the recording, test on the rest
# ----------------------------------------------------------
# The recording is one continuous sequence; holding out its last fifth keeps train and test
# frames apart in time (see the user guide on evaluation for repeated, chunked splits).
# The model is a scikit-learn Pipeline: inputs are z-scored, the target is z-scored by the
# ``TransformedTargetRegressor``, so predictions come back in mm
# (:func:`~sklift.model_selection.make_lifter` builds the same pipeline from presets).  The
# network is small and trained briefly, to run in well under a minute on a laptop CPU; the
# paper's settings are ``TemporalConvLifter(window=135)`` with 1024 channels and 150 epochs,
# on a GPU.
n_train = int(0.8 * len(X2d))
X_train, X_test = X2d[:n_train], X2d[n_train:]
y_train, y_test = depth[:n_train], depth[n_train:]

model = TransformedTargetRegressor(
    regressor=make_pipeline(
        PoseScaler(),
        TemporalConvLifter(window=27, channels=128, max_epochs=20, batch_size=256, random_state=0),
    ),
    transformer=PoseScaler(n_dims=1),
)
model.fit(X_train, y_train)
z_pred = model.predict(X_test)

# A baseline that knows no pose: every keypoint at its mean training height.
z_mean = np.tile(y_train.mean().to_numpy(), (len(y_test), 1))
print(f"test MPJPE of the height: {mpjpe(y_test, z_pred, n_dims=1):.2f} mm")
print(f"mean-height baseline:     {mpjpe(y_test, z_mean, n_dims=1):.2f} mm")

# %%
# A lifted pose beside the truth
# ------------------------------
# ``merge_view`` puts the bottom view and the lifted height back together into a 3D pose.  The
# frame shown is the test frame where the nose is highest (the mouse rears), where the height
# matters most.
lifted = merge_view(X_test, z_pred, "xy")
truth = merge_view(X_test, y_test, "xy")
frame = int(np.argmax(y_test["Nose_z"].to_numpy()))

fig = plt.figure(figsize=(6.5, 5))
ax = fig.add_subplot(projection="3d")
plot_pose_comparison(truth.to_numpy()[frame], lifted.to_numpy()[frame], mouse.keypoints, ax=ax)
ax.set_title(f"Test frame {n_train + frame}: true and lifted pose (mm)")
ax.view_init(elev=15, azim=-70)

# %%
# The height over time
# --------------------
# The nose and the left forepaw over the first 400 test frames.  The lifted height follows the
# rears of the head and keeps the paw on the floor; this small, briefly trained model misses
# part of the height of some rears.
columns = ["Nose_z", "Forepaw_L_z"]
fig, ax = plt.subplots(figsize=(7, 3.5), layout="constrained")
plot_trajectories(
    {"true": y_test.iloc[:400][columns], "lifted": lifted.iloc[:400][columns]}, coords="z", ax=ax
)
ax.set_xlabel("test frame")
plt.show()
