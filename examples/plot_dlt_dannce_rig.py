"""
Multi-camera DLT triangulation on a real six-camera rig
=======================================================

Where every camera sees the animal from its own angle and all are calibrated together (with a
checkerboard or a ChArUco board, :func:`sklift.cameras.calibrate_cameras`, or by anipose), a
point seen by two or more cameras is triangulated by the direct linear transform:
:class:`~sklift.triangulation.DLTTriangulator` weights each view by its detection likelihood,
solves every frame and keypoint at once, and by default refines the points on the reprojection
error with a robust (Huber) loss and leaves out a view that stays far from the point (a
confident wrong detection).

The rig is real: the six calibrated cameras of DANNCE's demo, with 91 hand-labelled frames of
22 keypoints (:func:`sklift.datasets.load_dannce_rig`; origin: github.com/spoonsso/dannce,
``demo/markerless_mouse_2/label3d_dannce.mat``, MIT licence).  Its 2D labels are the exact
projections of its 3D labels, so detector noise, lost views and outliers added to them test the
triangulation against a known truth.
"""

# %%
# The rig
# -------
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from sklift.datasets import load_dannce_rig
from sklift.io import read_anipose_calibration, write_anipose_calibration
from sklift.plotting import plot_rig
from sklift.triangulation import DLTTriangulator
from sklift.utils import multiview_to_frame

rig = load_dannce_rig()
for camera in rig.cameras:
    print(camera)
print(rig.labels3d.shape, rig.keypoints[:6])

fig = plt.figure(figsize=(6.5, 5.5))
ax = fig.add_subplot(projection="3d")
plot_rig(rig.cameras, ax=ax, pose=rig.labels3d[0], keypoints=rig.keypoints)
ax.set_title("DANNCE's six cameras and a labelled pose (frame 0)")

# %%
# An anipose calibration file
# ---------------------------
# anipose writes its calibration as a TOML file; :func:`~sklift.io.write_anipose_calibration`
# writes one and :func:`~sklift.io.read_anipose_calibration` reads it back.  A triangulator
# also takes the path directly: ``DLTTriangulator("calibration.toml")``.
folder = Path(tempfile.mkdtemp())
write_anipose_calibration(rig.cameras, folder / "calibration.toml")
cameras = read_anipose_calibration(folder / "calibration.toml")
# The file stores the rotations as Rodrigues vectors, so they come back to rounding error.
shift = max(
    np.nanmax(np.abs(a.project(rig.labels3d) - b.project(rig.labels3d)))
    for a, b in zip(rig.cameras, cameras, strict=True)
)
print([c.name for c in cameras], f"largest change of a projection: {shift:.1e} px")

# %%
# The labels triangulate back exactly
# -----------------------------------
# The detections are a multi-view DataFrame with columns ``(camera, keypoint, coord)``, as
# :func:`~sklift.io.read_dlc` gives for one DeepLabCut file per camera.  Triangulating the exact
# 2D labels recovers the 3D labels to rounding error: the calibration and the camera model
# (distortion and skew included) agree.
tri = DLTTriangulator(folder / "calibration.toml").fit(rig.detections)
exact = tri.triangulate(rig.detections)
print(f"largest error: {np.nanmax(np.abs(exact.points - rig.labels3d)):.1e} mm")

# %%
# Detector noise, lost views and outliers
# ---------------------------------------
# A 2D detector is not exact.  Each frame is filmed 20 times with Gaussian noise of 2 px per
# coordinate; a quarter of the views lose the keypoint (likelihood below 0.3, behind the body
# or another camera's blind spot), and 3 % are confident outliers, 20 to 60 px off with a
# likelihood of 0.99 (a left paw taken for the right one).
rng = np.random.default_rng(0)
n_repeats = 20
truth = np.tile(rig.labels3d, (n_repeats, 1, 1))


