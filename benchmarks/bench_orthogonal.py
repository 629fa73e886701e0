"""Accuracy and speed of the paper's orthogonal method on the simulated rig (for the docs).

Run from the repository root::

    PYTHONPATH=$PWD python benchmarks/bench_orthogonal.py [--frames 1000000]
        [--only accuracy outliers jumps models throughput] [--output results.json]
        [--baseline FOLDER [--rounds 5]]

Prints the floor-map error, the height-calibration residuals, the 3D error of measured and
filled points with and without the parallax correction (all frames and rearing frames), a sweep
of the bottom camera's likelihood threshold, the error on the real mouse's poses, the
bottom-view outlier tests (``side_tolerance``, ``max_speed``: what they catch, what they reject
wrongly, the error), and the throughput at 1e6 frames x 8 keypoints x 5 cameras (and a sweep of
``block_size`` on its first 2e5 frames, and the CPU time per point of the stages of
``transform``; ``--only throughput`` runs in about two minutes), and writes the same figures to
``benchmarks/results/orthogonal.json``.  ``--baseline FOLDER`` (a folder holding another
``sklift``, e.g. a copy of the code before a change) also runs the defaults' ``transform`` of
both trees in turn, in two fresh processes: on a shared machine only such a same-run
comparison says what a change gained. Each triangulation runs the paper's
method (no outlier test), then the defaults (bottom-view outliers rejected) without and with
the parallax correction, and with it and ``outlier_threshold=5`` (mm): side views that disagree
are left out.
"""

import argparse
import json
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np
from _results import machine_info, write_results

from sklift.cameras import HeightCalibrator, calibrate_heights, fit_floor_homography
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
                calibrator=HeightCalibrator(degree=degree, distance=distance),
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
    bottom_outlier = session.outliers[:, 0]
    configs = (
        ("paper (no outlier test)", True, None, {"side_tolerance": None, "max_speed": None}),
        ("parallax_correction=False", False, None, {}),
        ("parallax_correction=True", True, None, {}),
        ("parallax_correction=True, outlier_threshold=5", True, 5.0, {}),
    )
    for config, parallax, outliers, extra in configs:
        tri = OrthogonalTriangulator.from_calibration(
            calib,
            parallax_correction=parallax,
            bottom_camera=calib.rig["bottom"] if parallax else None,
            outlier_threshold=outliers,
            **{**params, **extra},
        )
        t0 = time.perf_counter()
        r = tri.fit(session.detections).triangulate(session.detections)
        dt = time.perf_counter() - t0
        err = np.linalg.norm(r.poses - session.poses, axis=-1)
        ez = np.abs(r.poses[..., 2] - session.poses[..., 2])
        m = r.measured
        print(f"  {config} ({dt:.2f} s)")
        section = f"{label} | {config}"
        record(section, "measured", err[m])
        if near_outlier.any():
            record(section, "measured_side_outlier", err[m & near_outlier])
            print(f"    side outlier  {stats(err[m & near_outlier])}")
        if bottom_outlier.any():
            record(section, "bottom_outlier", err[bottom_outlier])
            print(f"    bottom outlier {stats(err[bottom_outlier])}")
        RESULTS[section]["bottom_rejected"] = {
            "side": int(r.bottom_rejected_side.sum()),
            "speed": int(r.bottom_rejected_speed.sum()),
        }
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


