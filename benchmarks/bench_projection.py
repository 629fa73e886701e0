"""The camera model's speed: projection, undistortion, and the methods built on them.

Every workload runs in a fresh process on one thread (BLAS and OpenMP limited to 1) and is timed
in CPU seconds (``time.process_time``), and with
``--baseline DIR`` also against another copy of the package (``DIR/sklift``, for example a
checkout before a change): the two alternate, round after round, and each gets its best time,
so that a ratio compares them under the same load.  Writes ``benchmarks/results/projection.json``
and ``.md``.

    python benchmarks/bench_projection.py --baseline /tmp/before
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "projection"
DANNCE = ROOT.parent / "shared" / "data" / "dannce_mouse2_calibration_labels.npz"

WORKLOADS = {
    "Camera.project": "points/s",
    "Camera.normalize": "points/s",
    "Camera.normalize (beyond the image)": "points/s",
    "FloorHomography.transform": "points/s",
    "FloorHomography.inverse_transform": "points/s",
    "triangulate_dlt (default)": "points/s",
    "triangulate_dlt (plain)": "points/s",
    "triangulate_dlt (plain, eigh)": "points/s",
    "DLTTriangulator.transform (default)": "points/s",
    "OrthogonalTriangulator.triangulate": "points/s",
    "calibrate_cameras": "calibrations/s",
}


def _dannce_cameras():
    import numpy as np

    from sklift.cameras import Camera

    d = np.load(DANNCE)
    return [
        Camera(f"Camera{i + 1}", d["K"][i], d["dist"][i], d["R"][i], d["t"][i]) for i in range(6)
    ]


def _best(fn, repeats):
    """The least CPU time of ``repeats`` runs, in s: the workloads run on one thread, and CPU
    time moves far less than wall time when other processes share the cores."""
    best = float("inf")
    for _ in range(repeats):
        t0 = time.process_time()
        fn()
        best = min(best, time.process_time() - t0)
    return best


def run_workload(name, size, repeats):
    """Seconds of the best of ``repeats`` runs, and the number of items of one run."""
    import numpy as np

    rng = np.random.default_rng(0)
    if name.startswith("Camera.") or name.startswith("FloorHomography"):
        cam = _dannce_cameras()[0]
        X = rng.uniform(-100, 100, size=(size, 3))
        if name == "Camera.project":
            return _best(lambda: cam.project(X), repeats), size
        px = cam.project(X)
        if name == "Camera.normalize (beyond the image)":
            # Points of a 20 cm cube seen by one DANNCE camera: many project far outside its
            # 1152 x 1024 image, where the lens model has no inverse and Newton runs out.
            return _best(lambda: cam.normalize(px), repeats), size
        if name == "Camera.normalize":
            inside = rng.uniform([0.0, 0.0], [1152.0, 1024.0], size=(size, 2))
            return _best(lambda: cam.normalize(inside), repeats), size
        from sklift.cameras import fit_floor_homography
        from sklift.datasets import make_rig, simulate_calibration_session

        rig = make_rig(random_state=0)
        calib = simulate_calibration_session(rig, noise_px=0.0, random_state=0)
        floor = fit_floor_homography(calib.floor_pixels, calib.floor_points, camera=rig["bottom"])
        pixels = rig["bottom"].project(np.column_stack([X[:, :2], np.zeros(size)]))
        if name == "FloorHomography.transform":
            return _best(lambda: floor.transform(pixels), repeats), size
        points = floor.transform(pixels)
        return _best(lambda: floor.inverse_transform(points), repeats), size
    if name.startswith("triangulate_dlt") or name.startswith("DLTTriangulator"):
        from sklift.triangulation import DLTTriangulator, triangulate_dlt

        cams = _dannce_cameras()
        X = rng.uniform(-60, 60, size=(size // 10, 10, 3)) + [0.0, 0.0, 60.0]
        px = np.stack([c.project(X) for c in cams], axis=1)
        px += rng.normal(size=px.shape)
        det = np.concatenate([px, np.ones(px.shape[:-1] + (1,))], axis=-1)
        if name.startswith("DLTTriangulator"):
            flat = det.reshape(len(det), -1)
            tri = DLTTriangulator(cams).fit(flat)
            return _best(lambda: tri.transform(flat), repeats), size
        kw = {} if name.endswith("(default)") else {"refine": False, "outlier_threshold": None}
        if name.endswith("eigh)"):
            kw["solver"] = "eigh"
        return _best(lambda: triangulate_dlt(det, cams, **kw), repeats), size
    if name.startswith("OrthogonalTriangulator"):
        import pandas as pd

        from sklift.datasets import simulate_calibration_session, simulate_session
        from sklift.triangulation import OrthogonalTriangulator

        calib = simulate_calibration_session(random_state=0)
        session = simulate_session(n_frames=2000, random_state=1)
        tri = OrthogonalTriangulator.from_calibration(calib).fit(session.detections)
        n_tiles = max(1, size // (2000 * len(session.keypoints)))
        det = pd.concat([session.detections] * n_tiles, ignore_index=True)
        n_points = len(det) * len(session.keypoints)
        return _best(lambda: tri.triangulate(det), repeats), n_points
    if name == "calibrate_cameras":
        from sklift.cameras import Checkerboard, calibrate_cameras
        from sklift.datasets import look_at

        board = Checkerboard(9, 6, square_size=40.0)
        rig = [
            look_at(
                c, (0.0, 0.0, 700.0), name=f"c{i}", dist=[-0.1, 0.05, 0, 0, 0], size=(1280, 1024)
            )
            for i, c in enumerate([(0, 0, 0), (250, 0, 30), (-200, 150, 60)])
        ]
        obj = board.object_points()
        corners = np.full((3, 25, board.n_corners, 2), np.nan)
        from scipy.spatial.transform import Rotation

        for v in range(25):
            R = Rotation.from_rotvec([*rng.uniform(-0.5, 0.5, 2), rng.uniform(-3, 3)]).as_matrix()
            t = np.array([0.0, 0.0, 700.0]) + rng.uniform(-150, 150, 3) - R @ obj.mean(axis=0)
            for c, cam in enumerate(rig):
                px = cam.project(obj @ R.T + t) + rng.normal(scale=0.2, size=(board.n_corners, 2))
                inside = (px >= 0).all(axis=1) & (px < [1280, 1024]).all(axis=1)
                corners[c, v, inside] = px[inside]
        return _best(lambda: calibrate_cameras(corners, board, image_sizes=(1280, 1024)), 1), 1
    raise ValueError(f"unknown workload {name!r}")


SIZES = {
    "Camera.project": 1_000_000,
    "Camera.normalize": 1_000_000,
    "Camera.normalize (beyond the image)": 1_000_000,
    "FloorHomography.transform": 1_000_000,
    "FloorHomography.inverse_transform": 1_000_000,
    "triangulate_dlt (default)": 200_000,
    "triangulate_dlt (plain)": 200_000,
    "triangulate_dlt (plain, eigh)": 100_000,
    "DLTTriangulator.transform (default)": 200_000,
    "OrthogonalTriangulator.triangulate": 800_000,
    "calibrate_cameras": 1,
}


def _in_process(tree, name, size, repeats):
    env = dict(os.environ, PYTHONPATH=str(tree))
    env.update({k: "1" for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")})
    cmd = [sys.executable, __file__, "--worker", name, str(size), str(repeats)]
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True, cwd="/")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--baseline", help="a folder holding another sklift package")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--scale", type=float, default=1.0, help="multiplies every size")
    parser.add_argument("--only", nargs="*", help="workload names (default: all)")
    parser.add_argument("--output", default=str(RESULTS))
    parser.add_argument("--worker", nargs=3, metavar=("NAME", "SIZE", "REPEATS"))
    args = parser.parse_args(argv)
    if args.worker:
        name, size, repeats = args.worker
        seconds, n = run_workload(name, int(size), int(repeats))
        print(json.dumps({"seconds": seconds, "n": n}))
        return
    trees = {"current": ROOT}
    if args.baseline:
        trees = {"baseline": Path(args.baseline).resolve(), **trees}
    names = args.only or list(WORKLOADS)
    best = {(t, n): None for t in trees for n in names}
    for r in range(args.rounds):
        for name in names:
            size = max(1, int(SIZES[name] * args.scale))
            for tree, path in trees.items():
                got = _in_process(path, name, size, args.repeats)
                key = (tree, name)
                if best[key] is None or got["seconds"] < best[key]["seconds"]:
                    best[key] = got
                print(f"round {r + 1} {name:38s} {tree:8s} {got['seconds']:.3f} s", flush=True)
    rows = []
    for name in names:
        row = {"workload": name, "unit": WORKLOADS[name]}
        for tree in trees:
            b = best[(tree, name)]
            row[f"{tree}_per_s"] = b["n"] / b["seconds"]
            row[f"{tree}_seconds"] = b["seconds"]
        if "baseline" in trees:
            row["ratio_current_over_baseline"] = row["current_per_s"] / row["baseline_per_s"]
        rows.append(row)
    import pandas as pd  # (not in the workers, which import only what they time)
    from _results import machine_info, write_results

    machine = machine_info(load_average=os.getloadavg())
    result = {
        "benchmark": "projection",
        "baseline": args.baseline,
        "machine": machine,
        "threads": 1,
        "timer": "time.process_time (CPU seconds of the one-thread workload)",
        "rounds": args.rounds,
        "repeats": args.repeats,
        "scale": args.scale,
        "rows": rows,
    }
    table = pd.DataFrame(rows).set_index("workload")
    header = (
        f"# Camera model speed\n\nOne thread, CPU time, best of {args.repeats} runs x "
        f"{args.rounds} rounds; machine and commit in the JSON; baseline: "
        f"{args.baseline or 'none'}. Made by `benchmarks/bench_projection.py`.\n\n"
    )
    write_results(
        Path(args.output).with_suffix(".json"),
        result,
        markdown=header + table.to_markdown(floatfmt=".4g"),
    )
    print(table.to_markdown(floatfmt=".4g"))


if __name__ == "__main__":
    main()
