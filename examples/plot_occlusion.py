"""
Lifting with occluded keypoints: the error against the fraction missing
=======================================================================

Real detections miss keypoints: a paw under the body for half a second, a nose behind a
wall's reflection.  :class:`~sklift.lifting.ViewLifter` takes NaN for a missing 2D keypoint,
with two treatments (its ``missing`` parameter): ``"fill"`` fills each gap over time before
lifting (the paper's pipeline), ``"mask"`` also tells the lifter what it did not see (a
visibility channel) and trains on extra copies with keypoints hidden at random.

Here a fraction of the bottom view's keypoints of the bundled real mouse (origin:
github.com/talmolab/stac-mjx, BSD-3-Clause) is hidden, in runs of 25 frames, and each model
is tested on the last fifth of the recording, a stretch it did not train near.  Small
settings, to run in about a minute; ``benchmarks/bench_occlusion.py`` measures the full
models on two blocked splits (``benchmarks/results/occlusion.json``).
"""

# %%
# The bottom view of the real mouse, and runs of hidden keypoints
# ---------------------------------------------------------------
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from sklift.datasets import load_mouse3d
from sklift.lifting import ViewLifter, view_coordinates
from sklift.nn import LinearLifter

mouse = load_mouse3d(return_X=True, as_frame=True)
keypoints = ["Nose", "Ear_L", "Ear_R", "Forepaw_L", "Forepaw_R", "MTP_L", "MTP_R", "Tail_0"]
Y3d = mouse.X[[f"{k}_{c}" for k in keypoints for c in "xyz"]]
X2d = view_coordinates(Y3d, "xy")  # the bottom view: floor x, y in mm
cut = int(0.8 * len(X2d))


def hide_runs(X, fraction, length=25, seed=0):
    """X with runs of ``length`` frames of each keypoint set to NaN, ``fraction`` in all."""
    rng = np.random.default_rng(seed)
    V = X.to_numpy().reshape(len(X), -1, 2).copy()
    p = 1.0 - (1.0 - fraction) ** (1.0 / length)  # a run starts here with probability p
    starts = rng.random(V.shape[:2]) < p
    count = np.cumsum(starts, axis=0)
    before = np.vstack([np.zeros((length, V.shape[1]), int), count[:-length]])
    V[(count - before) > 0] = np.nan
    return pd.DataFrame(V.reshape(len(X), -1), index=X.index, columns=X.columns)


# %%
# Train and test each treatment at each fraction
# ----------------------------------------------
# A small frame-wise network on one thread keeps the example fast; the benchmark uses the
# temporal one.
def lifter():
    return LinearLifter(hidden_size=64, n_blocks=1, max_epochs=5, num_threads=1, random_state=0)


settings = {
    "fill": dict(missing="fill"),
    "mask": dict(missing="mask", keypoint_dropout=0.2, occlusion_length=25),
}
rows = []
for fraction in (0.0, 0.25, 0.5):
    X = X2d if fraction == 0 else hide_runs(X2d, fraction)
    for name, params in settings.items():
        model = ViewLifter("xy", lifter(), random_state=0, **params)
        model.fit(X[:cut], Y3d[:cut])
        error = -model.score(X[cut:], Y3d[cut:])
        rows.append({"missing": f"{fraction:.0%}", "treatment": name, "test error (mm)": error})
table = pd.DataFrame(rows).pivot(index="missing", columns="treatment", values="test error (mm)")
print(table.round(2).to_markdown())

# %%
# The error grows with the fraction hidden
# ----------------------------------------
fig, ax = plt.subplots(figsize=(5, 3))
table.plot(ax=ax, marker="o")
ax.set_xlabel("keypoints hidden, in runs of 25 frames")
ax.set_ylabel("test MPJPE (mm)")
fig.tight_layout()
plt.show()
