"""
Four viewing scenarios, two models: the paper's table
=====================================================

Which coordinate can a lift-pose model infer best, and which model does it better?  Sarkar et
al. (2021, Table 1) lift four camera views of a mouse with a frame-wise residual MLP
(:class:`~sklift.nn.LinearLifter`) and a temporal convolution model
(:class:`~sklift.nn.TemporalConvLifter`):

- ``(x, y) -> z``: a bottom camera, infer the height;
- ``(x, z) -> y``: a side camera along the body, infer the lateral depth;
- ``(x, z) -> y`` after a 45 degree rotation about ``x``: a diagonal, top-down camera;
- ``(z, y) -> x``: a camera looking along the body.

:func:`~sklift.model_selection.evaluate_scenarios` runs that protocol: egocentric alignment,
z-scored inputs and targets, repeated shuffled 80/20 splits in chunks of the temporal window
for the temporal model and in single frames for the linear one, MPJPE in z-units.  Here it runs
on the bundled real mouse (origin: github.com/talmolab/stac-mjx,
``tests/data/test_mouse_mocap_3600_frames.h5``, BSD-3-Clause) with eight of its keypoints, as
the paper tracks eight body parts, and with small networks trained briefly, so that the whole
table takes well under a minute on a laptop; the numbers are not the paper's.
"""

# %%
# The table
# ---------
# The ``"small"`` preset with wider, longer-trained networks: 64 channels at window 27 for
# the temporal model, 128 units for the linear one, 10 epochs, two splits (the paper: 1024
# channels at window 135, 150 epochs, ten splits; ``preset="paper"`` on a GPU).
import matplotlib.pyplot as plt
import pandas as pd

from sklift.datasets import load_mouse3d
from sklift.model_selection import PAPER_TABLE, evaluate_scenarios
from sklift.plotting import plot_evaluation

mouse = load_mouse3d()
keypoints = ["Nose", "Ear_L", "Ear_R", "Forepaw_L", "Forepaw_R", "MTP_L", "MTP_R", "Tail_0"]
lifter_params = {
    "temporal": {"window": 27, "channels": 64, "max_epochs": 10, "batch_size": 256},
    "linear": {"hidden_size": 128, "max_epochs": 10, "batch_size": 256},
}
result = evaluate_scenarios(
    mouse.poses,
    mouse.keypoints,
    select=keypoints,
    preset="small",
    n_splits=2,
    lifter_params=lifter_params,
    random_state=0,
    n_jobs=2,
)
print(result.table())

# %%
# "Train" is the last epoch's training loss, with dropout and batch normalisation in training
# mode, as the paper reports it; it is therefore often above the test error.  With these small
# networks the diagonal view ``(x,z)->y 45deg`` is the easiest for the temporal model, as in
# the paper; that the linear model looks as good or better in some views is an effect of its
# per-frame shuffle (see below).  The paper's numbers, for comparison:
print(PAPER_TABLE)

# %%
# The same table in mm, with the train rows predicted as the test rows are (evaluation mode):
print(result.table("mm", train="eval"))

# %%
# A per-frame shuffle flatters the linear model
# ---------------------------------------------
# The paper shuffles single frames for the linear model.  Each of its test frames then lies
# between train frames one frame away, nearly the same pose, so its test error says little
# about new recordings.  Evaluated on the temporal model's chunks of 27 frames, the linear
# model's test error rises and the temporal model is ahead in every view.
linear_chunked = evaluate_scenarios(
    mouse.poses,
    mouse.keypoints,
    select=keypoints,
    models=("linear",),
    chunk_size=27,
    preset="small",
    n_splits=2,
    lifter_params=lifter_params,
    random_state=0,
    n_jobs=2,
)
test_z = pd.DataFrame(
    {
        "linear, frames": result.summary[("test_error_z", "mean")].xs("linear", level="model"),
        "linear, chunks of 27": linear_chunked.summary[("test_error_z", "mean")].xs(
            "linear", level="model"
        ),
        "temporal, chunks of 27": result.summary[("test_error_z", "mean")].xs(
            "temporal", level="model"
        ),
    }
)
print(test_z.round(3))

# %%
# A figure of the table
# ---------------------
# Test (solid) and train (hatched) errors in z-units, grouped by scenario, one colour per model
# and splitting protocol; the error bars are the standard deviation over the splits.
labels = {"xy": "(x,y)->z", "xz": "(x,z)->y", "xz45": "(x,z)->y 45°", "zy": "(z,y)->x"}


def z_units(splits):
    columns = {"test_error_z": "test_error", "train_loss_z": "train_error"}
    return splits[list(columns)].rename(columns=columns)


bars = {}
runs = [
    ("temporal, chunks of 27", result),
    ("linear, frames", result),
    ("linear, chunks of 27", linear_chunked),
]
for name, res in runs:
    model = name.split(",")[0]
    for scenario, rows in res.splits[res.splits["model"] == model].groupby("scenario", sort=False):
        bars[(labels[scenario], name)] = z_units(rows)

fig, ax = plt.subplots(figsize=(8, 4.5), layout="constrained")
plot_evaluation(bars, ax=ax, unit="z-units")
ax.set_ylim(0, 1.4 * ax.get_ylim()[1])
ax.legend(ncols=3, loc="upper center", fontsize="small")
ax.set_title("Lifting error per viewing scenario (bundled mouse, small networks)")
plt.show()
