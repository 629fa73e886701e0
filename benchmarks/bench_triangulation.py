"""Triangulation speed and accuracy: sklift's DLT against aniposelib's CameraGroup.triangulate.

The rig is the real 6-camera DANNCE rig (``../shared/data/dannce_mouse2_calibration_labels.npz``,
github.com/spoonsso/dannce, MIT): its cameras, with their lens distortion, see 100 000 synthetic
points scattered (10 mm) around the hand-labelled mouse poses, projected with distortion plus
1 px Gaussian noise per coordinate. Every method triangulates the same detections on the same
machine in the same run; the error is the mean distance (mm) to the true points. The cameras'
small skew ``K[0, 1]`` is set to 0 so that both libraries use the same camera model
(aniposelib goes through cv2.projectPoints / undistortPoints, which ignore skew).

aniposelib is not a dependency of sklift (it wants opencv-contrib-python, which clashes with
opencv-python-headless). It runs in a worker process of each interpreter given with
``--aniposelib-python`` (and of this one, when aniposelib imports here), on the same points,
before each of ``--rounds`` rounds of the sklift methods and after the last; every method's
best time over the run counts. A separate process keeps
JAX's thread pool, which goes on spinning after each call, from slowing the sklift timings
(and sklift's threads from slowing JAX). Without aniposelib the results hold the sklift
figures only.

aniposelib 0.8 triangulates with JAX (compiled on the first call of each shape, then run on all
cores); aniposelib 0.7 with a numba function called once per point. Both are timed on their
first call and on the best of the repeated calls. sklift is timed on one thread (its default,
``n_jobs=None``) and on all cores (``n_jobs=-1``), which is what aniposelib uses.

Install (a separate environment: aniposelib's opencv-contrib-python clashes with sklift's
opencv-python-headless; aniposelib imports with the headless build)::

    python3 -m venv .venv-bench
    .venv-bench/bin/pip install numpy scipy pandas scikit-learn opencv-python-headless
    .venv-bench/bin/pip install --no-deps aniposelib==0.8.0
    .venv-bench/bin/pip install numba toml tqdm jax
    # optional, the numba version as a second interpreter:
    python3 -m venv .venv-bench07
    .venv-bench07/bin/pip install numpy scipy pandas opencv-python-headless numba toml tqdm
    .venv-bench07/bin/pip install --no-deps aniposelib==0.7.2

Run from the repository root, with sklift's environment::

    .venv/bin/python benchmarks/bench_triangulation.py --aniposelib-python .venv-bench/bin/python \
        [--points 100000] [--repeats 5] [--aniposelib-python .venv-bench07/bin/python]

It writes ``benchmarks/results/triangulation.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "triangulation.json"
_CANDIDATES = [ROOT.parent / "shared" / "data", ROOT.parent.parent / "shared" / "data"]
DANNCE = next((p for p in _CANDIDATES if p.is_dir()), _CANDIDATES[0])
DANNCE = DANNCE / "dannce_mouse2_calibration_labels.npz"
N_KEYPOINTS = 20  # points are laid out as (n_frames, n_cameras, 20 keypoints)


def make_points(n_points, seed=0):
    """True 3D points, their noisy distorted detections (C, N, 2) and the camera parameters."""
    d = np.load(DANNCE)
    labels = d["labels3d"].reshape(-1, 3)
    labels = labels[np.isfinite(labels).all(axis=1)]
    rng = np.random.default_rng(seed)
    points = labels[rng.integers(len(labels), size=n_points)] + rng.normal(
        scale=10.0, size=(n_points, 3)
    )
    cams = {k: np.array(d[k]) for k in ("K", "dist", "R", "t")}
    cams["K"][:, 0, 1] = 0.0  # the model both libraries share
    pixels = np.stack(
        [_project(points, *(cams[k][c] for k in ("K", "dist", "R", "t"))) for c in range(6)]
    )
    pixels += rng.normal(scale=1.0, size=pixels.shape)
    return points, pixels, cams


def _project(X, K, dist, R, t):
    # OpenCV's model written out, so that the worker needs numpy only.
    xc = X @ R.T + t
    x, y = xc[:, 0] / xc[:, 2], xc[:, 1] / xc[:, 2]
    k1, k2, p1, p2, k3 = dist
    r2 = x * x + y * y
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.column_stack([K[0, 0] * xd + K[0, 1] * yd + K[0, 2], K[1, 1] * yd + K[1, 2]])


def _interleaved(methods, repeats):
    """Time every method ``repeats`` times, in turns, after one first (warm-up) call each.

    Taking turns gives every method the same share of a machine whose load changes during the
    run; the best time of each is kept, and the CPU time per wall time over the repeated calls
    (how many cores it kept busy). Returns ``{name: (output, best_s, first_s, cores)}``.
    """
    out, best, first, wall, cpu = {}, {}, {}, {}, {}
    for name, fn in methods.items():
        t0 = time.perf_counter()
        out[name] = fn()
        first[name] = best[name] = time.perf_counter() - t0
        wall[name] = cpu[name] = 0.0
    for _ in range(repeats):
        for name, fn in methods.items():
            c0, t0 = time.process_time(), time.perf_counter()
            fn()
            dt = time.perf_counter() - t0
            best[name] = min(best[name], dt)
            wall[name] += dt
            cpu[name] += time.process_time() - c0
    return {
        name: (out[name], best[name], first[name], cpu[name] / max(wall[name], 1e-12))
        for name in methods
    }


def _merge_rounds(rounds):
    """Each method's output and first call from the first round, best time over all rounds."""
    return {
        name: (
            rounds[0][name][0],
            min(r[name][1] for r in rounds),
            rounds[0][name][2],
            float(np.mean([r[name][3] for r in rounds])),
        )
        for name in rounds[0]
    }