def bottom_outliers():
    """What side_tolerance and max_speed catch on simulated and real motion, and at what cost.

    ``caught``: the simulator's confident bottom outliers (a left/right swap or a jump of 20 to
    60 px, likelihood 0.96 to 1) that are rejected; ``occluded``: the occluded guesses above
    the bottom threshold (15 px off) that are rejected; ``false``: rejected detections that are
    neither (visible, no outlier).
    """
    print("Bottom-view outliers (default thresholds otherwise, no parallax correction):")
    calib = simulate_calibration_session(random_state=0)
    jitter = make_rig(random_state=3)
    mouse = load_mouse3d()
    cases = {
        "simulated, 4000 frames": (calib, simulate_session(n_frames=4000, random_state=0)),
        "hand-built rig, 4000 frames": (
            simulate_calibration_session(jitter, random_state=0),
            simulate_session(rig=jitter, n_frames=4000, random_state=0),
        ),
        "real mouse motion (load_mouse3d), 34 keypoints": (
            calib,
            simulate_session(mouse.poses, keypoints=mouse.keypoints, random_state=0),
        ),
        "noise-free, no outliers, 4000 frames": (
            simulate_calibration_session(noise_px=0.0, random_state=0),
            simulate_session(n_frames=4000, noise_px=0.0, outlier_fraction=0.0, random_state=0),
        ),
    }
    settings = [
        ("paper", None, None),
        ("side_tolerance=5", 5.0, None),
        ("side_tolerance=7.5", 7.5, None),
        ("side_tolerance=10", 10.0, None),
        ("max_speed=15", None, 15.0),
        ("max_speed=25", None, 25.0),
        ("defaults (7.5, 25)", 7.5, 25.0),
    ]
    out = RESULTS.setdefault("bottom_outliers", {})
    for name, (cal, s) in cases.items():
        print(f"  {name}")
        for label, tol, speed in settings:
            tri = OrthogonalTriangulator.from_calibration(cal, side_tolerance=tol, max_speed=speed)
            r = tri.fit(s.detections).triangulate(s.detections)
            err = np.linalg.norm(r.poses - s.poses, axis=-1)
            reliable = r.xy_measured | r.bottom_rejected_side | r.bottom_rejected_speed
            wrong = s.outliers[:, 0] & reliable
            occluded = ~s.visible[:, 0] & reliable & ~wrong
            good = reliable & ~wrong & ~occluded
            rejected = r.bottom_rejected_side | r.bottom_rejected_speed
            row = {
                "n_bottom_outliers": int(wrong.sum()),
                "caught": float(rejected[wrong].mean()) if wrong.any() else None,
                "caught_by_side": float(r.bottom_rejected_side[wrong].mean())
                if wrong.any()
                else None,
                "caught_by_speed": float(r.bottom_rejected_speed[wrong].mean())
                if wrong.any()
                else None,
                "occluded_rejected": float(rejected[occluded].mean()),
                "false_rejected": float(rejected[good].mean()),
                "n_false_rejected": int(rejected[good].sum()),
                "all_mean_mm": float(err.mean()),
                "all_p95_mm": float(np.percentile(err, 95)),
                "all_p99_mm": float(np.percentile(err, 99)),
                "bottom_outlier_median_mm": float(np.median(err[wrong])) if wrong.any() else None,
            }
            out.setdefault(name, {})[label] = row
            caught = "" if row["caught"] is None else f"caught {row['caught']:.2f}, "
            print(
                f"    {label:20s} {caught}false {100 * row['false_rejected']:.2f} %, "
                f"occluded {row['occluded_rejected']:.2f}; all mean {row['all_mean_mm']:.2f} "
                f"p95 {row['all_p95_mm']:.2f} mm"
                + (
                    f"; outlier points median {row['bottom_outlier_median_mm']:.2f} mm"
                    if row["bottom_outlier_median_mm"] is not None
                    else ""
                )
            )


