"""Peak memory of the triangulators over their input, at 1e6 frames x 8 keypoints x 5 cameras.

Run from the repository root::

    PYTHONPATH=$PWD python benchmarks/bench_memory.py [--output results.json]

For each triangulator (``OrthogonalTriangulator`` and ``DLTTriangulator``, through their public
API: ``fit(X)`` then ``transform(X)``) and each input type (a flat float64 array, a flat
float32 array, a 4D float64 array ``(n_frames, n_cameras, n_keypoints, 3)`` and a DataFrame
with column MultiIndex ``(camera, keypoint, coord)``), a fresh Python process builds the
input, records ``resource.getrusage(RUSAGE_SELF).ru_maxrss`` (the peak resident set so far),
fits and transforms, and records it again: the difference is what the triangulator added to
the peak, output included (the output alone is ``n_frames * n_keypoints * 3`` float64, 192 MB).
The input is built in place (a simulated 10 000-frame session tiled into a preallocated array,
the DataFrame a view of it), so building it peaks at its own size.  Writes
``benchmarks/results/memory.json`` and ``benchmarks/results/memory.md``.
"""

import argparse
import gc
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd
from _results import REPO, RESULTS, machine_info, write_results

N_FRAMES = 1_000_000
N_BASE = 10_000  # frames simulated, then tiled
TRIANGULATORS = ("OrthogonalTriangulator", "DLTTriangulator")
INPUTS = ("float64 2D", "float32 2D", "float64 4D", "DataFrame")
TARGET_MB = 400


def _rss_mb():
    """Current and peak resident set of this process, MB."""
    current = np.nan
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                current = int(line.split()[1]) / 1024
    return current, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _base_session(path):
    """A simulated session of ``N_BASE`` frames (the rig's 5 cameras, 8 keypoints), saved."""
    from sklift.datasets import simulate_session

    session = simulate_session(n_frames=N_BASE, random_state=0)
    np.save(path, np.ascontiguousarray(session.detections.to_numpy(np.float64)))
    return list(session.detections.columns)


def _build(kind, base, columns, n_frames):
    """The input of ``kind`` at ``n_frames`` frames, filled in place from ``base``."""
    dtype = np.float32 if kind == "float32 2D" else np.float64
    X = np.empty((n_frames, base.shape[1]), dtype=dtype)
    for a in range(0, n_frames, base.shape[0]):  # tiles of the simulated session
        b = min(a + base.shape[0], n_frames)
        X[a:b] = base[: b - a]
    if kind == "float64 4D":
        return X.reshape(n_frames, 5, -1, 3)
    if kind == "DataFrame":
        cols = pd.MultiIndex.from_tuples(columns, names=["camera", "keypoint", "coord"])
        return pd.DataFrame(X, columns=cols, copy=False)
    return X


def _triangulator(name):
    from sklift.datasets import simulate_calibration_session
    from sklift.triangulation import DLTTriangulator, OrthogonalTriangulator

    calib = simulate_calibration_session(random_state=0)
    if name == "OrthogonalTriangulator":
        return OrthogonalTriangulator.from_calibration(calib)
    return DLTTriangulator(list(calib.rig))


def worker(name, kind, base_path, columns_path, n_frames):
    """Measure one (triangulator, input) pair in this process; print one JSON line."""
    base = np.load(base_path)
    columns = [tuple(c) for c in json.loads(Path(columns_path).read_text())]
    tri = _triangulator(name)
    X = _build(kind, base, columns, n_frames)
    del base
    gc.collect()
    input_mb = (
        X.memory_usage(index=False).sum() if isinstance(X, pd.DataFrame) else X.nbytes
    ) / 2**20
    rss_before, peak_before = _rss_mb()
    t0 = time.perf_counter()
    poses = tri.fit(X).transform(X)
    seconds = time.perf_counter() - t0
    rss_after, peak_after = _rss_mb()
    print(
        json.dumps(
            {
                "triangulator": name,
                "input": kind,
                "n_frames": n_frames,
                "input_mb": input_mb,
                "output_mb": poses.nbytes / 2**20,
                "rss_after_input_mb": rss_before,
                "peak_after_input_mb": peak_before,
                "peak_after_transform_mb": peak_after,
                "rss_after_transform_mb": rss_after,
                "peak_increase_mb": peak_after - peak_before,
                "fit_transform_seconds": seconds,
                "finite_fraction": float(np.isfinite(poses).mean()),
            }
        )
    )


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=N_FRAMES)
    parser.add_argument("--triangulators", nargs="+", default=list(TRIANGULATORS))
    parser.add_argument("--inputs", nargs="+", default=list(INPUTS))
    parser.add_argument("--output", type=Path, default=RESULTS / "memory.json")
    parser.add_argument("--worker", nargs=5, metavar=("NAME", "KIND", "BASE", "COLUMNS", "N"))
    args = parser.parse_args(argv)
    if args.worker:
        name, kind, base, cols, n = args.worker
        worker(name, kind, base, cols, int(n))
        return
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        base_path = Path(tmp) / "base.npy"
        cols_path = Path(tmp) / "columns.json"
        cols_path.write_text(json.dumps(_base_session(base_path)))
        # The workers import the sklift this process imported (this tree, or the one that
        # PYTHONPATH names, e.g. a copy of the code before a change).
        env = {**os.environ, "PYTHONPATH": os.environ.get("PYTHONPATH") or str(REPO)}
        for name in args.triangulators:
            for kind in args.inputs:
                cmd = [sys.executable, __file__, "--worker", name, kind]
                cmd += [str(base_path), str(cols_path), str(args.frames)]
                run = subprocess.run(cmd, capture_output=True, text=True, env=env, check=False)
                if run.returncode:
                    row = {"triangulator": name, "input": kind, "error": run.stderr[-2000:]}
                else:
                    row = json.loads(run.stdout.strip().splitlines()[-1])
                rows.append(row)
                print(json.dumps(row), flush=True)
    table = pd.DataFrame(rows)
    result = {
        "benchmark": (
            f"peak RSS over the input, {args.frames} frames x 8 keypoints x 5 cameras, fit then "
            "transform in a fresh process per row (ru_maxrss after the input is built vs after "
            "transform)"
        ),
        "target_mb": TARGET_MB,
        "machine": machine_info(pandas=pd.__version__, load_average=os.getloadavg()),
        "rows": rows,
    }
    cols = ["triangulator", "input", "input_mb", "peak_increase_mb", "fit_transform_seconds"]
    shown = table[[c for c in cols if c in table]].copy()
    shown.columns = [c.replace("_", " ") for c in shown.columns]
    md = (
        f"Peak RSS over the input ({args.frames} frames x 8 keypoints x 5 cameras; "
        f"`benchmarks/bench_memory.py`; target at most +{TARGET_MB} MB, output included)\n\n"
        + shown.to_markdown(index=False, floatfmt=("", "", ".0f", ".0f", ".1f"))
        + "\n"
    )
    write_results(args.output, result, markdown=md, indent=2)
    print(md)


if __name__ == "__main__":
    main()