def _records(methods, timed, n, truth):
    """``{name: figures}`` of timed methods on ``n`` points with their errors against truth."""
    out = {}
    for name, (_, opts) in methods.items():
        estimate, best, first, cores = timed[name]
        out[name] = {
            "options": opts,
            "best_s": best,
            "first_call_s": first,
            "points_per_s": n / best,
            "cores_busy": cores,
            **_errors(estimate, truth),
        }
    return out


def _errors(estimate, truth):
    e = np.linalg.norm(estimate - truth, axis=-1)
    return {
        "mean_error_mm": float(np.nanmean(e)),
        "median_error_mm": float(np.nanmedian(e)),
        "p95_error_mm": float(np.nanpercentile(e, 95)),
        "n_nan": int(np.isnan(e).sum()),
    }


# ---------------------------------------------------------------- aniposelib


def aniposelib_method(pixels, cams):
    """``(callable, info)`` for aniposelib in this interpreter, or ``(None, reason)``."""
    try:
        import aniposelib
        import cv2
        from aniposelib.cameras import Camera as ACamera
        from aniposelib.cameras import CameraGroup
    except ImportError as exc:
        return None, {"available": False, "reason": f"aniposelib not installed ({exc})"}
    group = CameraGroup(
        [
            ACamera(
                matrix=cams["K"][c],
                dist=cams["dist"][c],
                rvec=cv2.Rodrigues(cams["R"][c])[0].ravel(),
                tvec=cams["t"][c],
                name=f"Camera{c + 1}",
                size=(1152, 1024),
            )
            for c in range(6)
        ]
    )
    info = {
        "available": True,
        "version": getattr(aniposelib, "__version__", "unknown"),
        "python": sys.executable,
        "method": "CameraGroup.triangulate(points, undistort=True)",
    }
    return (lambda: group.triangulate(pixels, progress=False)), info


def _aniposelib_result(info, timed, points):
    out, best, first, cores = timed
    n = points.shape[0]
    return {
        **info,
        "first_call_s": first,
        "first_call_points_per_s": n / first,
        "best_s": best,
        "points_per_s": n / best,
        "cores_busy": cores,
        **_errors(out, points),
    }


def _worker(data_path, out_path, repeats):
    data = np.load(data_path)
    cams = {k: data[k] for k in ("K", "dist", "R", "t")}
    fn, info = aniposelib_method(data["pixels"], cams)
    if fn is not None:
        info = _aniposelib_result(info, _interleaved({"a": fn}, repeats)["a"], data["points"])
    Path(out_path).write_text(json.dumps(info))


def bench_aniposelib_elsewhere(python, points, pixels, cams, repeats):
    with tempfile.TemporaryDirectory() as tmp:
        data_path = Path(tmp) / "points.npz"
        out_path = Path(tmp) / "out.json"
        np.savez(data_path, points=points, pixels=pixels, **cams)
        cmd = [python, str(Path(__file__).resolve()), "--worker", str(data_path), str(out_path)]
        cmd += ["--repeats", str(repeats)]
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if proc.returncode != 0 or not out_path.exists():
            return {"available": False, "python": python, "reason": proc.stderr[-2000:]}
        result = json.loads(out_path.read_text())
        result["timed"] = "in a worker process of its own"
        return result


