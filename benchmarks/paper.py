"""The paper's Table 1: four viewing scenarios x two lifters, train and test MPJPE.

Sarkar et al. (2021), Table 1: MPJPE in z-units, mean +- std over 10 shuffled 80/20 runs,
chunks of the temporal window (135) for the temporal model and single frames for the linear
one, 150 epochs, lr 1e-3 decayed 0.95 per epoch, z-scored inputs and targets.  This script runs
that protocol (``sklift.model_selection.evaluate_scenarios``) on

- ``mouse3d``: the bundled real mouse (``load_mouse3d``, origin github.com/talmolab/stac-mjx,
  BSD-3-Clause), 3600 frames, the 8 keypoints closest to the paper's body parts: Nose, Ear_L,
  Ear_R, Forepaw_L, Forepaw_R, MTP_L, MTP_R (the hind paws' metatarsophalangeal joints), Tail_0
  (tail base).  Already triangulated (several cameras, smoothed), so it stands in for the
  paper's triangulated data.
- ``simulated``: a simulated 5-camera session (8 keypoints, 50 Hz) triangulated with the
  paper's orthogonal method (``OrthogonalTriangulator.from_calibration`` on a simulated cylinder
  calibration, parallax correction on).  The lifters train on and are scored against the
  triangulated 3D, as in the paper; the error against the simulator's ground truth is reported
  too.

under two protocols: the paper's (shuffled chunks) and the blocked one (long contiguous
held-out blocks with a gap of the temporal window, ``evaluate_scenarios(protocol="blocked")``),
and writes ``paper_<preset>.json`` and ``paper_<preset>.md`` (the table with the paper's numbers
beside it) under ``--out``.  It also scores the linear model on the temporal model's chunks (a
like-for-like split), since the paper's per-frame shuffle puts every linear test frame one frame
away from train frames.

    PYTHONPATH=$PWD python benchmarks/paper.py --quick              # ~15 min on 2 CPU cores
    PYTHONPATH=$PWD python benchmarks/paper.py --full --data both   # the paper's settings (GPU)
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import torch
from _results import RESULTS, machine_info, write_results

from sklift.datasets import load_mouse3d, simulate_calibration_session, simulate_session
from sklift.model_selection import (
    PAPER_TABLE,
    PRESETS,
    ScenarioResult,
    evaluate_scenarios,
)
from sklift.triangulation import OrthogonalTriangulator

MOUSE3D_KEYPOINTS = [
    "Nose",
    "Ear_L",
    "Ear_R",
    "Forepaw_L",
    "Forepaw_R",
    "MTP_L",
    "MTP_R",
    "Tail_0",
]
SCENARIOS = ("xy", "xz", "xz45", "zy")
SCENARIO_LABELS = {"xy": "(x,y)->z", "xz": "(x,z)->y", "xz45": "(x,z)->y 45°", "zy": "(z,y)->x"}
SETTINGS = {
    # lifter preset, repeats, simulated frames
    "quick": {"preset": "quick", "n_splits": 3, "sim_frames": 4000},
    "full": {"preset": "paper", "n_splits": 10, "sim_frames": 30000},
}


def load_data(name, sim_frames, seed=0):
    """``poses, keypoints, groups, truth, notes`` of a data set."""
    if name == "mouse3d":
        mouse = load_mouse3d()
        idx = [mouse.keypoints.index(k) for k in MOUSE3D_KEYPOINTS]
        notes = {
            "source": "load_mouse3d() (github.com/talmolab/stac-mjx, BSD-3-Clause)",
            "n_frames": int(mouse.poses.shape[0]),
            "keypoints": MOUSE3D_KEYPOINTS,
        }
        return mouse.poses[:, idx], MOUSE3D_KEYPOINTS, None, None, notes
    t0 = time.perf_counter()
    session = simulate_session(n_frames=sim_frames, random_state=seed)
    calib = simulate_calibration_session(random_state=seed)
    tri = OrthogonalTriangulator.from_calibration(
        calib, parallax_correction=True, bottom_camera=calib.rig["bottom"]
    )
    result = tri.fit(session.detections).triangulate(session.detections)
    poses = result.poses
    # Frames with a missing keypoint (none with the default rig) are dropped; the runs of kept
    # frames become sequences, so no window spans a dropped frame.
    complete = np.isfinite(poses).all(axis=(1, 2))
    groups = np.cumsum(~complete)[complete]
    err = np.linalg.norm(poses - session.poses, axis=-1)[complete]
    notes = {
        "source": (
            f"simulate_session(n_frames={sim_frames}, random_state={seed}) at {session.fps:g} Hz, "
            "triangulated by OrthogonalTriangulator.from_calibration(simulate_calibration_session"
            f"(random_state={seed}), parallax_correction=True)"
        ),
        "n_frames": int(complete.sum()),
        "n_dropped_frames": int((~complete).sum()),
        "keypoints": list(session.keypoints),
        "triangulation_error_mm": {
            "median": round(float(np.median(err)), 3),
            "mean": round(float(err.mean()), 3),
            "p95": round(float(np.percentile(err, 95)), 3),
        },
        "measured_fraction": round(float(result.coverage.loc["(all)", "measured"]), 4),
        "simulate_and_triangulate_s": round(time.perf_counter() - t0, 1),
    }
    return poses[complete], list(session.keypoints), groups, session.poses[complete], notes


def depth_label_error(poses, keypoints, truth, groups):
    """MPJPE (mm) of the triangulated depth against the truth, per scenario: the label noise."""
    from sklift.lifting._data import _lifting_data

    out = {}
    for scenario in SCENARIOS:
        _, y, y_truth = _lifting_data(
            poses, keypoints, scenario, None, None, "midpoint", None, groups, truth
        )
        out[scenario] = round(float(np.abs(y.to_numpy() - y_truth.to_numpy()).mean()), 3)
    return out


def run_data(name, settings, args):
    poses, keypoints, groups, truth, notes = load_data(name, settings["sim_frames"])
    params = {"device": args.device}
    if args.n_jobs and args.n_jobs > 1:
        params["num_threads"] = 1  # one thread per process: no oversubscription
    common = dict(
        scenarios=SCENARIOS,
        preset=settings["preset"],
        n_splits=settings["n_splits"],
        random_state=args.seed,
        groups=groups,
        truth=truth,
        n_jobs=args.n_jobs,
        lifter_params=params,
    )
    t0 = time.perf_counter()
    main = evaluate_scenarios(poses, keypoints, **common)
    t_main = time.perf_counter() - t0
    window = main.protocol["chunk_size"]["temporal"]
    t0 = time.perf_counter()
    fair = evaluate_scenarios(poses, keypoints, models=("linear",), chunk_size=window, **common)
    t_fair = time.perf_counter() - t0
    label = f"Linear, chunks of {window}"
    fair.splits["model"] = label
    result = ScenarioResult(
        pd.concat([main.splits, fair.splits], ignore_index=True), protocol=main.protocol
    )
    t0 = time.perf_counter()
    blocked = evaluate_scenarios(poses, keypoints, protocol="blocked", **common)
    t_blocked = time.perf_counter() - t0
    notes["wall_time_s"] = {
        "paper_protocol": round(t_main, 1),
        "linear_on_chunks": round(t_fair, 1),
        "blocked_protocol": round(t_blocked, 1),
    }
    if truth is not None:
        notes["depth_label_error_mm"] = depth_label_error(poses, keypoints, truth, groups)
    return result, notes, label, blocked


DATA_LABELS = {"mouse3d": "real mouse", "simulated": "simulated + orthogonal"}


def protocol_table(results, units="mm"):
    """Both protocols side by side: test MPJPE per data set, scenario and model, and the ratio.

    One row per (data set, scenario); per model the paper protocol's and the blocked
    protocol's test error (mean ± std over the splits) and the ratio of their means; the
    mean-pose baseline under the blocked protocol.
    """
    col = "test_error" if units == "mm" else "test_error_z"
    digits = 2 if units == "mm" else 3
    rows = []
    for name, (paper, _, _, blocked) in results.items():
        for scenario in SCENARIOS:
            row = {"data": DATA_LABELS.get(name, name), "scenario": SCENARIO_LABELS[scenario]}
            for model in ("linear", "temporal"):
                cells = {}
                for protocol, res in (("paper", paper), ("blocked", blocked)):
                    r = res.summary.loc[(scenario, model)]
                    cells[protocol] = r[(col, "mean")]
                    row[f"{model.capitalize()} {protocol}"] = (
                        f"{r[(col, 'mean')]:.{digits}f} ± {r[(col, 'std')]:.{digits}f}"
                    )
                row[f"{model.capitalize()} blocked / paper"] = (
                    f"{cells['blocked'] / cells['paper']:.1f}x"
                )
            if units == "mm":
                base = blocked.summary.loc[scenario, ("test_error_mean_pose", "mean")].mean()
                row["mean pose, blocked"] = f"{base:.2f}"
            rows.append(row)
    return pd.DataFrame(rows).to_markdown(index=False, disable_numparse=True)


def protocol_verdicts(results):
    """Which model has the lower test error (mm) under each protocol, per data set."""
    lines = []
    for name, (paper, _, _, blocked) in results.items():
        for protocol, res in (("paper", paper), ("blocked", blocked)):
            wins = {"linear": [], "temporal": []}
            for scenario in SCENARIOS:
                e = {m: res.summary.loc[(scenario, m), ("test_error", "mean")] for m in wins}
                wins[min(e, key=e.get)].append(scenario)
            lines.append(
                f"- {DATA_LABELS.get(name, name)}, {protocol} protocol: temporal ahead in "
                f"{len(wins['temporal'])} of {len(SCENARIOS)} scenarios"
                + (f" (linear ahead in {', '.join(wins['linear'])})" if wins["linear"] else "")
            )
    return lines


def verdict(result, label):
    """Per scenario: which model has the lower test error (z-units), and by how much."""
    summary = result.summary
    splits = result.splits.set_index(["scenario", "model", "split"])["test_error_z"].sort_index()
    lines = []
    for scenario in SCENARIOS:
        (tem, tem_sd), (lin, lin_sd) = (
            summary.loc[(scenario, m), [("test_error_z", "mean"), ("test_error_z", "std")]]
            for m in ("temporal", "linear")
        )
        ahead = "temporal" if tem < lin else "LINEAR"
        within = " (within one std of the splits)" if abs(lin - tem) < max(tem_sd, lin_sd) else ""
        line = (
            f"- {scenario}: temporal {tem:.3f} vs linear {lin:.3f} (per-frame shuffle): "
            f"{ahead} ahead by {abs(lin - tem) / lin:.0%}{within}"
        )
        if (scenario, label) in summary.index:
            diff = splits.loc[(scenario, label)] - splits.loc[(scenario, "temporal")]
            line += (
                f"; linear on the same chunks {summary.loc[(scenario, label), ('test_error_z', 'mean')]:.3f}"
                f": temporal lower in {int((diff > 0).sum())} of {len(diff)} paired splits, "
                f"by {diff.mean():.3f} on average"
            )
        lines.append(line)
    return lines


def markdown(results, command, settings, n_jobs, machine, elapsed):
    preset = settings["preset"]
    lifters = PRESETS[preset]
    load = ", ".join(f"{v:.1f}" for v in machine["load_average_at_end"])
    lines = [
        f"# The paper's Table 1 with sklift (`{preset}` lifter preset)",
        "",
        f"Command: `PYTHONPATH=$PWD python {command}` (n_jobs={n_jobs}, one torch thread per "
        "job when n_jobs > 1)",
        "",
        f"Machine: {machine['platform']}, {machine['cpu_count']} CPU core(s), shared with other "
        f"jobs while this ran (load average at the end: {load}); torch {machine['torch']} on "
        f"{'CUDA' if machine['cuda'] else 'the CPU'}; total wall time {elapsed / 60:.1f} min.",
        "",
        "Protocol (`sklift.model_selection.evaluate_scenarios`, `ViewLifter` end to end): the "
        "view's 2D coordinates (bottom view: floor x, y; side views: body-frame coordinates), "
        "egocentric alignment from the 2D (tail base -> nose along +x), inputs and depth "
        "targets z-scored per feature (`PoseScaler`), errors on the lifted 3D poses, "
        f"{settings['n_splits']} shuffled 80/20 splits "
        "(`ChunkShuffleSplit`: chunks of the temporal window for the temporal model, single "
        "frames for the linear one), each repeat from new initial weights, MPJPE of the depth "
        "(mean absolute error per keypoint) in z-units (the paper's) and mm.  The nose's and "
        "tail base's lateral y, which the alignment makes zero, are exactly zero (not rounding "
        "noise that the z-scoring would blow up), so in (x,z)->y two of the eight targets are "
        "constant.",
        "",
        f"Lifters (`make_lifter(preset={preset!r})`): linear {lifters['linear']}; "
        f"temporal {lifters['temporal']}."
        + (
            " The paper: 1024 wide, window 135, 150 epochs, 10 repeats (the `--full` preset)."
            if preset != "paper"
            else ""
        )
        + (
            " The quick window (9) is the best of 1, 3, 9, 27, 81 in the quick window sweep "
            "with fixed chunks of 81 (`benchmarks/results/window_sweep_quick.json`: lower than 27 "
            "in 5 of 6 paired splits and than 1, 3 and 81 in all 6, by 0.01 to 0.03 z).  With the paper's chunks-of-the-window protocol a smaller "
            "window also gets smaller test chunks, whose frames sit closer to train frames."
            if preset == "quick"
            else ""
        ),
        "",
        "**Train** is the last epoch's training loss (dropout and batch norm in training mode), "
        "as the paper's \"Train\"; that is why the paper's train error is above its test error. "
        "The train rows predicted in evaluation mode (`train_error_z` in the JSON) are below the "
        'test error.  "Linear, chunks of w" is the linear model on the temporal model\'s splits '
        "(chunks of its window), a like-for-like comparison: the paper's per-frame shuffle puts "
        "every linear test frame one frame (20 ms) from train frames.  The paper's numbers (z-units of its own data, a 60-minute recording) are "
        "beside ours for reference; z-units depend on the spread of each data set's depths, so "
        "compare the ranking, not the values.",
        "",
    ]
    lines += [
        "## Both protocols: test MPJPE of the lifted 3D poses (mm)",
        "",
        "Paper: the paper's shuffled chunks (every test frame next to train frames). Blocked: "
        "two contiguous held-out blocks making 20 % of the frames (one where two would be "
        "shorter than 10 windows), with a gap of the temporal window on each side, new "
        "positions every repeat, the same splits for both models "
        '(`evaluate_scenarios(protocol="blocked")`).  Mean pose: every frame lifted to the '
        "training frames' mean depth, on the blocked splits.",
        "",
        protocol_table(results, "mm"),
        "",
        *protocol_verdicts(results),
        "",
        "The same in z-units:",
        "",
        protocol_table(results, "z"),
        "",
    ]
    for name, (result, notes, label, blocked) in results.items():
        lines += [f"## {name}", ""]
        lines += [
            f"Data: {notes['source']}; {notes['n_frames']} frames; keypoints "
            f"{', '.join(notes['keypoints'])}."
        ]
        if "triangulation_error_mm" in notes:
            e = notes["triangulation_error_mm"]
            lines += [
                "",
                f"Triangulation error against the simulator's truth: median {e['median']} mm, "
                f"mean {e['mean']} mm, p95 {e['p95']} mm ({notes['measured_fraction']:.0%} of the "
                "points measured, the rest filled); error of the triangulated depth per scenario "
                f'(the label noise): {notes["depth_label_error_mm"]} mm.  "vs truth" scores the '
                "same test predictions against the simulator's ground truth depth.",
            ]
        lines += [
            "",
            f"Wall time: {notes['wall_time_s']['paper_protocol']:.0f} s (paper protocol), "
            f"{notes['wall_time_s']['linear_on_chunks']:.0f} s (linear on the temporal chunks).",
            "",
            "MPJPE in z-units, mean ± std over the splits:",
            "",
            result.to_markdown(units=("z",), reference=PAPER_TABLE),
            "",
            "MPJPE in mm (test; train rows in evaluation mode):",
            "",
            result.to_markdown(units=("mm",), train="eval"),
            "",
            "Who is ahead (test, z-units):",
            "",
            *verdict(result, label),
            "",
            f"Blocked protocol ({notes['wall_time_s'].get('blocked_protocol', 0):.0f} s), "
            "MPJPE in z-units and mm (train rows in evaluation mode):",
            "",
            blocked.to_markdown(units=("z", "mm"), train="eval"),
            "",
        ]
    return "\n".join(lines)


def rerender(path, out):
    """Write the Markdown of a JSON written by this script again (after a change of layout)."""
    payload = json.loads(Path(path).read_text())
    results = {}
    for name, data in payload["data"].items():
        result = ScenarioResult(pd.DataFrame(data["splits"]), protocol=data["protocol"])
        blocked = ScenarioResult(
            pd.DataFrame(data["blocked"]["splits"]), protocol=data["blocked"]["protocol"]
        )
        results[name] = (result, data["notes"], data["linear_on_chunks_label"], blocked)
    text = markdown(
        results,
        payload["command"],
        payload["settings"],
        payload["n_jobs"],
        payload["machine"],
        payload["total_wall_time_s"],
    )
    (target,) = write_results(Path(out) / (Path(path).stem + ".json"), markdown=text)
    print(f"wrote {target}", file=sys.stderr)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--quick", dest="mode", action="store_const", const="quick")
    mode.add_argument("--full", dest="mode", action="store_const", const="full")
    parser.set_defaults(mode="quick")
    parser.add_argument("--data", choices=("mouse3d", "simulated", "both"), default="both")
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument(
        "--n-jobs",
        type=int,
        default=None,
        help="parallel fits (default 2 for --quick, 1 for --full)",
    )
    parser.add_argument("--n-splits", type=int, default=None, help="override the repeats")
    parser.add_argument("--device", default="auto")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--preset",
        choices=sorted(PRESETS),
        default=None,
        help="override the lifter preset (e.g. 'small' for a smoke test)",
    )
    parser.add_argument("--sim-frames", type=int, default=None, help="override the frames")
    parser.add_argument(
        "--from-json",
        type=Path,
        default=None,
        help="write the Markdown again from a JSON this script wrote, no fits",
    )
    args = parser.parse_args(argv)
    if args.n_jobs is None:
        args.n_jobs = 2 if args.mode == "quick" else 1
    settings = dict(SETTINGS[args.mode])
    if args.preset:
        settings["preset"] = args.preset
    if args.sim_frames:
        settings["sim_frames"] = args.sim_frames
    if args.n_splits:
        settings["n_splits"] = args.n_splits
    if args.from_json:
        rerender(args.from_json, args.out)
        return
    names = ("mouse3d", "simulated") if args.data == "both" else (args.data,)

    t0 = time.perf_counter()
    results = {}
    for name in names:
        t = time.perf_counter()
        results[name] = run_data(name, settings, args)
        print(f"{name}: {time.perf_counter() - t:.0f} s", file=sys.stderr, flush=True)
        print(results[name][0].to_markdown(units=("z",), reference=PAPER_TABLE), flush=True)
        print(results[name][3].to_markdown(units=("z", "mm"), train="eval"), flush=True)
    elapsed = time.perf_counter() - t0

    stem = f"paper_{args.mode}" if not args.preset else f"paper_{args.mode}_{args.preset}"
    command = " ".join(["benchmarks/paper.py", *(argv if argv is not None else sys.argv[1:])])
    machine = machine_info(cuda=torch.cuda.is_available(), load_average_at_end=os.getloadavg())
    payload = {
        "command": command,
        "mode": args.mode,
        "settings": settings,
        "n_jobs": args.n_jobs,
        "machine": machine,
        "total_wall_time_s": round(elapsed, 1),
        "paper_table_z": PAPER_TABLE.reset_index().to_dict(orient="records"),
        "data": {
            name: {
                "notes": notes,
                "linear_on_chunks_label": label,
                **result.to_dict(),
                "blocked": blocked.to_dict(),
            }
            for name, (result, notes, label, blocked) in results.items()
        },
    }
    text = markdown(results, command, settings, args.n_jobs, machine, elapsed)
    write_results(args.out / f"{stem}.json", payload, markdown=text)
    print(f"wrote {args.out / stem}.json and .md ({elapsed / 60:.1f} min)", file=sys.stderr)


if __name__ == "__main__":
    main()
