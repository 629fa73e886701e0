"""The paper's Fig. 6: test error of the temporal model against its window, on the real mouse.

Sarkar et al. (2021) sweep the temporal window of the temporal convolution model and find the
lowest test error at 135 frames (2.7 s at 50 Hz), error bars the std over 10 shuffled runs.
This script runs ``sklift.model_selection.window_sweep`` (a ``GridSearchCV`` over the window)
on the bundled real mouse (``load_mouse3d``, origin github.com/talmolab/stac-mjx,
BSD-3-Clause; the 8 keypoints of ``benchmarks/paper.py``), scenario (x, y) -> z, with chunked
splits whose chunks are the same for every window (the largest window, so every window is
scored on the same test frames), and writes ``window_sweep_<mode>.json`` and
``window_sweep_<mode>.png`` (``sklift.plotting.plot_window_sweep``) under ``--out``.

    PYTHONPATH=$PWD python benchmarks/window_sweep.py --quick   # ~5 min on 2 CPU cores
    PYTHONPATH=$PWD python benchmarks/window_sweep.py --full    # paper settings (GPU)
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch

from sklift.datasets import load_mouse3d
from sklift.model_selection import PRESETS, ChunkShuffleSplit, make_lifting_data, window_sweep

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _results import RESULTS, atomic_write, machine_info, write_results  # noqa: E402
from paper import MOUSE3D_KEYPOINTS  # noqa: E402

SETTINGS = {
    # The quick sweep narrows the quick preset to 128 channels, so that window 81 fits the
    # 5-minute budget; the full sweep is the paper's (1024 channels, 150 epochs, 10 splits).
    "quick": {
        "preset": "quick",
        "windows": (1, 3, 9, 27, 81),
        "n_splits": 6,
        "params": {"channels": 128},
    },
    "full": {
        "preset": "paper",
        "windows": (1, 3, 9, 27, 81, 135, 243),
        "n_splits": 10,
        "params": {},
    },
}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--quick", dest="mode", action="store_const", const="quick")
    mode.add_argument("--full", dest="mode", action="store_const", const="full")
    parser.set_defaults(mode="quick")
    parser.add_argument("--scenario", default="xy")
    parser.add_argument("--windows", type=int, nargs="+", default=None)
    parser.add_argument(
        "--chunk-size",
        type=int,
        default=None,
        help="frames per chunk, the same for every window (default: the largest)",
    )
    parser.add_argument("--n-splits", type=int, default=None)
    parser.add_argument(
        "--n-jobs",
        type=int,
        default=None,
        help="parallel fits (default 2 for --quick, 1 for --full)",
    )
    parser.add_argument("--device", default="auto")
    parser.add_argument(
        "--preset",
        choices=sorted(PRESETS),
        default=None,
        help="override the lifter preset (e.g. 'small' for a smoke test)",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    settings = dict(SETTINGS[args.mode])
    if args.preset:
        settings["preset"] = args.preset
    if args.windows:
        settings["windows"] = tuple(args.windows)
    if args.n_splits:
        settings["n_splits"] = args.n_splits
    n_jobs = args.n_jobs or (2 if args.mode == "quick" else 1)
    params = {**settings.pop("params"), "device": args.device}
    if n_jobs > 1:
        params["num_threads"] = 1

    mouse = load_mouse3d()
    X, y = make_lifting_data(
        mouse.poses, mouse.keypoints, scenario=args.scenario, select=MOUSE3D_KEYPOINTS
    )
    t0 = time.perf_counter()
    # Chunks of the largest window by default, as window_sweep makes them for an int cv.
    cv = settings["n_splits"]
    if args.chunk_size is not None:
        cv = ChunkShuffleSplit(
            args.chunk_size, n_splits=settings["n_splits"], test_size=0.2, random_state=args.seed
        )
    sweep = window_sweep(
        X,
        y,
        windows=settings["windows"],
        cv=cv,
        preset=settings["preset"],
        random_state=args.seed,
        n_jobs=n_jobs,
        **params,
    )
    elapsed = time.perf_counter() - t0
    table = sweep.drop(columns=["chunk_size", "n_splits"])
    print(table.round(4).to_string())
    best = int(sweep["test_error_z_mean"].idxmin())
    # Every window is scored on the same splits: compare them split by split too.
    res = sweep.attrs["cv_results"]
    per_split = {
        int(next(iter(p.values()))): [
            -float(res[f"split{i}_test_z"][k]) for i in range(settings["n_splits"])
        ]
        for k, p in enumerate(res["params"])
    }
    paired = {
        w: {
            "mean_minus_best": round(float(np.mean(np.subtract(v, per_split[best]))), 4),
            "splits_worse_than_best": int(np.sum(np.subtract(v, per_split[best]) > 0)),
        }
        for w, v in per_split.items()
        if w != best
    }
    print(f"paired against window {best}: {paired}")
    print(f"best window {best}; {elapsed:.0f} s", file=sys.stderr)

    stem = f"window_sweep_{args.mode}" + (f"_{args.preset}" if args.preset else "")
    lifter = {**PRESETS[settings["preset"]]["temporal"], **params}
    lifter.pop("window")
    payload = {
        "command": " ".join(["benchmarks/window_sweep.py", *(argv or sys.argv[1:])]),
        "data": "load_mouse3d() (github.com/talmolab/stac-mjx, BSD-3-Clause), 3600 frames",
        "keypoints": MOUSE3D_KEYPOINTS,
        "scenario": args.scenario,
        "settings": {**settings, "lifter": lifter, "n_jobs": n_jobs, **params},
        "chunk_size": int(sweep["chunk_size"].iloc[0]),
        "protocol": (
            "GridSearchCV over regressor__lift__window of make_lifter('temporal'); "
            "ChunkShuffleSplit with the same chunks for every window, 80/20, chunk ids routed "
            "as groups to fit and to the scorers; MPJPE of the depth in z-units and mm, std "
            "ddof=1 over the splits; train error on the train rows in evaluation mode"
        ),
        "best_window": best,
        "wall_time_s": round(elapsed, 1),
        "machine": machine_info(
            cuda=torch.cuda.is_available(), load_average_at_end=os.getloadavg()
        ),
        "sweep": table.reset_index().to_dict(orient="records"),
        "test_error_z_per_split": per_split,
        "paired_against_best": paired,
    }
    write_results(args.out / f"{stem}.json", payload)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sklift.plotting import plot_window_sweep

    ax = plot_window_sweep(
        sweep.index.to_numpy(),
        sweep["test_error_z_mean"].to_numpy(),
        sweep["test_error_z_std"].to_numpy(),
        unit="z-units",
        label=f"temporal, {settings['preset']} preset, {lifter['channels']} channels",
    )
    ax.set_title(
        f"Real mouse, {args.scenario}: test MPJPE vs window "
        f"(chunks of {int(sweep['chunk_size'].iloc[0])}, {settings['n_splits']} splits)"
    )
    ax.legend()
    ax.figure.tight_layout()
    with atomic_write(args.out / f"{stem}.png") as tmp:
        ax.figure.savefig(tmp, dpi=120)
    plt.close(ax.figure)
    print(f"wrote {args.out / stem}.json and .png", file=sys.stderr)


if __name__ == "__main__":
    main()
