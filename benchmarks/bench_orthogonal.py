"""Accuracy of the paper's orthogonal method on the simulated rig (numbers for the docs).

Run from the repository root::

    PYTHONPATH=$PWD python benchmarks/bench_orthogonal.py

Prints the floor-map error, the height-calibration residuals, the 3D error of measured and
filled points with and without the parallax correction (all frames and rearing frames), a sweep
of the bottom camera's likelihood threshold, and the error on the real mouse's poses, and writes
the same figures to ``benchmarks/results/orthogonal.json``. Each triangulation runs without
and with the parallax correction, and with it and ``outlier_threshold=5`` (mm): side views
that disagree are left out.
"""

import json
import platform
import time
from pathlib import Path

import numpy as np

from sklift.cameras import calibrate_heights, fit_floor_homography
from sklift.datasets import (
    load_mouse3d,
    make_rig,
    simulate_calibration_session,
    simulate_session,
)
from sklift.triangulation import OrthogonalTriangulator

RESULTS_PATH = Path(__file__).resolve().parent / "results" / "orthogonal.json"
RESULTS = {}


def record(section, key, e):
    """Keep the median, p95 and max of the finite errors ``e`` (mm) under RESULTS[section][key]."""
    e = np.asarray(e, dtype=float)
    e = e[np.isfinite(e)]
    RESULTS.setdefault(section, {})[key] = (
        {"n": 0}
        if e.size == 0
        else {
            "n": int(e.size),
            "median_mm": float(np.median(e)),
            "mean_mm": float(e.mean()),
            "p95_mm": float(np.percentile(e, 95)),
            "max_mm": float(e.max()),
        }
    )


def stats(e):
    e = e[np.isfinite(e)]
    if e.size == 0:
        return "n=0"
    return f"n={e.size:6d}  median {np.median(e):5.2f}  p95 {np.percentile(e, 95):5.2f}  max {e.max():6.2f} mm"


def floor_error(calib):
    rng = np.random.default_rng(1)
    r = 190 * np.sqrt(rng.uniform(size=5000))
    a = rng.uniform(-np.pi, np.pi, 5000)
    pts = np.stack([r * np.cos(a), r * np.sin(a), 0 * r], 1)
    px = calib.rig["bottom"].project(pts)
    print("Floor map (5000 noise-free floor points, marks with 0.5 px noise):")
    for cam in (None, calib.rig["bottom"]):
        floor = fit_floor_homography(calib.floor_pixels, calib.floor_points, camera=cam)
        err = np.linalg.norm(floor.transform(px) - pts[:, :2], axis=1)
        name = "undistorted first" if cam is not None else "pure homography  "
        print(f"  {name}: {stats(err)}  (rmse on the marks {floor.rmse:.2f} mm)")
        record("floor_map", name.strip(), err)


def height_residuals(calib):
    floor = fit_floor_homography(calib.floor_pixels, calib.floor_points)
    positions = {c.name: c for c in calib.rig if c.name != "bottom"}
    print("Height calibration residuals (mm; cv = 5-fold grouped by cylinder position):")
    for degree in (1, 2, 3):
        for distance in ("floor_position", "camera_distance"):
            rep = calibrate_heights(
                calib.detections,
                calib.heights,
                floor,
                degree=degree,
                distance=distance,
                camera_positions=positions,
            ).report
            RESULTS.setdefault("height_calibration", {})[f"degree{degree}_{distance}"] = {
                "rmse_mm": float(rep["rmse_mm"].mean()),
                "cv_rmse_mm": float(rep["cv_rmse_mm"].mean()),
                "cv_p95_abs_mm": float(rep["cv_p95_abs_mm"].mean()),
            }
            print(
                f"  degree {degree} {distance:15s}: rmse {rep['rmse_mm'].mean():.2f}  "
                f"cv rmse {rep['cv_rmse_mm'].mean():.2f}  cv p95 {rep['cv_p95_abs_mm'].mean():.2f}"
                f"  (mean over the 4 side cameras)"
            )


