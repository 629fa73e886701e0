"""Before/after ratios of two ``make bench`` runs: one table from two folders of results.

Run from the repository root, after running the benchmarks once with the code before a change
(``PYTHONPATH=<copy of sklift's parent> python benchmarks/bench_<name>.py --output
<folder>/<name>.json`` for triangulation, orthogonal, memory and lifters; ``bench_compile.py
--code <copy>``) and once with this tree (``make bench``, into ``benchmarks/results/``)::

    python benchmarks/compare_runs.py BEFORE_FOLDER [AFTER_FOLDER] [--output FILE.json]

For every workload found in both runs it gives the before and after figure and their ratio,
``after / before``, oriented so that above 1 is better (throughput: after over before; memory
and time: before over after):

- ``triangulation.json``: each sklift method's points per second on the DANNCE rig and on the
  simulated rig, and its speed ratio to aniposelib 0.8 measured in the same run (a ratio
  to a peer timed alongside is robust to the machine's load: the row to trust);
- ``orthogonal.json``: ``transform``'s points per CPU second at 1e6 frames (defaults, all
  cores, the paper's method, the parallax correction);
- ``memory.json``: the peak over the input (MB) of each triangulator and input type;
- ``lifters.json``: training frames per second per configuration, and the fraction of the
  machine's matrix-multiply peak measured in the same run (robust to the load);
- ``compile.json``: the import and first-call seconds of each workload with a cold numba
  cache, a warm one, and after ``sklift warmup``.

Writes ``benchmarks/results/before_after.{json,md}`` unless ``--output`` says otherwise.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pandas as pd
from _results import RESULTS, machine_info, write_results


def _load(folder, name):
    path = Path(folder) / f"{name}.json"
    return json.loads(path.read_text()) if path.is_file() else None


def _rows_triangulation(run):
    out = {}
    for section in ("sklift", "simulated_rig"):
        for method, rec in (run.get(section) or {}).items():
            if isinstance(rec, dict) and "points_per_s" in rec:
                where = "DANNCE rig" if section == "sklift" else "simulated rig"
                out[f"{method}, {where}: points/s"] = (rec["points_per_s"], True)
    for pair, rec in (run.get("ratios") or {}).items():
        if "speed_ratio_warm" in rec:
            out[f"{pair}: speed ratio (same run)"] = (rec["speed_ratio_warm"], True)
    return out


def _rows_orthogonal(run):
    out = {}
    for config, rec in (run.get("throughput") or {}).items():
        if isinstance(rec, dict) and "transform_points_per_cpu_s" in rec:
            out[f"OrthogonalTriangulator.transform, {config}: points/CPU s"] = (
                rec["transform_points_per_cpu_s"],
                True,
            )
    return out


def _rows_memory(run):
    out = {}
    for rec in run.get("rows") or ():
        if "peak_increase_mb" in rec:
            out[f"{rec['triangulator']}, {rec['input']}: peak over input (MB)"] = (
                rec["peak_increase_mb"],
                False,
            )
    return out


def _rows_lifters(run):
    out = {}
    for name, rec in (run.get("results") or {}).items():
        if "train_frames_per_s" in rec:
            out[f"{name}: train frames/s"] = (rec["train_frames_per_s"], True)
        if "train_fraction_of_matmul_peak" in rec:
            out[f"{name}: fraction of matmul peak"] = (rec["train_fraction_of_matmul_peak"], True)
    return out


def _rows_compile(run):
    out = {}
    for rec in run.get("rows") or ():
        for field in ("import_s", "first_call_s"):
            if field in rec:
                what = field.replace("_s", "").replace("_", " ")
                out[f"{rec['work']}, {rec['cache']}: {what} (s)"] = (rec[field], False)
    return out


READERS = {
    "triangulation": _rows_triangulation,
    "orthogonal": _rows_orthogonal,
    "memory": _rows_memory,
    "lifters": _rows_lifters,
    "compile": _rows_compile,
}


def compare(before, after):
    """The rows of the table: benchmark, workload, before, after, ratio (above 1 is better)."""
    rows = []
    for name, read in READERS.items():
        b, a = _load(before, name), _load(after, name)
        if b is None or a is None:
            continue
        rb, ra = read(b), read(a)
        for key in ra:
            if key not in rb:
                continue
            (vb, higher), (va, _) = rb[key], ra[key]
            ratio = (va / vb if higher else vb / va) if va and vb else float("nan")
            rows.append(
                {"benchmark": name, "workload": key, "before": vb, "after": va, "ratio": ratio}
            )
    return rows


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("before", type=Path)
    parser.add_argument("after", type=Path, nargs="?", default=RESULTS)
    parser.add_argument("--output", type=Path, default=RESULTS / "before_after.json")
    args = parser.parse_args(argv)
    rows = compare(args.before, args.after)
    if not rows:
        raise SystemExit(f"No workload is in both {args.before} and {args.after}.")
    table = pd.DataFrame(rows)
    md = (
        f"Before ({args.before}) and after ({args.after}); ratio above 1 is better (throughput "
        "after/before, memory before/after). `python benchmarks/compare_runs.py`\n\n"
        + table.to_markdown(index=False, floatfmt=("", "", ".4g", ".4g", ".3f"))
    )
    payload = {
        "before": str(args.before),
        "after": str(args.after),
        "rows": rows,
        "machine": machine_info(),
    }
    write_results(args.output, payload, markdown=md, indent=2)
    print(md)


if __name__ == "__main__":
    main()
