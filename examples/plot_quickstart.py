"""
Quickstart: lift a real mouse from its bottom view to 3D
========================================================

A bottom camera under a glass floor sees where every keypoint is on the floor, ``x, y``, but
not how high it is.  :class:`~sklift.lifting.ViewLifter` learns, from 3D poses of the same
frames (triangulated from several cameras), to infer that height, and then turns the bottom
view alone into 3D poses in the arena: ``fit(X2d, Y3d)``, then ``predict(X2d)``.  This is the
first scenario of Sarkar et al. (2021), with a temporal convolution model (Pavllo et al. 2019).

The 3D poses are the bundled recording of a real, freely moving mouse: 3600 frames of 34
keypoints in mm (origin: github.com/talmolab/stac-mjx,
``tests/data/test_mouse_mocap_3600_frames.h5``, BSD-3-Clause).
"""

# %%
# The data: 3D poses and the bottom view
# --------------------------------------
# ``load_mouse3d(return_X=True, as_frame=True)`` gives the poses as a DataFrame with columns
# ``Nose_x, Nose_y, Nose_z, ...`` and an integer ``frame`` index: the index tells the lifter
# which rows follow each other in time.  Eight keypoints are kept, among them the nose and
# the tail base (``Tail_0``), which give the body's heading.
# :func:`~sklift.lifting.view_coordinates` makes the bottom view's input from the 3D poses:
# the floor position ``x, y`` (mm) of every keypoint.
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from sklift.datasets import load_mouse3d
from sklift.lifting import make_view_lifter, view_coordinates
from sklift.metrics import mpjpe
from sklift.plotting import plot_pose_comparison, plot_trajectories

mouse = load_mouse3d(return_X=True, as_frame=True)
keypoints = ["Nose", "Ear_L", "Ear_R", "Forepaw_L", "Forepaw_R", "MTP_L", "MTP_R", "Tail_0"]
Y3d = mouse.X[[f"{k}_{c}" for k in keypoints for c in "xyz"]]
X2d = view_coordinates(Y3d, "xy")
print(X2d.shape, Y3d.shape)
print(list(X2d.columns[:4]))

# %%
# Train on the first 80 % of the recording, lift the rest
# -------------------------------------------------------
# The recording is one continuous sequence.  The model trains on its first 80 %, less a gap
# of one temporal window before the held-out last fifth, so that no training window overlaps
# a test frame (see the user guide on evaluation for repeated, blocked splits).
#
# Inside, the :class:`~sklift.lifting.ViewLifter` fills missing keypoints over time, aligns
# each frame from the 2D keypoints alone (the tail base -> nose heading along ``+x``: the
# model learns the shape of the body, not where the mouse is), z-scores the inputs and the
# heights, lifts the heights with a :class:`~sklift.nn.TemporalConvLifter` and undoes every
# step: ``predict`` returns 3D poses in mm, in the arena.
#
# The network is small and trained briefly, to run in well under a minute on a laptop CPU;
# the paper's settings (``make_view_lifter("xy", "temporal", preset="paper")``: a window of
# 135 frames, 1024 channels, 150 epochs) are a GPU job.
window = 27
n_test = len(X2d) // 5
train = slice(0, len(X2d) - n_test - window)
test = slice(len(X2d) - n_test, len(X2d))

model = make_view_lifter(
    "xy", "temporal", window=window, channels=128, max_epochs=10, batch_size=128, random_state=0
)
model.set_output(transform="pandas")  # predict returns a DataFrame: Nose_x, Nose_y, Nose_z, ...
model.fit(X2d.iloc[train], Y3d.iloc[train])
Y_test = Y3d.iloc[test]
lifted = model.predict(X2d.iloc[test])  # 720 frames, x, y, z of every keypoint in mm