# ---------------------------------------------------------------- sklift


def sklift_methods(pixels, cams):
    """``{name: (callable returning (n_frames, 20, 3) points, options)}``."""
    from sklift.cameras import Camera
    from sklift.triangulation import DLTTriangulator, triangulate_dlt

    cameras = [
        Camera(f"Camera{c + 1}", cams["K"][c], cams["dist"][c], cams["R"][c], cams["t"][c])
        for c in range(6)
    ]
    # (C, N, 2) -> detections (n_frames, n_cameras, n_keypoints, 3) with likelihood 1.
    n_frames = pixels.shape[1] // N_KEYPOINTS
    det = pixels.reshape(6, n_frames, N_KEYPOINTS, 2).transpose(1, 0, 2, 3)
    det = np.concatenate([det, np.ones(det.shape[:-1] + (1,))], axis=-1)
    flat = det.reshape(n_frames, -1)
    methods = {}
    for name, kw in {
        "triangulate_dlt": {"solver": "linear"},
        "triangulate_dlt_eigh": {"solver": "eigh"},
        "triangulate_dlt_svd": {"solver": "svd"},
        "triangulate_dlt_refine": {"solver": "linear", "refine": True},
    }.items():
        methods[name] = (lambda kw=kw: triangulate_dlt(det, cameras, **kw).points, kw)
    for name, kw in {
        "DLTTriangulator.transform": {},
        "DLTTriangulator.transform_all_cores": {"n_jobs": -1},
        "DLTTriangulator.transform_refine": {"refine": True},
    }.items():
        tri = DLTTriangulator(cameras, **kw).fit(flat[:10])
        opts = {**kw, "input": "flat array (n_frames, 6 cameras * 20 keypoints * 3)"}
        methods[name] = (lambda tri=tri: tri.transform(flat).reshape(n_frames, -1, 3), opts)
    return methods


def simulated_rig_methods(n_frames=10_000):
    """Both triangulators on the simulated paper rig (bottom + 4 side cameras, 8 keypoints).

    Returns ``({name: (callable, options)}, truth (F, K, 3), measured mask or None per name)``.
    The detections are a flat array (as ``DLTTriangulator``/``OrthogonalTriangulator`` take
    after ``fit``); aniposelib has no orthogonal method, so these have no peer figure.
    """
    from sklift.datasets import simulate_calibration_session, simulate_session
    from sklift.triangulation import DLTTriangulator, OrthogonalTriangulator

    calib = simulate_calibration_session(random_state=0)
    session = simulate_session(n_frames=n_frames, random_state=0)
    flat = np.ascontiguousarray(session.detections.to_numpy(float))
    ortho = OrthogonalTriangulator.from_calibration(
        calib, parallax_correction=True, bottom_camera=calib.rig["bottom"]
    ).fit(session.detections)
    dlt = DLTTriangulator(list(calib.rig)).fit(session.detections)
    dlt_all = DLTTriangulator(list(calib.rig), n_jobs=-1).fit(session.detections)
    dlt_refine = DLTTriangulator(list(calib.rig), refine=True).fit(session.detections)
    shape = (n_frames, -1, 3)
    methods = {
        "OrthogonalTriangulator.transform": (
            lambda: ortho.transform(flat).reshape(shape),
            {"parallax_correction": True},
        ),
        "DLTTriangulator.transform": (lambda: dlt.transform(flat).reshape(shape), {}),
        "DLTTriangulator.transform_all_cores": (
            lambda: dlt_all.transform(flat).reshape(shape),
            {"n_jobs": -1},
        ),
        "DLTTriangulator.transform_refine": (
            lambda: dlt_refine.transform(flat).reshape(shape),
            {"refine": True},
        ),
    }
    return methods, session.poses


def _aniposelib_here():
    try:
        import importlib.util

        return importlib.util.find_spec("aniposelib") is not None
    except (ImportError, ValueError):
        return False