def triangulation(calib, session, label, **params):
    rear = (session.behaviour == "rear")[:, None] if "behaviour" in session else None
    print(f"{label}:")
    # Points that some side camera detected as a confident outlier (the truth knows).
    names = list(session.camera_names)
    side = [i for i, c in enumerate(names) if c != "bottom"]
    near_outlier = session.outliers[:, side].any(axis=1)
    for parallax, outliers in ((False, None), (True, None), (True, 5.0)):
        tri = OrthogonalTriangulator.from_calibration(
            calib,
            parallax_correction=parallax,
            bottom_camera=calib.rig["bottom"] if parallax else None,
            outlier_threshold=outliers,
            **params,
        )
        t0 = time.perf_counter()
        r = tri.fit(session.detections).triangulate(session.detections)
        dt = time.perf_counter() - t0
        err = np.linalg.norm(r.poses - session.poses, axis=-1)
        ez = np.abs(r.poses[..., 2] - session.poses[..., 2])
        m = r.measured
        config = f"parallax_correction={parallax}"
        if outliers is not None:
            config += f", outlier_threshold={outliers:g}"
        print(f"  {config} ({dt:.2f} s)")
        section = f"{label} | {config}"
        record(section, "measured", err[m])
        if near_outlier.any():
            record(section, "measured_side_outlier", err[m & near_outlier])
            print(f"    side outlier  {stats(err[m & near_outlier])}")
        record(section, "measured_z", ez[m])
        record(section, "filled", err[r.filled])
        record(section, "all", err)
        if rear is not None:
            record(section, "measured_rearing", err[m & rear])
        RESULTS[section]["seconds"] = dt
        print(f"    measured      {stats(err[m])}")
        print(f"    measured, z   {stats(ez[m])}")
        if rear is not None:
            print(f"    measured rear {stats(err[m & rear])}")
        print(f"    filled        {stats(err[r.filled])}")
        print(f"    all           {stats(err)}")
    cov = r.coverage.loc["(all)"]
    print(
        f"  coverage (all points): measured {cov['measured']:.3f}, filled {cov['filled']:.3f}, "
        f"missing {cov['missing']:.3f}, xy measured {cov['xy_measured']:.3f}, "
        f"z measured {cov['z_measured']:.3f}"
    )


def threshold_sweep(calib):
    print("bottom_threshold sweep (all points, 3 sessions x 2000 frames, parallax corrected):")
    sessions = [simulate_session(n_frames=2000, random_state=s) for s in range(3)]
    for bt in (0.0, 0.3, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95):
        tri = OrthogonalTriangulator.from_calibration(
            calib,
            parallax_correction=True,
            bottom_camera=calib.rig["bottom"],
            bottom_threshold=bt,
        )
        err = np.concatenate(
            [
                np.linalg.norm(
                    tri.fit(s.detections).transform(s.detections).reshape(s.poses.shape) - s.poses,
                    axis=-1,
                ).ravel()
                for s in sessions
            ]
        )
        record("bottom_threshold_sweep", f"{bt:.2f}", err)
        print(
            f"  {bt:4.2f}: median {np.median(err):.2f}  mean {err.mean():.2f}  "
            f"p95 {np.percentile(err, 95):.2f}  p99 {np.percentile(err, 99):.2f} mm"
        )


def main():
    calib = simulate_calibration_session(random_state=0)
    floor_error(calib)
    height_residuals(calib)
    session = simulate_session(n_frames=2000, random_state=0)
    triangulation(calib, session, "Simulated motion, 2000 frames, 1 px noise, seed 0")
    clean_calib = simulate_calibration_session(noise_px=0.0, random_state=0)
    clean = simulate_session(n_frames=2000, noise_px=0.0, outlier_fraction=0.0, random_state=0)
    triangulation(
        clean_calib,
        clean,
        "Noise-free detections and calibration, 2000 frames",
        bottom_threshold=0.95,
    )
    jitter = make_rig(random_state=3)
    triangulation(
        simulate_calibration_session(jitter, random_state=0),
        simulate_session(rig=jitter, n_frames=2000, random_state=0),
        "Hand-built (jittered) rig, make_rig(random_state=3), 2000 frames",
    )
    threshold_sweep(calib)
    mouse = load_mouse3d()
    real = simulate_session(mouse.poses, keypoints=mouse.keypoints, random_state=0)
    triangulation(calib, real, "Real mouse (load_mouse3d, 3600 frames, 34 keypoints)")
    RESULTS["machine"] = {"python": platform.python_version(), "numpy": np.__version__}
    RESULTS_PATH.parent.mkdir(parents=True, exist_ok=True)
    RESULTS_PATH.write_text(json.dumps(RESULTS, indent=2))
    print(f"wrote {RESULTS_PATH}")


if __name__ == "__main__":
    main()
