"""
One model lifts from all six cameras of a real rig
==================================================

A lifter trained for one camera knows that camera only: move the camera, or take the model to
another rig, and it must be trained again, with 3D poses seen through the new camera.  A
:class:`~sklift.lifting.CameraLifter` is trained once, from 3D poses alone, through many
*virtual* cameras (:func:`~sklift.datasets.make_virtual_views`), and then lifts the pixels of
any calibrated camera: its calibration turns the pixels into lines of sight and brings the
lifted pose back to the arena frame.

Here the model never sees the real rig in training: it is the six-camera rig of DANNCE
(origin: github.com/spoonsso/dannce, ``demo/markerless_mouse_2``, MIT), and the animal is the
bundled recording of a real, freely moving mouse (origin: github.com/talmolab/stac-mjx,
BSD-3-Clause), put in that arena.  The model trains on the recording's first 80 % and is
tested on the last 20 %, so it is judged on poses it did not train near.  The settings are
small, to run in about a minute; ``benchmarks/bench_cameras.py`` measures the full model.
"""

# %%
# The real rig, and the mouse in its arena
# ----------------------------------------
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from sklift.datasets import load_dannce_rig, load_mouse3d, make_virtual_views
from sklift.lifting import CameraLifter
from sklift.nn import LinearLifter

rig = load_dannce_rig()
mouse = load_mouse3d()
keypoints = ["Nose", "Ear_L", "Ear_R", "Head", "Trunk", "Forepaw_L", "Forepaw_R", "Tail_0"]
poses = mouse.poses[:, [mouse.keypoints.index(k) for k in keypoints]].copy()
# Both are in mm with the floor at z = 0: move the mouse to the middle of the rig's arena.
arena = np.nanmean(rig.labels3d, axis=(0, 1))
poses[..., :2] += arena[:2] - poses[..., :2].mean(axis=(0, 1))
cut = int(0.8 * len(poses))
train, test = poses[:cut], poses[cut:]
print(rig.cameras[0], len(train), len(test))

# %%
# Train on virtual cameras only
# -----------------------------
# Eight cameras at random azimuths and elevations (from under the floor to above the arena)
# and at the real rig's range of distances, with 1 px of detection noise.  Their positions are
# *not* the real cameras': the model must generalise to those.
views = make_virtual_views(train, n_views=8, cameras=rig.cameras, noise=1.0, random_state=0)
lifter = LinearLifter(
    hidden_size=128, n_blocks=1, max_epochs=4, batch_size=256, num_threads=1, random_state=0
)
model = CameraLifter(lifter, keypoints=keypoints, random_state=0)
model.fit(views.X, views.y, camera=views.cameras, camera_index=views.camera_index)

# %%
# Lift the held-out frames from each real camera
# ----------------------------------------------
# Each real camera sees the test frames (with its lens distortion, plus 1 px of noise); the
# one model lifts each camera's pixels with that camera's calibration.  The error is the mean
# distance of the lifted keypoints to the truth, in mm, in the arena frame (the depth along
# a line of sight is the hard part: ``height_prior``, on by default, moves each lifted pose
# along its lines of sight to where the paws and the tail base sit at their usual heights),
# beside the error of the pose relative to its centroid.
rng = np.random.default_rng(0)
rows = []
lifted = {}
for cam in rig.cameras:
    pixels = cam.project(test) + rng.normal(scale=1.0, size=test.shape[:2] + (2,))
    P = model.predict(pixels.reshape(len(test), -1), camera=cam).reshape(test.shape)
    lifted[cam.name] = P
    error = np.linalg.norm(P - test, axis=-1).mean()
    centred = (P - P.mean(axis=1, keepdims=True)) - (test - test.mean(axis=1, keepdims=True))
    rows.append(
        {
            "camera": cam.name,
            "elevation (deg)": np.degrees(np.arcsin((cam.center - arena)[2] /
                                                    np.linalg.norm(cam.center - arena))),
            "error (mm)": error,
            "pose error (mm)": np.linalg.norm(centred, axis=-1).mean(),
        }
    )  # fmt: skip
table = pd.DataFrame(rows).set_index("camera")
print(table.round(1).to_markdown())

# %%
# The lifted nose height over time, from two cameras
# --------------------------------------------------
t = np.arange(len(test))
fig, ax = plt.subplots(figsize=(7, 3))
ax.plot(t, test[:, 0, 2], color="k", lw=1.5, label="truth")
for name in ("Camera1", "Camera6"):
    ax.plot(t, lifted[name][:, 0, 2], lw=1, label=f"lifted from {name}")
ax.set_xlabel("held-out frame")
ax.set_ylabel("nose height (mm)")
ax.legend(loc="upper right", fontsize=8)
fig.tight_layout()
plt.show()