def far_jumps():
    """Bottom detections moved onto another keypoint's pixel (60 to 100 mm away) for 1 to 3
    frames, likelihood kept: a detector that jumps to another body part."""
    print("Far jumps (bottom detection onto another keypoint, 1 to 3 frames, noise-free):")
    calib = simulate_calibration_session(noise_px=0.0, random_state=0)
    s = simulate_session(n_frames=4000, noise_px=0.0, outlier_fraction=0.0, random_state=1)
    det = s.detections.copy()
    values = det.to_numpy(copy=True).reshape(len(det), 5, len(s.keypoints), 3)
    rng = np.random.default_rng(0)
    visible = s.visible[:, 0] & (values[:, 0, :, 2] > 0.6)
    hit = np.zeros(visible.shape, dtype=bool)
    nose, tail = s.keypoints.index("nose"), s.keypoints.index("tailbase")
    for start in rng.choice(np.arange(10, len(det) - 10), size=150, replace=False):
        length = int(rng.integers(1, 4))
        frames = np.arange(start, start + length)
        k, other = (nose, tail) if rng.random() < 0.5 else (tail, nose)
        if visible[frames, k].all() and visible[frames, other].all():
            values[frames, 0, k, :2] = values[frames, 0, other, :2]
            hit[frames, k] = True
    det[:] = values.reshape(len(det), -1)
    out = RESULTS.setdefault("far_jumps", {"n_moved": int(hit.sum())})
    for label, tol, speed in (
        ("paper", None, None),
        ("side_tolerance=7.5", 7.5, None),
        ("max_speed=25", None, 25.0),
        ("defaults (7.5, 25)", 7.5, 25.0),
    ):
        tri = OrthogonalTriangulator.from_calibration(calib, side_tolerance=tol, max_speed=speed)
        r = tri.fit(det).triangulate(det)
        err = np.linalg.norm(r.poses - s.poses, axis=-1)
        rejected = r.bottom_rejected_side | r.bottom_rejected_speed
        row = {
            "caught": float(rejected[hit].mean()),
            "caught_by_speed": float(r.bottom_rejected_speed[hit].mean()),
            "moved_median_mm": float(np.median(err[hit])),
            "moved_p95_mm": float(np.percentile(err[hit], 95)),
            "false_rejected": int(rejected[~hit & s.visible[:, 0]].sum()),
        }
        out[label] = row
        print(
            f"  {label:20s} caught {row['caught']:.2f} (speed {row['caught_by_speed']:.2f}), "
            f"moved points median {row['moved_median_mm']:.1f} p95 {row['moved_p95_mm']:.1f} mm"
            f", visible detections rejected {row['false_rejected']}"
        )
    print(f"  ({out['n_moved']} detections moved)")


def models_and_speeds():
    """What fit learns per side camera, and how fast keypoints really move (for max_speed)."""
    print("Side position models (fit on 2000 frames) and keypoint speeds:")
    out = RESULTS.setdefault("side_position_models", {})
    for name, rig in (("simulated rig", None), ("hand-built rig", make_rig(random_state=3))):
        calib = simulate_calibration_session(rig, random_state=0)
        session = simulate_session(rig=rig, n_frames=2000, random_state=0)
        tri = OrthogonalTriangulator.from_calibration(calib).fit(session.detections)
        out[name] = {
            cam: {"median_error_mm": m["median_error_mm"], "n_pairs": m["n_pairs"]}
            for cam, m in tri.side_position_models_.items()
        }
        errs = [m["median_error_mm"] for m in tri.side_position_models_.values()]
        print(f"  {name}: median error across the side views {min(errs):.2f} to {max(errs):.2f} mm")
    speeds = RESULTS.setdefault("speeds", {})
    mouse = load_mouse3d()
    sim = simulate_session(n_frames=20_000, random_state=0).poses
    for name, poses in (
        ("load_mouse3d, 3600 frames, 34 keypoints", mouse.poses),
        ("simulated motion, 20000 frames, 8 keypoints", sim),
    ):
        step = np.linalg.norm(np.diff(np.asarray(poses, dtype=float), axis=0), axis=-1)
        step = step[np.isfinite(step)]
        speeds[name] = {
            "median_mm_per_frame": float(np.median(step)),
            "p999_mm_per_frame": float(np.percentile(step, 99.9)),
            "max_mm_per_frame": float(step.max()),
        }
        print(
            f"  {name}: keypoint step median {np.median(step):.2f}, p99.9 "
            f"{np.percentile(step, 99.9):.1f}, max {step.max():.1f} mm per frame"
        )


def _tiled(n_frames, n_base=10_000):
    """A simulated session of ``n_base`` frames tiled to ``n_frames`` (flat float64), and one
    sequence id per tile."""
    base = simulate_session(n_frames=n_base, random_state=0).detections
    X = np.empty((n_frames, base.shape[1]))
    for a in range(0, n_frames, n_base):  # tiles
        b = min(a + n_base, n_frames)
        X[a:b] = base.to_numpy()[: b - a]
    return X, np.arange(n_frames) // n_base


