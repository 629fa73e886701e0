"""Real ``sklift`` processes: SIGTERM mid-work, and two runs racing for one new ``--out``.

These are the only bad-input cases that start real processes (a signal, two processes at
once), all in this file.  Each waits for its processes and kills any still running in a
``finally`` block, so none outlives its test; no case has a wall-clock limit.
"""

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from _inputs import inputs

REPO = Path(__file__).resolve().parents[2]


def _start(args, folder, log):
    env = dict(os.environ, PYTHONPATH=str(REPO), OMP_NUM_THREADS="1", PYTHONUNBUFFERED="1")
    with open(log, "w") as handle:
        return subprocess.Popen(
            [sys.executable, "-m", "sklift.cli", *map(str, args)],
            cwd=folder,
            env=env,
            stdout=handle,
            stderr=subprocess.STDOUT,
        )


def _stop(procs):
    """Kill the processes still running and wait for every one."""
    for proc in procs:
        if proc.poll() is None:
            proc.kill()
    for proc in procs:
        proc.wait()


def _last_said(text):
    said = re.findall(r"sklift [a-z ]+: [^\r\n]*", text)
    return said[-1] if said else text.strip().splitlines()[-1:]


@pytest.mark.parametrize(
    ("command", "out", "busy"),
    [
        pytest.param(
            ["fit", "truth3d.h5", "--preset", "small", "--epochs", "400", "--threads", "1"],
            "m.skops",
            "epoch",
            id="SIGTERM during sklift fit",
        ),
        pytest.param(
            ["demo", "--quick", "--no-figures"], "demo", "[2/", id="SIGTERM during sklift demo"
        ),
    ],
)
def test_sigterm_leaves_nothing_behind(command, out, busy, tmp_path_factory):
    bad = inputs(tmp_path_factory)
    folder, logs = bad.tmp("signal"), bad.tmp("logs")
    args = [bad.root / a if a == "truth3d.h5" else a for a in command]
    log = logs / "run.log"
    proc = _start([*args, "--out", folder / out], folder, log)
    try:
        # Signal once its work has begun, with a temporary output open.
        while proc.poll() is None and busy not in log.read_text(errors="replace"):
            time.sleep(0.1)
        time.sleep(0.5)
        proc.send_signal(signal.SIGTERM)
        code = proc.wait()
    finally:
        _stop([proc])
    text = log.read_text(errors="replace")
    left = sorted(p.name for p in folder.iterdir())
    assert code != 0, f"finished before the signal (exit 0); the folder holds {left}"
    assert not left, f"exit {code}; left {left} behind: {_last_said(text)}"
    assert code == 128 + signal.SIGTERM, f"exit {code}: {_last_said(text)}"
    assert "Traceback" not in text, text


def test_two_runs_race_for_one_new_out(tmp_path_factory):
    """Two ``sklift triangulate`` runs writing one new ``--out`` at once: one wins, one fails."""
    bad = inputs(tmp_path_factory)
    folder, logs = bad.tmp("race"), bad.tmp("logs")
    out = folder / "o.csv"
    args = ["triangulate", *bad.pairs("det_"), "--calibration", bad.root / "cal.toml"]
    procs = []
    try:
        for name in "ab":
            procs.append(_start([*args, "--out", out], folder, logs / f"{name}.log"))
        codes = [proc.wait() for proc in procs]
    finally:
        _stop(procs)
    left = [p.name for p in folder.iterdir() if p.name != out.name]
    assert not left, f"exits {codes}; left {left}"
    assert sorted(codes) == [0, 1], f"exits {codes}: both claim to have written {out.name}"
    loser = (logs / f"{'ab'[codes.index(1)]}.log").read_text(errors="replace")
    assert re.search(
        r"sklift triangulate: error: .*o\.csv.*(exists|created by another process)", loser
    ), _last_said(loser)
    from sklift.io import read_dlc

    assert read_dlc(out).shape[0] == len(bad.det)
