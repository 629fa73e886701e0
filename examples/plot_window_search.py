"""
Choosing the temporal window: the paper's Fig. 6
================================================

A temporal convolution model lifts each frame from a window of its neighbours.  A longer window
gives more context (a mouse about to rear moves differently from one about to walk on), but
costs more and, past some length, brings more noise than information.  Sarkar et al. (2021,
Fig. 6) swept the window from 15 to 243 frames and found 135 frames (2.7 s at 50 Hz) best.

:func:`~sklift.model_selection.window_sweep` runs that search as a scikit-learn
:class:`~sklearn.model_selection.GridSearchCV` over the window, on chunked splits that are the
same for every window, so that no test frame sees train frames as context.  Here it runs on the
bundled real mouse (origin: github.com/talmolab/stac-mjx,
``tests/data/test_mouse_mocap_3600_frames.h5``, BSD-3-Clause; 3600 frames, so the windows are
short) with small networks.
"""

# %%
# The lifting data
# ----------------
# Eight keypoints of the real mouse, bottom view: ``(x, y) -> z``.
import matplotlib.pyplot as plt
import pandas as pd

from sklift.datasets import load_mouse3d
from sklift.model_selection import make_lifting_data, window_sweep
from sklift.plotting import plot_window_sweep

mouse = load_mouse3d()
keypoints = ["Nose", "Ear_L", "Ear_R", "Forepaw_L", "Forepaw_R", "MTP_L", "MTP_R", "Tail_0"]
X, y = make_lifting_data(mouse.poses, mouse.keypoints, scenario="xy", select=keypoints)

# %%
# The sweep
# ---------
# Windows of 1 (a frame-wise model), 3, 9, 27 and 81 frames, three splits (``cv=3``).  Every
# window is scored on the same chunks of 81 frames, the largest window: with chunks that shrank
# with the window, a short window's test frames would sit closer to train frames and look
# better than they are.  Small networks (64 channels, 10 epochs) keep it to about half a
# minute; pass ``preset="paper"`` and ``windows=(15, 27, 81, 135, 243)`` on a GPU for the
# paper's sweep.
sweep = window_sweep(
    X,
    y,
    windows=(1, 3, 9, 27, 81),
    cv=3,
    preset="small",
    channels=64,
    max_epochs=10,
    batch_size=256,
    random_state=0,
    n_jobs=2,
)
print(sweep[["test_error_z_mean", "test_error_z_std", "test_error_mean", "fit_time"]].round(3))

# %%
# Test error against the window
# -----------------------------
# Mean test MPJPE of the height over the splits, in z-units, with the standard deviation as
# error bars; the star marks the best window.  Context helps: every window longer than a
# frame beats the frame-wise model on average, and the error levels off at a few dozen frames
# on this short recording (the paper's hour of video supports longer windows).
fig, ax = plt.subplots(figsize=(6.5, 4), layout="constrained")
plot_window_sweep(
    sweep.index, sweep["test_error_z_mean"], sweep["test_error_z_std"], ax=ax, unit="z-units"
)
ax.set_title("Window sweep, (x,y)->z, bundled mouse")

# %%
# The error bars overlap because the splits test different chunks, some harder than others.
# Compare windows within a split instead: every split scores every window on the same test
# frames (``GridSearchCV``'s ``cv_results_`` keeps them).  In every split every window beats
# the frame-wise model, and windows of 9 to 81 frames are within a few hundredths of each other.
results = sweep.attrs["cv_results"]
per_split = pd.DataFrame(
    {f"split {i}": -results[f"split{i}_test_z"] for i in range(int(sweep["n_splits"].iloc[0]))},
    index=sweep.index,
)
print(per_split.round(3))
print("improvement over the frame-wise model, per split:")
print((per_split.loc[1] - per_split).round(3))
plt.show()