# A baseline that knows no pose: every keypoint at its mean training height.
mean_pose = Y_test.copy()
z_columns = [f"{k}_z" for k in keypoints]
mean_pose[z_columns] = Y3d.iloc[train][z_columns].mean().to_numpy()
print(f"test MPJPE, lifted:         {mpjpe(Y_test, lifted):.2f} mm")
print(f"test MPJPE, mean pose:      {mpjpe(Y_test, mean_pose):.2f} mm")
print(f"score (negative MPJPE, mm): {model.score(X2d.iloc[test], Y_test):.2f}")

# %%
# Each keypoint beside the baseline, and how sure the model is
# -------------------------------------------------------------
# ``predict(X2d, return_std=True)`` also gives the standard deviation of every lifted
# coordinate (mm): ``fit`` held out the last fifth of its frames, measured the errors there,
# and calibrated the std so that 90 % of them fall within 1.645 std; frames whose 2D pose is
# unlike the training poses get a larger std.  On frames recorded later, the fraction within
# the interval says whether that holds.
lifted, std = model.predict(X2d.iloc[test], return_std=True)
error = (lifted[z_columns] - Y_test[z_columns]).abs()
table = pd.DataFrame(
    {
        "lifted (mm)": error.mean().to_numpy(),
        "mean pose (mm)": (mean_pose[z_columns] - Y_test[z_columns]).abs().mean().to_numpy(),
        "within 90 % interval": (error <= 1.645 * std[z_columns]).mean().to_numpy(),
    },
    index=keypoints,
)
table["better than the baseline"] = table["lifted (mm)"] < 0.8 * table["mean pose (mm)"]
print(table.round(2).to_markdown())
worse = table.index[~table["better than the baseline"]].tolist()
print(f"not clearly better than the mean pose (above 0.8 x its error): {worse or 'none'}")

# %%
# The bottom view gives ``x, y`` exactly here, so the 3D error is the error of the lifted
# height.  The mean pose is a strong baseline on this held-out stretch, which the model did
# not train near: the paws and the tail base stay close to the floor.  The lift pays off
# where the height changes, above all at the nose when the mouse rears; a model this small,
# trained for seconds on under a minute of behaviour, gains little on the ears.  The paper's
# shuffled chunks would give a much smaller test error (see the user guide on evaluation).  ``score`` is the negative MPJPE in mm (greater is better), so a
# :class:`~sklearn.model_selection.GridSearchCV` over ``lifter__window`` ranks the windows by
# their error (see :ref:`sphx_glr_auto_examples_plot_window_search.py`).
#
# The lower-level pieces the paper's experiments are made of,
# :func:`~sklift.lifting.make_lifting_data` (aligned depth targets) and
# :func:`~sklift.lifting.make_lifter` (the z-scored lifter alone), remain for research.

# %%
# A lifted pose beside the truth
# ------------------------------
# The frame shown is the test frame where the nose is highest (the mouse rears), where the
# height matters most.
frame = int(np.argmax(Y_test["Nose_z"].to_numpy()))

fig = plt.figure(figsize=(6.5, 5))
ax = fig.add_subplot(projection="3d")
plot_pose_comparison(Y_test.to_numpy()[frame], lifted.to_numpy()[frame], keypoints, ax=ax)
ax.set_title(f"Test frame {Y_test.index[frame]}: true and lifted pose (mm)")
ax.view_init(elev=15, azim=-70)

# %%
# The height over time
# --------------------
# The nose and the left forepaw over the first 400 test frames.  The lifted height follows
# the rears of the head and mostly keeps the paw on the floor; this small, briefly trained
# model misses part of the height of some rears (the last one by about half) and then lifts
# the paw off the floor.
columns = ["Nose_z", "Forepaw_L_z"]
fig, ax = plt.subplots(figsize=(7, 3.5), layout="constrained")
plot_trajectories(
    {"true": Y_test.iloc[:400][columns], "lifted": lifted.iloc[:400][columns]}, coords="z", ax=ax
)
ax.set_xlabel("test frame")
plt.show()