def detect(noise_px, lost=0.25, outliers=0.03):
    pixels = np.tile(rig.labels2d, (n_repeats, 1, 1, 1))
    pixels = pixels + rng.normal(0.0, noise_px, pixels.shape)
    likelihood = rng.uniform(0.9, 1.0, pixels.shape[:-1])
    gone = rng.random(likelihood.shape) < lost
    likelihood[gone] = rng.uniform(0.0, 0.3, gone.sum())
    wrong = rng.random(likelihood.shape) < outliers
    angle = rng.uniform(-np.pi, np.pi, wrong.sum())
    jump = rng.uniform(20.0, 60.0, wrong.sum())
    pixels[wrong] += jump[:, None] * np.stack([np.cos(angle), np.sin(angle)], axis=1)
    likelihood[wrong] = 0.99
    likelihood[~np.isfinite(pixels).all(axis=-1)] = 0.0
    values = np.concatenate([pixels, likelihood[..., None]], axis=-1)
    return multiview_to_frame(values, rig.camera_names, rig.keypoints)


detections = detect(2.0)
# The plain DLT: no refinement, no outlier rejection (the fastest option).
plain_dlt = DLTTriangulator(rig.cameras, refine=False, outlier_threshold=None)
plain = plain_dlt.fit(detections).triangulate(detections)
# The default: robust refinement, and views further than 15 px from the point left out.
robust = DLTTriangulator(rig.cameras)
refined = robust.fit(detections).triangulate(detections)


def summary(points):
    error = np.linalg.norm(points - truth, axis=-1)
    return pd.Series(
        {
            "mean (mm)": np.nanmean(error),
            "median (mm)": np.nanmedian(error),
            "95th percentile (mm)": np.nanpercentile(error, 95),
            "not triangulated": np.isnan(points[np.isfinite(truth)]).mean(),
        }
    )


print(
    pd.DataFrame(
        {"plain DLT": summary(plain.points), "default (robust)": summary(refined.points)}
    ).round(3)
)

# %%
# The report of ``triangulate`` gives, per point, the number of cameras used and the
# reprojection error, and per view whether it was used (``views_used``) or left out as an
# outlier (``views_rejected``).  Points that fewer than two cameras see reliably are not
# triangulated (NaN): most of them are the keypoints that were never labelled.
used = pd.Series(refined.n_cameras.ravel()).value_counts().sort_index()
print(used.rename_axis("cameras used").rename("points"))
print(
    f"mean reprojection error: plain {np.nanmean(plain.reprojection_error):.2f} px, "
    f"default {np.nanmean(refined.reprojection_error):.2f} px over the views it used; "
    f"{refined.views_rejected.sum()} views rejected"
)

# %%
# Error against detector noise
# ----------------------------
# The 3D error as the pixel noise grows.  The default leaves the outliers out (and
# down-weights what is left of them), which the plain DLT averages into the point; its mean
# error is lower up to 4 px of noise, most of all when the noise is small and the outliers
# dominate.  Its ``f_scale`` (3 px) and ``outlier_threshold`` (15 px) suit a detector that errs
# by a few px: at 8 px per coordinate they cut into the good views, and the default falls
# behind the plain DLT.  Scaled to the noise (``f_scale`` 1.5 and ``outlier_threshold`` 5 times
# the error per coordinate) the robust triangulation stays ahead at every level.
levels = [0.5, 1.0, 2.0, 4.0, 8.0]
rows = []
for noise in levels:
    det = detect(noise)
    scaled = DLTTriangulator(rig.cameras, f_scale=1.5 * noise, outlier_threshold=5 * noise)
    for name, tri_ in [
        ("plain DLT", plain_dlt),
        ("default (robust)", robust),
        ("robust, scaled to the noise", scaled),
    ]:
        points = tri_.fit(det).transform(det).reshape(truth.shape)
        rows.append({"noise (px)": noise, "method": name, **summary(points)})
sweep = pd.DataFrame(rows)
print(sweep.pivot(index="noise (px)", columns="method", values="mean (mm)").round(3))

fig, ax = plt.subplots(figsize=(6.5, 4), layout="constrained")
for name, part in sweep.groupby("method", sort=False):
    ax.plot(part["noise (px)"], part["mean (mm)"], "o-", label=f"{name}, mean")
    ax.plot(
        part["noise (px)"],
        part["median (mm)"],
        "o--",
        color=ax.lines[-1].get_color(),
        label=f"{name}, median",
    )
ax.set_xscale("log", base=2)
ax.set_xticks(levels, [str(v) for v in levels])
ax.set_xlabel("detector noise per coordinate (px)")
ax.set_ylabel("3D error (mm)")
ax.set_title("Six real cameras, 3 % outliers, a quarter of the views lost")
ax.legend()
plt.show()
