"""What the compiled loops (numba) cost a process: the first call, cold and from the cache.

The triangulators' hot loops are compiled by numba on their first call in a process
(``sklift.utils._compiled``); the machine code is cached, so only the first call after an
installation (or a change to a kernel's source) compiles, and later processes load it.  Each
case runs in fresh Python processes that share a new, empty ``NUMBA_CACHE_DIR``: the first
process compiles ("cold"), the second loads the cache ("warm").  Each process times
``import sklift.triangulation`` (numba's own import included), the first call and a second
call of the same work.  Writes ``benchmarks/results/compile.json`` and ``.md``.

    python benchmarks/bench_compile.py
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import pandas as pd
from _results import REPO, RESULTS, machine_info, write_results

# Each case: the set-up, then the call that is timed (its first and its second run).
CASES = {
    "DLTTriangulator.transform (DANNCE rig, 1000 points)": (
        "import bench_triangulation as bt\n"
        "p, px, c = bt.make_points(1000)\n"
        "call = bt.sklift_methods(px, c)['DLTTriangulator.transform'][0]\n"
    ),
    "OrthogonalTriangulator.transform (simulated rig, 2000 frames)": (
        "import warnings\n"
        "warnings.simplefilter('ignore')\n"
        "from sklift.datasets import simulate_calibration_session, simulate_session\n"
        "from sklift.triangulation import OrthogonalTriangulator\n"
        "calib = simulate_calibration_session(random_state=0)\n"
        "X = simulate_session(n_frames=2000, random_state=0).detections\n"
        "tri = OrthogonalTriangulator.from_calibration(calib).fit(X)\n"
        "call = lambda: tri.transform(X)\n"
    ),
}

_WORKER = """
import json, sys, time
t0 = time.perf_counter()
import sklift.triangulation
t_import = time.perf_counter() - t0
exec(sys.argv[1])
t0 = time.perf_counter()
call()
t_first = time.perf_counter() - t0
t0 = time.perf_counter()
call()
t_second = time.perf_counter() - t0
print(json.dumps({"import_s": t_import, "first_call_s": t_first, "second_call_s": t_second}))
"""


def _run(setup, cache_dir):
    env = {
        **os.environ,
        "NUMBA_CACHE_DIR": str(cache_dir),
        "PYTHONPATH": os.pathsep.join(
            [str(REPO), str(REPO / "benchmarks"), os.environ.get("PYTHONPATH", "")]
        ),
    }
    out = subprocess.run(
        [sys.executable, "-c", _WORKER, setup],
        env=env,
        capture_output=True,
        text=True,
        check=True,
        cwd=REPO,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def main():
    rows = []
    for name, setup in CASES.items():
        with tempfile.TemporaryDirectory() as cache_dir:
            for state in ("cold", "warm"):
                figures = _run(setup, Path(cache_dir))
                rows.append({"work": name, "cache": state, **figures})
                print(f"{name:64s} {state}: {figures}")
    table = pd.DataFrame(rows)
    markdown = (
        "# First calls of the compiled loops\n\n"
        "Fresh processes sharing a new NUMBA_CACHE_DIR: cold compiles, warm loads the cache. "
        "Seconds of wall time; made by `benchmarks/bench_compile.py`.\n\n"
        + table.to_markdown(index=False, floatfmt=".3f")
        + "\n"
    )
    write_results(
        RESULTS / "compile.json",
        {"rows": rows, "machine": machine_info(load_average_at_end=os.getloadavg())},
        markdown=markdown,
    )
    print(markdown)


if __name__ == "__main__":
    main()