def _reference_add():
    """CPU ns per element of a numpy add of two float64 vectors of 65536 (in cache): how fast
    this machine is at the moment of the run, since it is shared."""
    a, b, c = np.random.default_rng(0).random((3, 1 << 16))
    t0 = time.process_time()
    for _ in range(2000):  # repeats
        np.add(a, b, out=c)
    return (time.process_time() - t0) / 2000 / (1 << 16) * 1e9


def throughput(n_frames):
    """fit and transform at ``n_frames`` x 8 keypoints x 5 cameras, wall and CPU time."""
    print(f"Throughput, {n_frames} frames x 8 keypoints x 5 cameras (flat float64):")
    calib = simulate_calibration_session(random_state=0)
    X, groups = _tiled(n_frames)
    n_points = n_frames * 8
    # A new record: with --only, the one read from the file must not lend it its load figures.
    out = RESULTS["throughput"] = {
        "n_frames": n_frames,
        "n_points": n_points,
        "input": "flat float64 array, a simulated 10000-frame session tiled, groups per tile",
        "cpu_count": os.cpu_count(),
        "load_average_before": os.getloadavg(),
        "reference_add_ns_per_element_before": _reference_add(),
    }
    configs = {
        "defaults": {},
        "defaults, n_jobs=-1": {"n_jobs": -1},
        "parallax_correction (bottom Camera: undistorted floor map)": {
            "parallax_correction": True,
            "bottom_camera": calib.rig["bottom"],
        },
        "paper (no outlier test)": {"side_tolerance": None, "max_speed": None},
    }
    for name, params in configs.items():
        tri = OrthogonalTriangulator.from_calibration(calib, **params)
        t0, c0 = time.perf_counter(), time.process_time()
        tri.fit(X)
        fit_s, fit_cpu = time.perf_counter() - t0, time.process_time() - c0
        best = None
        for _ in range(2):  # the better of two runs: the machine is shared
            t0, c0 = time.perf_counter(), time.process_time()
            tri.transform(X, groups=groups)
            run = (time.perf_counter() - t0, time.process_time() - c0)
            best = run if best is None or run[0] < best[0] else best
        out[name] = {
            "fit_s": fit_s,
            "fit_cpu_s": fit_cpu,
            "transform_s": best[0],
            "transform_cpu_s": best[1],
            "transform_points_per_s": n_points / best[0],
            "transform_points_per_cpu_s": n_points / best[1],
            "fit_transform_points_per_s": n_points / (fit_s + best[0]),
        }
        print(
            f"  {name:55s} fit {fit_s:5.2f} s, transform {best[0]:5.2f} s wall "
            f"({best[1]:5.2f} s CPU): {n_points / best[0] / 1e6:.2f} M points/s"
        )
    stage_profile(calib, X, groups, out)
    block_sizes(calib, X[: min(n_frames, 200_000)], groups[: min(n_frames, 200_000)], out)
    out["load_average_after"] = os.getloadavg()
    out["reference_add_ns_per_element_after"] = _reference_add()
    print(
        f"  (load average {out['load_average_before'][0]:.1f} before, "
        f"{out['load_average_after'][0]:.1f} after; a numpy add took "
        f"{out['reference_add_ns_per_element_before']:.2f} and "
        f"{out['reference_add_ns_per_element_after']:.2f} ns per element)"
    )


# The stages of transform timed by stage_profile: (module[:class], attribute, label), each
# patched where _core looks it up.  The measure
# pass holds the block reads, the bottom-view tests and the heights; the late heights hold
# the pick of the side views of the points with a filled x, y.
STAGES = (
    ("orthogonal._core", "_measure_pass", "measure pass (one read of the input)"),
    ("orthogonal._blocks:DetectionSource", "read_finite", "  block read and checks"),
    ("orthogonal._core", "side_disagreement", "  bottom-view test: side cameras"),
    ("orthogonal._core", "jump_outliers", "  bottom-view test: speed"),
    ("orthogonal._core", "point_heights", "  heights (measure pass and late)"),
    ("orthogonal._core", "_fill", "fills over time (x, y and z)"),
    ("orthogonal._core", "_late_heights", "late heights (points with a filled x, y)"),
    ("orthogonal._blocks:DetectionSource", "points", "  pick of their side views"),
)


