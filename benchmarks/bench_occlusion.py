"""Lifting with occluded keypoints: test error against the fraction of 2D keypoints missing.

The bundled real mouse (``load_mouse3d``, origin github.com/talmolab/stac-mjx, BSD-3-Clause),
its 8 keypoints of ``benchmarks/paper.py``, the bottom view (x, y) -> 3D.  A fraction (0, 10,
25, 50 %) of the 2D keypoints is hidden (NaN) over the whole recording, either at random
(each keypoint in each frame independently) or in runs of 25 frames (a paw hidden for about
half a second); the 3D targets stay complete, as triangulated from other cameras.  Two
``ViewLifter`` settings, the same temporal lifter ("quick" preset):

- ``fill``: the missing 2D keypoints are filled over time (EWMA, span 5), the lifter infers
  the depth (the paper's pipeline);
- ``mask``: ``missing="mask"``: the filled inputs plus a visibility channel per keypoint,
  the lifter infers whole keypoints, and trains on one more copy of the training frames with
  20 % of the keypoints hidden in runs of 25 frames (``keypoint_dropout=0.2``).

Test MPJPE (mm) of all keypoints' 3D poses, blocked protocol (``BlockShuffleSplit``: two
held-out blocks of 10 % of the frames each, a gap of the window on each side), mean over the
splits.  Writes ``benchmarks/results/occlusion.json`` and ``occlusion.png``.

    PYTHONPATH=$PWD python benchmarks/bench_occlusion.py           # ~4 min on 2 CPU cores
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np
from _results import RESULTS, atomic_write, machine_info, write_results

from sklift.datasets import load_mouse3d
from sklift.lifting import make_view_lifter, view_coordinates
from sklift.model_selection import BlockShuffleSplit, evaluate_lifter

KEYPOINTS = ["Nose", "Ear_L", "Ear_R", "Forepaw_L", "Forepaw_R", "MTP_L", "MTP_R", "Tail_0"]
FRACTIONS = (0.0, 0.1, 0.25, 0.5)
RUN_LENGTH = 25
SETTINGS = {
    "fill": {"missing": "fill"},
    "mask": {"missing": "mask", "keypoint_dropout": 0.2, "occlusion_length": 25},
}


def occlude(X, fraction, pattern, rng):
    """X2d with ``fraction`` of its keypoints hidden (NaN), at random or in runs."""
    V = X.to_numpy().copy().reshape(len(X), -1, 2)
    n, k = V.shape[:2]
    if pattern == "random":
        hide = rng.random((n, k)) < fraction
    else:
        # Runs of RUN_LENGTH frames starting at random frames; a start probability p hides
        # a frame with probability 1 - (1 - p) ** RUN_LENGTH, set to the fraction.
        p = 1.0 - (1.0 - fraction) ** (1.0 / RUN_LENGTH)
        starts = rng.random((n, k)) < p
        count = np.cumsum(starts, axis=0)
        lagged = np.vstack([np.zeros((RUN_LENGTH, k), dtype=count.dtype), count[:-RUN_LENGTH]])
        hide = (count - lagged) > 0
    V[hide] = np.nan
    out = X.copy()
    out.iloc[:, :] = V.reshape(n, -1)
    return out, float(hide.mean())


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n-splits", type=int, default=2)
    parser.add_argument("--n-jobs", type=int, default=2)
    parser.add_argument("--max-epochs", type=int, default=None)
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)

    mouse = load_mouse3d(return_X=True, as_frame=True)
    Y = mouse.X[[f"{k}_{c}" for k in KEYPOINTS for c in "xyz"]]
    X = view_coordinates(Y, "xy")
    params = {"num_threads": 1} if args.n_jobs > 1 else {}
    if args.max_epochs:
        params["max_epochs"] = args.max_epochs
    probe = make_view_lifter("xy", "temporal", preset="quick")
    window = probe.lifter.window
    cv = BlockShuffleSplit(args.n_splits, test_size=0.2, n_blocks=2, gap=window, random_state=0)

    rows = []
    t0 = time.perf_counter()
    conditions = [(0.0, "none")] + [(f, p) for f in FRACTIONS[1:] for p in ("random", "runs")]
    for fraction, pattern in conditions:
        rng = np.random.default_rng(0)
        Xo, hidden = (X, 0.0) if fraction == 0 else occlude(X, fraction, pattern, rng)
        for name, setting in SETTINGS.items():
            model = make_view_lifter("xy", "temporal", preset="quick", random_state=0, **params)
            # The settings its figures were measured with: no mirror copies, one fit.
            model.set_params(augment=(), calibration_fraction=0.0)
            model.set_params(**setting, random_state=0)
            t = time.perf_counter()
            result = evaluate_lifter(model, Xo, Y, cv=cv, scoring="mpjpe", n_jobs=args.n_jobs)
            test = result.splits["test_error"]
            row = {
                "fraction": fraction,
                "pattern": pattern,
                "hidden_fraction": round(hidden, 4),
                "method": name,
                "test_error_mm": round(float(test.mean()), 4),
                "test_error_std_mm": round(float(test.std(ddof=1)), 4),
                "splits_mm": [round(float(v), 4) for v in test],
                "wall_time_s": round(time.perf_counter() - t, 1),
            }
            rows.append(row)
            print(row, flush=True)
    for row in rows:
        base = next(
            r["test_error_mm"] for r in rows if r["fraction"] == 0 and r["method"] == row["method"]
        )
        row["ratio_to_none"] = round(row["test_error_mm"] / base, 3)
    payload = {
        "command": "benchmarks/bench_occlusion.py",
        "data": "load_mouse3d() (github.com/talmolab/stac-mjx, BSD-3-Clause), 3600 frames, "
        f"keypoints {KEYPOINTS}",
        "protocol": f"{cv!r}; test MPJPE (mm) of all keypoints' lifted 3D poses",
        "lifter": probe.lifter.get_params(),
        "settings": SETTINGS,
        "run_length_frames": RUN_LENGTH,
        "rows": rows,
        "machine": machine_info(load_average_at_end=os.getloadavg()),
        "total_wall_time_s": round(time.perf_counter() - t0, 1),
    }
    write_results(args.out / "occlusion.json", payload)
    figure(rows, args.out / "occlusion.png")
    print(f"wrote {args.out / 'occlusion.json'} and occlusion.png")


def figure(rows, path):
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.5, 4.2), layout="constrained")
    ax = fig.add_subplot()
    for method, color in (("fill", "tab:blue"), ("mask", "tab:orange")):
        for pattern, style in (("random", "-"), ("runs", "--")):
            pts = [
                (r["fraction"], r["test_error_mm"])
                for r in rows
                if r["method"] == method and r["pattern"] in (pattern, "none")
            ]
            pts.sort()
            ax.plot(
                [100 * f for f, _ in pts],
                [e for _, e in pts],
                style,
                marker="o",
                color=color,
                label=f"{method}, {pattern}",
            )
    ax.set_xlabel("2D keypoints missing (%)")
    ax.set_ylabel("test MPJPE, blocked protocol (mm)")
    ax.set_title("Real mouse, bottom view -> 3D: error against occlusion")
    ax.legend()
    with atomic_write(path) as tmp:
        fig.savefig(tmp, dpi=110)


if __name__ == "__main__":
    main()