def _best_of(runs):
    """The fastest of a worker's runs (before and after sklift), with every run's time."""
    ok = [r for r in runs if r.get("available")]
    if not ok:
        return runs[0]
    best = dict(min(ok, key=lambda r: r["best_s"]))
    best["runs_best_s"] = [r["best_s"] for r in ok]
    return best


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=100_000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--aniposelib-python", action="append", default=[])
    parser.add_argument("--output", default=str(RESULTS))
    parser.add_argument("--worker", nargs=2, metavar=("DATA", "OUT"))
    args = parser.parse_args(argv)
    if args.worker:
        _worker(*args.worker, args.repeats)
        return
    if not DANNCE.is_file():
        sys.exit(f"{DANNCE} is missing: the benchmark needs the shared DANNCE rig.")
    n = args.points - args.points % N_KEYPOINTS
    points, pixels, cams = make_points(n)
    pythons = list(
        dict.fromkeys(([sys.executable] if _aniposelib_here() else []) + args.aniposelib_python)
    )
    result = {
        "benchmark": "triangulation, DANNCE 6-camera rig with distortion (skew set to 0), 1 px noise",
        "n_points": n,
        "n_cameras": 6,
        "repeats": args.repeats,
        "rounds": args.rounds,
        "timing": (
            "best wall time of `repeats` calls after a first (warm-up) call, over `rounds` "
            "rounds. The sklift methods take turns in this process; aniposelib runs in a "
            "worker process of its own interpreter on the same points, before each round and "
            "after the last, and its best time counts"
        ),
        "machine": {
            "python": platform.python_version(),
            "numpy": np.__version__,
            "cpu_count": os.cpu_count(),
            "load_average_before": os.getloadavg(),
            "platform": platform.platform(),
        },
    }
    # Rounds of (aniposelib, sklift): the load of a shared machine drifts, and each method's
    # best over the rounds sees the quietest moment of the run.
    methods = sklift_methods(pixels, cams)
    runs = [[] for _ in pythons]
    rounds = []
    for _ in range(args.rounds):
        for py, run in zip(pythons, runs, strict=True):
            run.append(bench_aniposelib_elsewhere(py, points, pixels, cams, args.repeats))
        rounds.append(_interleaved({name: fn for name, (fn, _) in methods.items()}, args.repeats))
    for py, run in zip(pythons, runs, strict=True):
        run.append(bench_aniposelib_elsewhere(py, points, pixels, cams, args.repeats))
    timed = _merge_rounds(rounds)
    truth = points.reshape(-1, N_KEYPOINTS, 3)
    result["sklift"] = _records(methods, timed, n, truth)
    anipose = [_best_of(run) for run in runs]
    available = [a for a in anipose if a.get("available")]
    result["aniposelib"] = available if available else "aniposelib not installed"
    result["aniposelib_attempts"] = [r for run in runs for r in run]
    ratios = {}
    for a in available:
        for name in (
            "triangulate_dlt",
            "triangulate_dlt_refine",
            "DLTTriangulator.transform",
            "DLTTriangulator.transform_all_cores",
        ):
            sk = result["sklift"][name]
            ratios[f"{name} / aniposelib {a['version']}"] = {
                "speed_ratio_warm": sk["points_per_s"] / a["points_per_s"],
                "speed_ratio_vs_first_call": sk["points_per_s"] / a["first_call_points_per_s"],
                "mean_error_mm": [sk["mean_error_mm"], a["mean_error_mm"]],
            }
    result["ratios"] = ratios
    sim, sim_truth = simulated_rig_methods()
    sim_calls = {name: fn for name, (fn, _) in sim.items()}
    sim_timed = _merge_rounds([_interleaved(sim_calls, args.repeats) for _ in range(args.rounds)])
    n_sim = sim_truth.shape[0] * sim_truth.shape[1]
    result["simulated_rig"] = {
        "setup": (
            "simulate_session(n_frames=10000, random_state=0): the paper's rig (bottom + 4 side "
            "cameras), 8 keypoints, 1 px noise with detector outliers; flat detections after "
            "fit; errors over all triangulated points (the orthogonal method fills the gaps)"
        ),
        "n_points": n_sim,
    }
    result["simulated_rig"].update(_records(sim, sim_timed, n_sim, sim_truth))
    result["machine"]["load_average_after"] = os.getloadavg()
    out = Path(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps({k: v for k, v in result.items() if k != "aniposelib_attempts"}, indent=2))


if __name__ == "__main__":
    main()