def stage_profile(calib, X, groups, out):
    """CPU time per point of the stages of ``transform`` (defaults, one thread), nested:
    each stage's own functions are wrapped with a ``time.process_time`` timer for one run."""
    import importlib

    tri = OrthogonalTriangulator.from_calibration(calib).fit(X)
    spent, patched = {}, []
    for where, name, label in STAGES:
        module, _, cls = where.partition(":")
        owner = importlib.import_module(f"sklift.triangulation.{module}")
        owner = getattr(owner, cls) if cls else owner
        original = getattr(owner, name)

        def timed(*args, _f=original, _label=label, **kwargs):
            t0 = time.process_time()
            try:
                return _f(*args, **kwargs)
            finally:
                spent[_label] = spent.get(_label, 0.0) + time.process_time() - t0

        setattr(owner, name, timed)
        patched.append((owner, name, original))
    try:
        c0 = time.process_time()
        tri.transform(X, groups=groups)
        total = time.process_time() - c0
    finally:
        for owner, name, original in patched:
            setattr(owner, name, original)
    n_points = X.shape[0] * 8
    profile = {"transform": total / n_points * 1e9}
    profile.update({label.strip(): spent.get(label, 0.0) / n_points * 1e9 for *_, label in STAGES})
    out["stage_profile_cpu_ns_per_point"] = profile
    print("  stage profile, defaults, CPU ns per point (one run, timers on):")
    print(f"    {'transform':45s} {profile['transform']:6.0f}")
    for *_, label in STAGES:
        print(f"    {label:45s} {profile[label.strip()]:6.0f}")


def block_sizes(calib, X, groups, out):
    """transform with the defaults but ``block_size`` (frames per block), on a slice."""
    n_points = X.shape[0] * 8
    print(f"  block_size, defaults otherwise, {X.shape[0]} frames (wall, better of two):")
    tri = OrthogonalTriangulator.from_calibration(calib).fit(X)
    sweep = out.setdefault("block_size", {"n_frames": int(X.shape[0])})
    for size in (512, 1024, 2048, 4096, 8192, 16384):
        tri.set_params(block_size=size)
        best = None
        for _ in range(2):  # the better of two runs: the machine is shared
            t0, c0 = time.perf_counter(), time.process_time()
            tri.transform(X, groups=groups)
            run = (time.perf_counter() - t0, time.process_time() - c0)
            best = run if best is None or run[0] < best[0] else best
        sweep[str(size)] = {
            "transform_s": best[0],
            "transform_cpu_s": best[1],
            "transform_points_per_s": n_points / best[0],
        }
        print(f"    {size:6d}: {n_points / best[0] / 1e6:.2f} M points/s ({best[1]:.2f} s CPU)")


def _transform_worker(n_frames):
    """Fit the defaults, then one ``transform`` per line read; print its CPU and wall time."""
    import sklift

    warnings.simplefilter("ignore", UserWarning)
    calib = simulate_calibration_session(random_state=0)
    X, groups = _tiled(n_frames)
    tri = OrthogonalTriangulator.from_calibration(calib).fit(X)
    print(json.dumps({"ready": str(Path(sklift.__file__).parent)}), flush=True)
    for _ in sys.stdin:  # one turn per line
        t0, c0 = time.perf_counter(), time.process_time()
        tri.transform(X, groups=groups)
        cpu, wall = time.process_time() - c0, time.perf_counter() - t0
        print(json.dumps({"cpu_s": cpu, "wall_s": wall}), flush=True)


def same_run(n_frames, baseline, rounds):
    """The defaults' ``transform`` of this tree and of ``baseline`` in one run, in turn.

    The machine is shared, so its speed drifts over a run: two fresh processes (one per
    tree, ``PYTHONPATH``) build the input and fit, then transform in turn, ``rounds`` times
    each; the medians of the CPU times and their ratio are kept.
    """
    import statistics
    import subprocess

    here = Path(__file__).resolve()
    trees = {"this tree": here.parents[1], "baseline": Path(baseline).resolve()}
    procs = {}
    for name, tree in trees.items():
        env = {**os.environ, "PYTHONPATH": str(tree)}
        cmd = [sys.executable, str(here), "--worker", str(n_frames)]
        procs[name] = subprocess.Popen(
            cmd, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
        )
    found = {name: json.loads(p.stdout.readline())["ready"] for name, p in procs.items()}
    runs = {name: [] for name in procs}
    for _ in range(rounds):  # turns
        for name, p in procs.items():
            p.stdin.write("go\n")
            p.stdin.flush()
            runs[name].append(json.loads(p.stdout.readline()))
    for p in procs.values():
        p.stdin.close()
        p.wait()
    n_points = n_frames * 8
    out = RESULTS["throughput"]["same_run"] = {
        "config": "defaults, one thread",
        "rounds": rounds,
        "load_average_after": os.getloadavg(),
    }
    print(f"  same run, defaults, {rounds} turns each (median CPU, median wall):")
    for name, r in runs.items():
        cpu = statistics.median(x["cpu_s"] for x in r)
        wall = statistics.median(x["wall_s"] for x in r)
        out[name] = {
            "sklift": found[name],
            "transform_cpu_s_median": cpu,
            "transform_s_median": wall,
            "cpu_ns_per_point": cpu / n_points * 1e9,
            "transform_points_per_cpu_s": n_points / cpu,
            "transform_points_per_s": n_points / wall,
        }
        print(
            f"    {name:10s} {cpu:5.2f} s CPU ({cpu / n_points * 1e9:4.0f} ns per point, "
            f"{n_points / cpu / 1e6:.2f} M points per CPU second), {wall:5.2f} s wall"
        )
    out["cpu_ratio"] = (
        out["this tree"]["transform_cpu_s_median"] / (out["baseline"]["transform_cpu_s_median"])
    )
    print(f"    CPU time, this tree over the baseline: {out['cpu_ratio']:.3f}")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=1_000_000, help="for the throughput")
    parser.add_argument(
        "--only",
        nargs="+",
        default=None,
        help="sections: accuracy outliers jumps models throughput",
    )
    parser.add_argument(
        "--output",
        type=Path,
        default=RESULTS_PATH,
        help="JSON file to write (with --only, its other sections are kept)",
    )
    parser.add_argument(
        "--baseline",
        type=Path,
        default=None,
        help="with throughput: a folder holding another sklift (the code before a change); "
        "its transform and this tree's run in turn, in two fresh processes",
    )
    parser.add_argument("--rounds", type=int, default=5, help="turns of each, with --baseline")
    parser.add_argument("--worker", nargs=1, metavar="N_FRAMES", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        _transform_worker(int(args.worker[0]))
        return
    sections = set(args.only or ["accuracy", "outliers", "jumps", "models", "throughput"])
    if args.output.is_file() and args.only:
        RESULTS.update(json.loads(args.output.read_text()))
    warnings.simplefilter("ignore", UserWarning)  # occluded-keypoint warnings of fit
    if "accuracy" in sections:
        accuracy()
    if "outliers" in sections:
        bottom_outliers()
    if "jumps" in sections:
        far_jumps()
    if "models" in sections:
        models_and_speeds()
    if "throughput" in sections:
        throughput(args.frames)
        if args.baseline is not None:
            same_run(args.frames, args.baseline, args.rounds)
    RESULTS["machine"] = machine_info(load_average_at_end=os.getloadavg())
    write_results(args.output, RESULTS, indent=2)
    print(f"wrote {args.output}")


def accuracy():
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


if __name__ == "__main__":
    main()
