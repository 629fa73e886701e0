"""Adversarial trial of sklift (issue 15): bad inputs, faults and races against the API and CLI.

Run from the repository root::

    PYTHONPATH=$PWD .venv/bin/python benchmarks/adversarial.py [--only REGEX] [--no-processes]

Each case feeds one bad input (a huge or infinite coordinate, an out-of-range likelihood, a
broken calibration, an empty / truncated / random-bytes file, no frames, shuffled columns, a
text cell, a wrong coord name, a bad parameter, a CUDA device on a machine without one, a
pickle that runs code, an output that is an input or lies in a missing folder, a signal or a
concurrent run) to the public Python API or to the ``sklift`` command (in-process through
:func:`sklift.cli.main`, and as real processes where a process matters), and classifies what
happened:

- ``clear error``: a ValueError / TypeError / FileNotFoundError / ... raised by sklift (or by
  scikit-learn's parameter and array validation), or a CLI exit 1/2 whose last stderr line is
  ``sklift <cmd>: error: ...``, whose message names what was expected and what came (each
  case lists the words it must contain: the file, the camera, the key, the bound, ...);
- ``unclear error``: such an error whose message misses them, or a CLI one-liner that is a
  library's message (the exception was raised outside sklift);
- ``traceback``: another exception type, or one raised inside numpy / pandas / tables / h5py /
  torch / skops / json (the traceback's last frame is outside sklift), or a CLI traceback;
- ``silent``: no error but a wrong, NaN-flooded or lost result, an input modified in place, a
  temporary file left behind, or a payload that ran;
- ``ok``: handled correctly (a correct result, with the documented warning where there is one).

Writes ``benchmarks/results/adversarial.json`` (one record per case: category, name, outcome,
the message's first line, what the case did and how long it took) and
``benchmarks/results/adversarial.md`` (counts per category and outcome, then every case that
is neither a clear error nor ok).  Temporary files live in a :func:`tempfile.mkdtemp` folder,
removed at the end.  About two minutes on 2 CPU cores (tiny models, one torch thread).
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import hashlib
import io
import json
import os
import pickle
import platform
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from _results import RESULTS, git_state, write_results

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"
CASE_TIMEOUT_S = 60

OUTCOMES = ("clear error", "unclear error", "traceback", "silent", "ok")
# Exception types a user can catch and act on; anything else (KeyError, AttributeError,
# IndexError, RuntimeError, AssertionError, tables.HDF5ExtError, ...) is a traceback.
CLEAR_TYPES = (ValueError, TypeError, OSError)
# scikit-learn's parameter constraints and array validation are the uniform messages the
# project's rules ask for: an error raised there counts as raised at sklift's door.
SKLEARN_VALIDATION = (
    os.path.join("sklearn", "utils", "_param_validation.py"),
    os.path.join("sklearn", "utils", "validation.py"),
)


# ----------------------------------------------------------------------------------------------
# The harness
# ----------------------------------------------------------------------------------------------


class CaseTimeout(BaseException):
    """Raised by SIGALRM when a case runs past CASE_TIMEOUT_S (a hang)."""


@dataclass
class Verdict:
    outcome: str
    message: str


def ok(message):
    return Verdict("ok", message)


def silent(message):
    return Verdict("silent", message)


@dataclass
class Case:
    category: str
    name: str
    fn: object
    expect: tuple = ()
    what: str = ""


@dataclass
class Cli:
    """What one in-process ``sklift`` command did."""

    args: list
    code: int
    out: str
    err: str
    exc: BaseException | None = None  # the exception main turned into its one-line error
    cmd: str = ""

    def last_line(self):
        lines = [line for line in (self.err + "\n" + self.out).splitlines() if line.strip()]
        return lines[-1] if lines else ""


class CliFailed(Exception):
    """A command exited non-zero; the runner classifies its stderr."""

    def __init__(self, result):
        super().__init__(result.last_line())
        self.result = result


@dataclass
class State:
    cases: list = field(default_factory=list)
    kept: list = field(default_factory=list)
    markers: list = field(default_factory=list)
    watch: list = field(default_factory=list)
    root: Path | None = None


STATE = State()
SKLIFT_DIR = None  # set in main(), after importing sklift


def add(category, name, fn, expect=(), what=""):
    """Register a case: ``fn()`` returns a Verdict or raises."""
    STATE.cases.append(Case(category, name, fn, tuple(expect), what or fn.__doc__ or name))


def keep(obj, name="input"):
    """Remember ``obj`` and a copy of it: the runner checks it was not modified in place."""
    STATE.kept.append((name, obj, _snapshot(obj)))
    return obj


def _file_digest(path):
    path = Path(path)
    return hashlib.sha256(path.read_bytes()).hexdigest() if path.is_file() else None


def _snapshot(obj):
    if isinstance(obj, pd.DataFrame):
        return obj.copy(deep=True)
    if isinstance(obj, np.ndarray):
        return obj.copy()
    if isinstance(obj, Path):
        return _file_digest(obj)
    return copy.deepcopy(obj)


def _same(a, b):
    if isinstance(a, pd.DataFrame):
        return (
            a.shape == b.shape
            and a.columns.equals(b.columns)
            and a.index.equals(b.index)
            and a.equals(b)
        )
    if isinstance(a, np.ndarray):
        if a.shape != b.shape or a.dtype != b.dtype:
            return False
        if a.dtype.kind in "fc":
            return bool(np.array_equal(a, b, equal_nan=True))
        return bool(np.array_equal(a, b))
    try:
        return bool(a == b)
    except Exception:
        return True


def _modified():
    bad = []
    for name, obj, before in STATE.kept:
        now = _file_digest(obj) if isinstance(obj, Path) else obj
        if not _same(now, before):
            bad.append(name)
    return bad


def _short(path):
    path = str(path)
    for marker in ("site-packages" + os.sep, str(REPO) + os.sep):
        if marker in path:
            return path.split(marker, 1)[1]
    return path


def _last_frame(exc):
    tb, last = exc.__traceback__, None
    while tb is not None:
        last, tb = tb, tb.tb_next
    if last is None:
        return "?", 0
    return last.tb_frame.f_code.co_filename, last.tb_lineno


def _clear_type(exc):
    from sklift._cli._common import CommandError

    return isinstance(exc, (*CLEAR_TYPES, CommandError))


def _raised_at_door(exc):
    """Whether ``exc`` was raised by sklift's own code or scikit-learn's validation."""
    filename, _ = _last_frame(exc)
    return filename.startswith(SKLIFT_DIR) or filename.endswith(SKLEARN_VALIDATION)


def _first_line(text):
    lines = [line.strip() for line in str(text).strip().splitlines() if line.strip()]
    return lines[0] if lines else ""


def _missing_words(message, expect):
    return [pattern for pattern in expect if not re.search(pattern, message, re.IGNORECASE)]


def _classify_exception(exc, expect):
    msg = _first_line(exc) or type(exc).__name__
    filename, lineno = _last_frame(exc)
    where = f"{_short(filename)}:{lineno}"
    if isinstance(exc, CaseTimeout):
        return Verdict("traceback", f"hang: no result after {CASE_TIMEOUT_S} s")
    if not isinstance(exc, CLEAR_TYPES) or not _raised_at_door(exc):
        return Verdict("traceback", f"{type(exc).__name__}: {msg} [raised in {where}]")
    missing = _missing_words(str(exc), expect)
    if missing or len(msg) < 20:
        return Verdict("unclear error", f"{type(exc).__name__}: {msg} [lacks {missing}]")
    return Verdict("clear error", f"{type(exc).__name__}: {msg}")


def _classify_cli(result, expect):
    text = result.err + "\n" + result.out
    last = result.last_line()
    if "Traceback (most recent call last)" in text:
        return Verdict("traceback", f"exit {result.code}, traceback: {last}")
    if result.code not in (1, 2):
        return Verdict("unclear error", f"exit {result.code}: {last}")
    prefix = f"sklift {result.cmd}: error: "
    if not last.startswith(prefix):
        return Verdict("unclear error", f"exit {result.code}, no one-line error: {last!r}")
    message = last[len(prefix) :]
    exc = result.exc
    if exc is not None and (not _clear_type(exc) or not _raised_at_door(exc)):
        filename, lineno = _last_frame(exc)
        return Verdict(
            "unclear error",
            f"exit {result.code}: {last} [a library's {type(exc).__name__}, raised in "
            f"{_short(filename)}:{lineno}]",
        )
    missing = _missing_words(message, expect)
    if missing:
        return Verdict("unclear error", f"exit {result.code}: {last} [lacks {missing}]")
    return Verdict("clear error", f"exit {result.code}: {last}")


def _leftovers():
    """Temporary outputs left in the watched folders (names with ``.part``)."""
    found = []
    for folder in STATE.watch:
        for p in Path(folder).rglob("*"):
            if ".part" in p.name:
                found.append(str(p.relative_to(folder)))
    return found


def _on_alarm(signum, frame):
    raise CaseTimeout()


def run_case(c):
    STATE.kept.clear()
    STATE.markers.clear()
    before = set(_leftovers())
    start = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        signal.alarm(CASE_TIMEOUT_S)
        try:
            verdict = c.fn()
            if not isinstance(verdict, Verdict):
                verdict = Verdict("silent", f"the case returned {verdict!r}")
        except CliFailed as exc:
            verdict = _classify_cli(exc.result, c.expect)
        except (Exception, CaseTimeout, SystemExit) as exc:
            verdict = _classify_exception(exc, c.expect)
        finally:
            signal.alarm(0)
    seconds = time.perf_counter() - start
    notes = []
    modified = _modified()
    if modified:
        verdict = Verdict("silent", f"modified in place: {modified}; then {verdict.message}")
    ran = [str(m) for m in STATE.markers if Path(m).exists()]
    if ran:
        verdict = Verdict("silent", f"THE PAYLOAD RAN (wrote {ran}); then {verdict.message}")
    left = sorted(set(_leftovers()) - before)
    if left:
        verdict = Verdict("silent", f"left temporary files {left[:3]}; then {verdict.message}")
    useful = [w for w in caught if not issubclass(w.category, DeprecationWarning)]
    if useful and verdict.outcome in ("ok", "silent"):
        w = useful[0]
        notes.append(f"warned {w.category.__name__}: {_first_line(w.message)}")
    message = verdict.message + (f" ({'; '.join(notes)})" if notes else "")
    if STATE.root is not None:
        message = message.replace(str(STATE.root), "<tmp>")
    return {
        "category": c.category,
        "name": c.name,
        "outcome": verdict.outcome,
        "message": _first_line(message)[:400],
        "input": " ".join(c.what.split()),
        "seconds": round(seconds, 3),
    }


def cli(*args, cmd=None):
    """Run ``sklift args`` in-process; capture its output and the exception behind an error."""
    import sklift.cli

    args = [str(a) for a in args]
    caught = {}
    real = sklift.cli._one_line

    def spy(exc):
        caught["exc"] = exc
        return real(exc)

    sklift.cli._one_line = spy
    out, err = io.StringIO(), io.StringIO()
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = sklift.cli.main(args)
    finally:
        sklift.cli._one_line = real
    if cmd is None:
        cmd = args[0] + (f" {args[1]}" if args[0] == "calibrate" and len(args) > 1 else "")
    return Cli(args, code, out.getvalue(), err.getvalue(), caught.get("exc"), cmd)


def cli_check(*args, check=None, cmd=None):
    """Run a command: non-zero -> classified by the runner; exit 0 -> ``check(result)``."""
    result = cli(*args, cmd=cmd)
    if result.code != 0:
        raise CliFailed(result)
    if check is None:
        return silent(f"exit 0 (no error): {_first_line(result.last_line())}")
    return check(result)


def returned(result, what="a result"):
    """The verdict for a call that should have raised but returned."""
    return silent(f"no error: returned {what} {_describe(result)}")


def _describe(value):
    if isinstance(value, tuple):
        value = value[0]
    if isinstance(value, (pd.DataFrame, np.ndarray)):
        arr = np.asarray(value, dtype=float) if _numeric(value) else None
        if arr is None:
            return f"of shape {value.shape}"
        finite = np.isfinite(arr)
        big = float(np.nanmax(np.abs(arr))) if finite.any() else float("nan")
        return (
            f"of shape {arr.shape}, {100 * (1 - finite.mean()):.0f}% non-finite, max |v| {big:.3g}"
        )
    return type(value).__name__


def _numeric(value):
    try:
        np.asarray(value, dtype=float)
        return True
    except (TypeError, ValueError):
        return False


def values(x):
    return np.asarray(x, dtype=float)


def compare(got, ref, *, rows=None, bad_rows=None, bad_atol=5.0, atol=1e-6, what="result"):
    """ok if ``got`` equals ``ref`` (on ``rows``), else silent with how much it differs.

    ``bad_rows`` (the rows the corrupt value is in) must be NaN or within ``bad_atol`` of
    ``ref``; the other rows must equal it within ``atol``.
    """
    got, ref = values(got), values(ref)
    if got.shape != ref.shape:
        return silent(f"no error: {what} of shape {got.shape}, expected {ref.shape}")
    if bad_rows is not None:
        rest = compare(
            got, ref, rows=np.setdiff1d(np.arange(len(got)), bad_rows), atol=atol, what=what
        )
        if rest.outcome != "ok":
            return rest
        off = np.abs(got[bad_rows] - ref[bad_rows])
        off = off[np.isfinite(off)]
        if off.size and off.max() > bad_atol:
            return silent(
                f"no error: {what} near the corrupt value is {off.max():.3g} from the clean "
                "input's (the other rows are right)"
            )
        return rest
    if rows is not None:
        got, ref = got[rows], ref[rows]
    both = np.isfinite(got) & np.isfinite(ref)
    nan_flood = np.isfinite(ref) & ~np.isfinite(got)
    if nan_flood.mean() > 0.01:
        return silent(f"no error: {what} {100 * nan_flood.mean():.0f}% NaN where it should not be")
    extra = ~np.isfinite(ref) & np.isfinite(got)
    diff = np.abs(got - ref)[both]
    worst = float(diff.max()) if diff.size else 0.0
    problems = []
    if worst > atol:
        rows_changed = (~np.isclose(got, ref, atol=atol, equal_nan=True)).reshape(len(got), -1)
        problems.append(
            f"differs from the clean input's by up to {worst:.3g} "
            f"({int(rows_changed.any(axis=1).sum())} of the {len(got)} rows compared changed)"
        )
    if extra.any():
        problems.append(
            f"has {int(extra.sum())} values where the clean input's is NaN (points it drops)"
        )
    if problems:
        return silent(f"no error: {what} " + "; ".join(problems))
    return ok(f"{what} equals the clean input's (within {atol:g})")


def bounded(result, bound=1e4, what="result"):
    """ok if every value is finite and below ``bound``, else silent."""
    arr = values(result)
    if not np.isfinite(arr).all():
        return silent(f"no error: {what} {100 * (1 - np.isfinite(arr).mean()):.0f}% non-finite")
    big = float(np.abs(arr).max()) if arr.size else 0.0
    if big > bound:
        return silent(f"no error: {what} reaches {big:.3g}")
    return ok(f"{what} finite and bounded (max |v| {big:.3g})")


def by_names(got, ref, *, what="output"):
    """Compare two DataFrames column by column name (the input's columns were shuffled)."""
    if not isinstance(got, pd.DataFrame):
        got_v = values(got)
        if got_v.shape != ref.shape:
            return silent(f"no error: {what} of shape {got_v.shape}, expected {ref.shape}")
        if np.allclose(got_v, values(ref), equal_nan=True, atol=1e-6):
            return ok(f"{what} equals the unshuffled input's")
        return silent(f"no error: {what} (unnamed array) differs from the unshuffled input's")
    names = [str(c) for c in got.columns]
    ref_names = [str(c) for c in ref.columns]
    if set(names) != set(ref_names):
        return silent(f"no error: {what} columns {names[:4]}... are not {ref_names[:4]}...")
    got = got.copy()
    got.columns = names
    ref = ref.copy()
    ref.columns = ref_names
    g, r = values(got[ref_names]), values(ref)
    if not np.allclose(g, r, equal_nan=True, atol=1e-6):
        worst = float(np.nanmax(np.abs(g - r)))
        return silent(
            f"no error: {what} columns hold other values than their names say ({worst:.3g})"
        )
    return ok(f"{what} matches the unshuffled input's by name")


# ----------------------------------------------------------------------------------------------
# Inputs: the bundled data, written as the command's files
# ----------------------------------------------------------------------------------------------

CAMERAS = ("bottom", "side1", "side2", "side3", "side4")
SMALL = ["--preset", "small", "--epochs", "1", "--threads", "1", "--random-state", "0"]
BAD_FILES = ("empty", "truncated", "random")


class Data:
    """Everything the cases share, built once."""

    def __init__(self, root):
        from sklift.datasets import load_mouse3d, simulate_calibration_session, simulate_session
        from sklift.io import write_anipose_calibration, write_dlc
        from sklift.lifting import make_lifting_data, view_coordinates
        from sklift.triangulation import (
            DLTTriangulator,
            OrthogonalTriangulator,
            write_orthogonal_calibration,
        )

        self.root = Path(root)
        self.rng = np.random.default_rng(0)
        r = self.root
        (r / "out").mkdir()
        # A calibration recording and a session of the simulated rig.
        self.calib = simulate_calibration_session(random_state=0)
        write_dlc(self.calib.detections, {c: r / f"cal_{c}.h5" for c in CAMERAS})
        pd.DataFrame(
            np.column_stack([self.calib.floor_pixels, self.calib.floor_points[:, :2]]),
            columns=["u", "v", "x", "y"],
        ).to_csv(r / "marks.csv", index=False)
        self.session = simulate_session(n_frames=120, random_state=1)
        self.det = self.session.detections
        write_dlc(self.det, {c: r / f"det_{c}.h5" for c in CAMERAS})
        write_dlc(self.det["bottom"], r / "det_bottom.csv")
        self.keypoints = list(self.session.keypoints)
        # The orthogonal triangulator, its JSON file; the rig's cameras, their TOML.
        self.ortho = OrthogonalTriangulator.from_calibration(self.calib)
        self.ortho_ref = self.ortho.fit_transform(self.det)
        write_orthogonal_calibration(self.ortho, r / "cal.json")
        self.cal_json = json.loads((r / "cal.json").read_text())
        self.cameras = list(self.session.rig.cameras)
        write_anipose_calibration(self.cameras, r / "cal.toml")
        self.cal_toml = (r / "cal.toml").read_text()
        self.dlt = DLTTriangulator(self.cameras)
        self.dlt_ref = self.dlt.fit_transform(self.det)
        # 3D files: the simulated truth (240 frames), its x, y as a 2D bottom-view file in mm.
        sim = simulate_session(n_frames=240, random_state=2)
        self.truth = pd.DataFrame(
            sim.poses.reshape(len(sim.poses), -1),
            columns=pd.MultiIndex.from_product([sim.keypoints, ["x", "y", "z"]]),
        )
        write_dlc(self.truth, r / "truth3d.h5")
        write_dlc(self.truth, r / "truth3d.csv")
        self.truth_xy = self.truth.drop(columns="z", level=1)
        write_dlc(self.truth_xy, r / "truth_xy.csv")
        # The real mouse (github.com/talmolab/stac-mjx, BSD-3-Clause): 6 keypoints, 400 frames.
        mouse = load_mouse3d(return_X=True, as_frame=True)
        kps = ["Nose", "Ear_R", "Ear_L", "Head", "Trunk", "Tail_0"]
        self.mouse_kps = kps
        self.Y3d = (
            mouse.X[[f"{k}_{c}" for k in kps for c in "xyz"]].iloc[:400].reset_index(drop=True)
        )
        self.X2d = view_coordinates(self.Y3d, "xy")
        self.lift_X, self.lift_y = make_lifting_data(self.Y3d)
        # Reference outputs of the command, on clean inputs.
        self.model = r / "model.skops"
        self.check0(cli("fit", r / "truth3d.h5", "--out", self.model, *SMALL))
        self.check0(cli("lift", self.model, r / "truth_xy.csv", "--out", r / "ref_lift.h5"))
        self.check0(
            cli(
                "triangulate",
                *self.pairs("det_"),
                "--calibration",
                r / "cal.json",
                "--out",
                r / "ref_tri.h5",
            )
        )
        from sklift.io import read_dlc

        self.ref_lift = read_dlc(r / "ref_lift.h5")
        self.ref_tri = read_dlc(r / "ref_tri.h5")
        self._slp_files()
        import joblib

        from sklift.utils import load_model

        joblib.dump(load_model(self.model), r / "model.joblib")
        STATE.watch.append(r)

    @staticmethod
    def check0(result):
        if result.code != 0:
            raise RuntimeError(f"a clean command failed: {result.args}: {result.last_line()}")

    def pairs(self, prefix, folder=None, **replace):
        folder = self.root if folder is None else folder
        return [f"{c}={replace.get(c, folder / f'{prefix}{c}.h5')}" for c in CAMERAS]

    def _slp_files(self):
        """The session's bottom camera as a SLEAP labels file and a SLEAP analysis file."""
        import h5py
        import sleap_io as sio

        px = self.det["bottom"]
        xy = np.stack(
            [values(px.xs(c, axis=1, level=1)) for c in ("x", "y", "likelihood")], axis=-1
        )
        video = sio.Video(filename="/videos/bottom.mp4", open_backend=False)
        skeleton = sio.Skeleton(list(self.keypoints))
        labels = sio.Labels.from_numpy(
            xy[:, None],
            videos=[video],
            skeletons=skeleton,
            tracks=[sio.Track("m")],
            return_confidence=True,
        )
        sio.save_slp(labels, str(self.root / "bottom.slp"))
        with h5py.File(self.root / "bottom.analysis.h5", "w") as f:
            f["tracks"] = np.transpose(xy[:, :, :2, None], (3, 2, 1, 0))
            f["point_scores"] = np.transpose(xy[:, :, 2, None], (2, 1, 0))
            f["instance_scores"] = np.ones((1, len(xy)))
            f["track_occupancy"] = np.ones((len(xy), 1), dtype=np.uint8)
            f["track_names"] = [b"m"]
            f["node_names"] = [k.encode() for k in self.keypoints]

    # -- helpers for the cases ------------------------------------------------------------
    def tmp(self, name):
        """A fresh folder under the trial's root."""
        folder = Path(tempfile.mkdtemp(prefix=name + "_", dir=self.root / "out"))
        return folder

    def bad_file(self, src, kind, name=None):
        """A copy of ``src`` that is empty, cut in half or random bytes of the same size."""
        src = Path(src)
        data = src.read_bytes()
        if kind == "empty":
            data = b""
        elif kind == "truncated":
            data = data[: len(data) // 2]
        elif kind == "random":
            data = np.random.default_rng(7).bytes(max(len(data), 4096))
        path = self.tmp(kind) / (name or src.name)
        path.write_bytes(data)
        return path

    def write_dlc(self, df, path):
        from sklift.io import write_dlc

        write_dlc(df, path)
        return path

    def det_files(self, det, folder, cameras=CAMERAS):
        from sklift.io import write_dlc

        write_dlc(det, {c: folder / f"det_{c}.h5" for c in cameras})
        return [f"{c}={folder / f'det_{c}.h5'}" for c in cameras]

    def json_cal(self, edit, name="cal.json", text=None):
        """The calibration JSON after ``edit(dict)``; or the file ``text`` as given."""
        path = self.tmp("json") / name
        if text is None:
            cal = copy.deepcopy(self.cal_json)
            edit(cal)
            text = json.dumps(cal)
        path.write_text(text)
        return path

    def toml_cal(self, edit=None, text=None, name="cal.toml"):
        """The anipose TOML with the first ``[cam_0]`` entry edited by regex ``edit``."""
        path = self.tmp("toml") / name
        if text is None:
            text = self.cal_toml
            for pattern, repl in edit:
                text = re.sub(pattern, repl, text, count=1, flags=re.MULTILINE)
        path.write_text(text)
        return path


def xy_only(df):
    """The x, y columns of detections (a column MultiIndex, or flat names ``..._likelihood``)."""
    df = pd.DataFrame(df)
    if isinstance(df.columns, pd.MultiIndex):
        return values(df.drop(columns="likelihood", level=-1))
    return values(df[[c for c in df.columns if not str(c).endswith("likelihood")]])


def with_value(df, value, row=5, col=0):
    out = df.copy()
    out.iloc[row, col] = value
    return out


# ----------------------------------------------------------------------------------------------
# The cases
# ----------------------------------------------------------------------------------------------

HUGE = {"1e30": 1e30, "1e12": 1e12, "-1e30": -1e30, "inf": np.inf}
HUGE_WORDS = (r"1e\+?(30|12)|inf|beyond|bound|finite|large",)


def huge_cases(d):
    from sklift.lifting import ViewLifter, make_lifting_data
    from sklift.nn import LinearLifter, TemporalConvLifter
    from sklift.preprocessing import PoseScaler, align_egocentric, fill_gaps
    from sklift.triangulation import DLTTriangulator, OrthogonalTriangulator, triangulate_dlt

    def lin():
        return LinearLifter(hidden_size=8, n_blocks=1, max_epochs=1, num_threads=1, random_state=0)

    def tcn():
        return TemporalConvLifter(window=9, channels=8, max_epochs=1, num_threads=1, random_state=0)

    rows = np.r_[0:5, 6:400]
    clean_X, clean_y = d.lift_X, d.lift_y
    vl_clean = ViewLifter("xy", lin()).fit(d.X2d, d.Y3d)
    pred_clean = vl_clean.predict(d.X2d)
    lin_clean = lin().fit(clean_X, clean_y)

    for label, v in HUGE.items():

        def mld(v=v):
            """make_lifting_data(poses with one value at frame 5, Nose_x)"""
            poses = keep(with_value(d.Y3d, v))
            X, y = make_lifting_data(poses)
            ref_X, ref_y = make_lifting_data(d.Y3d)
            return compare(
                np.c_[values(X), values(y)], np.c_[values(ref_X), values(ref_y)], rows=rows
            )

        add("huge", f"make_lifting_data {label} in a pose", mld, HUGE_WORDS)

        def align(v=v):
            """align_egocentric(poses with one value at frame 5, Nose_x)"""
            poses = keep(with_value(d.Y3d, v))
            out = align_egocentric(poses, nose="Nose", tail="Tail_0", return_transform=False)
            ref = align_egocentric(d.Y3d, nose="Nose", tail="Tail_0", return_transform=False)
            return compare(out, ref, rows=rows)

        add("huge", f"align_egocentric {label} in a pose", align, HUGE_WORDS)

        def scaler(v=v):
            """PoseScaler().fit_transform(poses with one value at frame 5)"""
            X = keep(values(with_value(d.Y3d, v)))
            out = PoseScaler().fit_transform(X)
            return compare(out, PoseScaler().fit_transform(values(d.Y3d)), rows=rows)

        add("huge", f"PoseScaler {label} in X", scaler, HUGE_WORDS)

        def fill(v=v):
            """fill_gaps(X with a gap at frames 6-8 next to the value at frame 5)"""
            X = values(d.Y3d).copy()
            X[6:9, 0] = np.nan
            ref = fill_gaps(X)
            X[5, 0] = v
            keep(X)
            out = fill_gaps(X)
            # Row 5 holds the value itself; rows 6-8 are filled from it (NaN or near the clean
            # fill is right).
            rest = np.r_[0:5, 6:400]
            return compare(values(out)[rest], values(ref)[rest], bad_rows=[5, 6, 7], bad_atol=20.0)

        add("huge", f"fill_gaps {label} beside a gap", fill, HUGE_WORDS)

        def lin_y(v=v):
            """LinearLifter.fit(X, y with one value at row 5), then predict clean X"""
            y = keep(with_value(clean_y, v))
            model = lin().fit(clean_X, y)
            return compare(
                model.predict(clean_X), lin_clean.predict(clean_X), atol=5.0, what="prediction"
            )

        add("huge", f"LinearLifter.fit {label} in y", lin_y, HUGE_WORDS)

        def lin_x(v=v):
            """LinearLifter.fit(X with one value at row 5, y)"""
            X = keep(with_value(clean_X, v))
            model = lin().fit(X, clean_y)
            return compare(
                model.predict(clean_X), lin_clean.predict(clean_X), atol=5.0, what="prediction"
            )

        add("huge", f"LinearLifter.fit {label} in X", lin_x, HUGE_WORDS)

        def lin_pred(v=v):
            """fitted LinearLifter.predict(X with one value at row 5)"""
            X = keep(with_value(clean_X, v))
            out = lin_clean.predict(X)
            return compare(out, lin_clean.predict(clean_X), rows=rows, what="prediction")

        add("huge", f"LinearLifter.predict {label} in X", lin_pred, HUGE_WORDS)

        def tcn_x(v=v):
            """TemporalConvLifter.fit(X with one value at row 5, y)"""
            X = keep(with_value(clean_X, v))
            model = tcn().fit(X, clean_y)
            return bounded(model.predict(clean_X), what="prediction")

        add("huge", f"TemporalConvLifter.fit {label} in X", tcn_x, HUGE_WORDS)

        def vl_y(v=v):
            """ViewLifter('xy', tiny LinearLifter).fit(X2d, Y3d with one value at frame 5)"""
            Y = keep(with_value(d.Y3d, v, col=2))
            model = ViewLifter("xy", lin()).fit(d.X2d, Y)
            return compare(model.predict(d.X2d), pred_clean, atol=5.0, what="prediction")

        add("huge", f"ViewLifter.fit {label} in Y3d", vl_y, HUGE_WORDS)

        def vl_x(v=v):
            """fitted ViewLifter.predict(X2d with one value at frame 5)"""
            X = keep(with_value(d.X2d, v))
            return compare(vl_clean.predict(X), pred_clean, rows=rows, what="prediction")

        add("huge", f"ViewLifter.predict {label} in X2d", vl_x, HUGE_WORDS)

        for cam in ("bottom", "side1"):

            def ortho(v=v, cam=cam):
                """OrthogonalTriangulator.fit_transform(detections, one pixel x at frame 5)"""
                det = d.det.copy()
                det[(cam, "nose", "x")] = det[(cam, "nose", "x")].astype(float)
                det.loc[5, (cam, "nose", "x")] = v
                keep(det)
                out = OrthogonalTriangulator.from_calibration(d.calib).fit_transform(det)
                return compare(
                    out, d.ortho_ref, bad_rows=np.arange(2, 12), atol=1e-3, what="3D poses"
                )

            add("huge", f"OrthogonalTriangulator {label} pixel ({cam})", ortho, HUGE_WORDS)

        def dlt(v=v):
            """DLTTriangulator.fit_transform(detections, one side1 pixel x at frame 5)"""
            det = d.det.copy()
            det.loc[5, ("side1", "nose", "x")] = v
            keep(det)
            out = DLTTriangulator(d.cameras).fit_transform(det)
            return compare(out, d.dlt_ref, bad_rows=[5], atol=1e-3, what="3D poses")

        add("huge", f"DLTTriangulator {label} pixel", dlt, HUGE_WORDS)

        def dlt_fn(v=v):
            """triangulate_dlt(pixels (n_frames, n_cameras, n_keypoints, 2), one value at frame 5)"""
            pixels = np.asarray(d.session.pixels, dtype=float).copy()
            ref = triangulate_dlt(pixels, d.cameras).points
            pixels[5, 1, 0, 0] = v
            keep(pixels)
            out = triangulate_dlt(pixels, d.cameras).points
            return compare(out, ref, bad_rows=[5], atol=1e-3, what="3D points")

        add("huge", f"triangulate_dlt {label} pixel", dlt_fn, HUGE_WORDS)

    # The command line: one corrupt value in a file.
    def fit_cli(v):
        def run():
            """sklift fit on a 3D file with one value at frame 5, nose x"""
            folder = d.tmp("fit")
            path = d.write_dlc(with_value(d.truth, v), folder / "poses.h5")
            return cli_check("fit", path, "--out", folder / "m.skops", *SMALL)

        return run

    def lift_cli(v):
        def run():
            """sklift lift on a 2D mm file with one value at frame 5, nose x"""
            folder = d.tmp("lift")
            path = d.write_dlc(with_value(d.truth_xy, v), folder / "xy.csv")
            out = folder / "o.h5"

            def check(res):
                from sklift.io import read_dlc

                return compare(
                    read_dlc(out),
                    d.ref_lift,
                    bad_rows=np.arange(40),
                    bad_atol=20.0,
                    what="lifted poses",
                )

            return cli_check("lift", d.model, path, "--out", out, check=check)

        return run

    def tri_cli(v):
        def run():
            """sklift triangulate with one bottom pixel x at frame 5"""
            folder = d.tmp("tri")
            det = d.det.copy()
            det.loc[5, ("bottom", "nose", "x")] = v
            pairs = d.det_files(det, folder)
            out = folder / "o.h5"

            def check(res):
                from sklift.io import read_dlc

                return compare(
                    values(read_dlc(out)),
                    values(d.ref_tri),
                    bad_rows=np.arange(2, 12),
                    atol=1e-3,
                    what="3D file",
                )

            return cli_check(
                "triangulate",
                *pairs,
                "--calibration",
                d.root / "cal.json",
                "--out",
                out,
                check=check,
            )

        return run

    for label in ("1e30", "1e12", "inf"):
        add("huge", f"cli fit {label} in a 3D file", fit_cli(HUGE[label]), HUGE_WORDS)
        add("huge", f"cli lift {label} in a 2D file", lift_cli(HUGE[label]), HUGE_WORDS)
        add("huge", f"cli triangulate {label} pixel", tri_cli(HUGE[label]), HUGE_WORDS)

    def floor_map():
        """fit_floor_homography(pixels with one 1e30)"""
        from sklift.cameras import fit_floor_homography

        px = np.asarray(d.calib.floor_pixels, float).copy()
        px[0, 0] = 1e30
        keep(px)
        fm = fit_floor_homography(px, d.calib.floor_points[:, :2])
        ref = fit_floor_homography(d.calib.floor_pixels, d.calib.floor_points[:, :2])
        return compare(
            fm.transform(d.calib.floor_pixels),
            ref.transform(d.calib.floor_pixels),
            atol=1.0,
            what="floor map",
        )

    add("huge", "fit_floor_homography 1e30 pixel", floor_map, HUGE_WORDS)


LIK_WORDS = (r"likelihood|confidence|threshold", r"\[0, ?1\]|0 and 1|0 to 1|100|percent")


def likelihood_cases(d):
    from sklift.preprocessing import ConfidenceFilter, filter_by_confidence
    from sklift.triangulation import DLTTriangulator, OrthogonalTriangulator

    def scaled(f, cams=CAMERAS):
        det = d.det.copy()
        for c in cams:
            for k in d.keypoints:
                det[(c, k, "likelihood")] = f(det[(c, k, "likelihood")])
        return det

    variants = {
        "percent (x100)": lambda s: s * 100,
        "negative (-0.5)": lambda s: s * 0 - 0.5,
        "one cell 1.5": lambda s: s.where(s.index != 5, 1.5),
        "one cell inf": lambda s: s.where(s.index != 5, np.inf),
    }
    for label, f in variants.items():

        def ortho(f=f):
            """OrthogonalTriangulator on detections whose likelihoods are rescaled"""
            det = keep(scaled(f))
            out = OrthogonalTriangulator.from_calibration(d.calib).fit_transform(det)
            return compare(out, d.ortho_ref, atol=1e-3, what="3D poses")

        add("likelihood", f"OrthogonalTriangulator likelihood {label}", ortho, LIK_WORDS[:1])

        def dlt(f=f):
            """DLTTriangulator on detections whose likelihoods are rescaled"""
            det = keep(scaled(f))
            out = DLTTriangulator(d.cameras).fit_transform(det)
            return compare(out, d.dlt_ref, atol=1e-3, what="3D poses")

        add("likelihood", f"DLTTriangulator likelihood {label}", dlt, LIK_WORDS[:1])

    def nan_lik():
        """NaN likelihood with finite pixels (documented: weight 0, the point is missing)"""
        det = d.det.copy()
        det.loc[5, ("side1", "nose", "likelihood")] = np.nan
        keep(det)
        out = DLTTriangulator(d.cameras).fit_transform(det)
        return bounded(out[np.isfinite(out).all(axis=1)], what="3D poses")

    add("likelihood", "DLTTriangulator NaN likelihood", nan_lik, LIK_WORDS[:1])

    def conf_percent(fn):
        def run():
            """a confidence filter on detections whose likelihoods are in percent (0-100)"""
            det = keep(scaled(lambda s: s * 100))
            out = fn(det)
            ref = fn(d.det)
            return compare(xy_only(out), xy_only(ref), what="filtered x, y")

        return run

    add(
        "likelihood",
        "ConfidenceFilter percent likelihoods",
        conf_percent(
            lambda det: ConfidenceFilter().set_output(transform="pandas").fit_transform(det)
        ),
        LIK_WORDS[:1],
    )
    add(
        "likelihood",
        "filter_by_confidence percent likelihoods",
        conf_percent(lambda det: filter_by_confidence(det)),
        LIK_WORDS[:1],
    )

    for t in (1.5, -1, 95, float("nan")):
        add(
            "likelihood",
            f"ConfidenceFilter(threshold={t})",
            lambda t=t: returned(ConfidenceFilter(threshold=t).fit_transform(keep(d.det))),
            (r"threshold", r"1\.5|-1|95|nan|range|\[0, ?1\]|0 and 1"),
            "ConfidenceFilter(threshold=t).fit_transform(detections)",
        )
        add(
            "likelihood",
            f"filter_by_confidence(threshold={t})",
            lambda t=t: returned(filter_by_confidence(keep(d.det), threshold=t)),
            (r"threshold", r"1\.5|-1|95|nan|range|\[0, ?1\]|0 and 1"),
        )
    add(
        "likelihood",
        "ConfidenceFilter(threshold='0.5')",
        lambda: returned(ConfidenceFilter(threshold="0.5").fit_transform(d.det)),
        (r"threshold", r"str|float|real|number"),
    )
    for param in ("likelihood_threshold", "bottom_threshold"):
        for t in (1.5, -1):
            add(
                "likelihood",
                f"OrthogonalTriangulator({param}={t})",
                lambda param=param, t=t: returned(
                    OrthogonalTriangulator.from_calibration(d.calib, **{param: t}).fit_transform(
                        d.det
                    )
                ),
                (param, r"1\.5|-1|range|\[0, ?1\]|0 and 1"),
            )
    add(
        "likelihood",
        "DLTTriangulator(likelihood_threshold=95)",
        lambda: returned(DLTTriangulator(d.cameras, likelihood_threshold=95).fit_transform(d.det)),
        ("likelihood_threshold", r"95|range|\[0, ?1\]|0 and 1"),
    )

    def percent_file(tmpname="pct"):
        folder = d.tmp(tmpname)
        return d.det_files(scaled(lambda s: s * 100), folder)

    def read_pct():
        """read_dlc of a DeepLabCut file whose likelihoods are in percent (0-100)"""
        from sklift.io import read_dlc

        pairs = percent_file()
        path = pairs[0].split("=", 1)[1]
        return returned(read_dlc(path))

    add("likelihood", "read_dlc percent likelihoods", read_pct, (r"det_bottom", r"100|percent"))
    add(
        "likelihood",
        "cli triangulate percent likelihood files",
        lambda: cli_check(
            "triangulate",
            *percent_file(),
            "--calibration",
            d.root / "cal.json",
            "--out",
            d.tmp("o") / "o.h5",
        ),
        (r"det_bottom|bottom", r"100|percent"),
    )
    for t in ("-1", "1.5", "95", "nan"):
        add(
            "likelihood",
            f"cli triangulate --likelihood-threshold {t}",
            lambda t=t: cli_check(
                "triangulate",
                *d.pairs("det_"),
                "--calibration",
                d.root / "cal.json",
                "--likelihood-threshold",
                t,
                "--out",
                d.tmp("o") / "o.h5",
            ),
            (r"--likelihood-threshold", r"\[0, ?1\]"),
        )
    add(
        "likelihood",
        "cli lift --likelihood-threshold -1",
        lambda: cli_check(
            "lift",
            d.model,
            d.root / "truth_xy.csv",
            "--likelihood-threshold",
            "-1",
            "--out",
            d.tmp("o") / "o.h5",
        ),
        (r"--likelihood-threshold", r"\[0, ?1\]"),
    )
    add(
        "likelihood",
        "cli calibrate cylinder --likelihood-threshold 2",
        lambda: cli_check(
            "calibrate",
            "cylinder",
            *d.pairs("cal_"),
            "--heights",
            "10,40,70",
            "--floor-marks",
            d.root / "marks.csv",
            "--likelihood-threshold",
            "2",
            "--out",
            d.tmp("o") / "c.json",
        ),
        (r"--likelihood-threshold", r"\[0, ?1\]"),
    )

    def sleap_scores():
        """read_sleap of an analysis file with point scores up to 1.4 (documented: kept)"""
        import h5py

        from sklift.io import read_sleap

        path = d.tmp("slp") / "scores.analysis.h5"
        shutil.copy(d.root / "bottom.analysis.h5", path)
        with h5py.File(path, "r+") as f:
            scores = f["point_scores"][...]
            f["point_scores"][...] = scores * 1.4
        df = read_sleap(path)
        top = float(np.nanmax(values(df.xs("likelihood", axis=1, level=-1))))
        return ok(f"scores kept (max {top:.2f})") if top > 1 else silent(f"scores clipped to {top}")

    add("likelihood", "read_sleap scores above 1", sleap_scores)


def calibration_cases(d):
    from sklift.cameras import Camera, FloorHomography
    from sklift.io import read_anipose_calibration
    from sklift.triangulation import DLTTriangulator, read_orthogonal_calibration

    toml_edits = {
        "fx = 0": [(r"^matrix = \[\[1200\.0", "matrix = [[0.0")],
        "fx < 0": [(r"^matrix = \[\[1200\.0", "matrix = [[-1200.0")],
        "fx = nan": [(r"^matrix = \[\[1200\.0", "matrix = [[nan")],
        "fy = inf": [
            (
                r"^matrix = \[\[1200\.0, 0\.0, 639\.5\], \[0\.0, 1200\.0",
                "matrix = [[1200.0, 0.0, 639.5], [0.0, inf",
            )
        ],
        "matrix 2x2": [(r"^matrix = .*$", "matrix = [[1200.0, 0.0], [0.0, 1200.0]]")],
        "matrix a string": [(r"^matrix = .*$", 'matrix = "1200"')],
        "distortion nan": [(r"^distortions = \[-0\.06", "distortions = [nan")],
        "distortion a string": [(r"^distortions = .*$", 'distortions = "none"')],
        "rotation nan": [(r"^rotation = \[0\.0", "rotation = [nan")],
        "rotation 2 values": [(r"^rotation = .*$", "rotation = [0.0, 0.0]")],
        "translation missing": [(r"^translation = .*$", "")],
        "size negative": [(r"^size = \[1280", "size = [-1280")],
        "name an int": [(r'^name = "bottom"', "name = 7")],
    }
    for label, edit in toml_edits.items():

        def read_toml(edit=edit):
            """read_anipose_calibration of the rig's TOML with cam_0 edited"""
            cams = read_anipose_calibration(d.toml_cal(edit))
            return returned(cams, "cameras")

        add(
            "calibration",
            f"read_anipose_calibration {label}",
            read_toml,
            (r"cal\.toml", r"bottom|cam_0"),
        )

    for label in ("fx = 0", "fx < 0", "distortion nan"):
        edit = toml_edits[label]
        add(
            "calibration",
            f"cli triangulate --calibration TOML {label}",
            lambda edit=edit: cli_check(
                "triangulate",
                *d.pairs("det_"),
                "--calibration",
                d.toml_cal(edit),
                "--out",
                d.tmp("o") / "o.h5",
            ),
            (r"cal\.toml", r"bottom|cam_0"),
        )

    def dup():
        """an anipose TOML whose cam_1 is a copy of cam_0 (documented: a warning naming both)"""
        text = d.cal_toml
        first = text.split("[cam_1]")[0].split("[cam_0]")[1]
        block1 = "[cam_1]" + text.split("[cam_1]")[1].split("[cam_2]")[0]
        text = text.replace(block1, "[cam_1]" + first.replace('"bottom"', '"side1"'))
        with warnings.catch_warnings(record=True) as w:
            warnings.simplefilter("always")
            read_anipose_calibration(d.toml_cal(text=text))
        named = [x for x in w if "bottom" in str(x.message) and "side1" in str(x.message)]
        return ok("warned, naming both") if named else silent("no warning for a copied camera")

    add("calibration", "read_anipose_calibration duplicated camera", dup)

    cut = d.cal_toml[: len(d.cal_toml) // 3]
    add(
        "calibration",
        "read_anipose_calibration truncated TOML",
        lambda: returned(read_anipose_calibration(d.toml_cal(text=cut)), "cameras"),
        (r"cal\.toml",),
    )

    def cam(**kw):
        base = d.cameras[0]
        args = {"name": "c", "K": base.K, "dist": base.dist, "R": base.R, "t": base.t}
        args.update(kw)
        return Camera(**args)

    K0 = np.array(d.cameras[0].K, float)
    bad_cams = {
        "K fx=0": {"K": K0 * np.array([[0, 1, 1], [1, 1, 1], [1, 1, 1]])},
        "K NaN": {"K": np.full((3, 3), np.nan)},
        "R = 2 I": {"R": 2 * np.eye(3)},
        "R a reflection": {"R": np.diag([1.0, 1.0, -1.0])},
        "t NaN": {"t": np.array([np.nan, 0, 0])},
        "dist 3 values": {"dist": np.array([-0.06, 0.02, 0.001])},
        "K 2x2": {"K": np.eye(2)},
    }

    def made(camera):
        return silent(
            f"no error: a Camera with K[0] {camera.K[0].tolist()}, dist {camera.dist.tolist()}"
        )

    for label, kw in bad_cams.items():
        add(
            "calibration",
            f"Camera({label})",
            lambda kw=kw: made(cam(**kw)),
            (r"K|R|t|dist|focal|rotation|fx",),
            f"Camera(name, {label}, ...)",
        )

    add(
        "calibration",
        "DLTTriangulator(cameras=TOML fx=0).fit",
        lambda: returned(
            DLTTriangulator(str(d.toml_cal(toml_edits["fx = 0"]))).fit_transform(d.det)
        ),
        (r"cal\.toml|bottom", r"fx|focal|matrix"),
    )
    add(
        "calibration",
        "FloorHomography(H=zeros)",
        lambda: returned(FloorHomography(np.zeros((3, 3))).transform(np.ones((2, 2))), "points"),
        (r"H|homography", r"singular|invertible|zero|finite"),
    )

    def calib_heights_nan():
        """calibrate_heights(..., heights=(10, nan, 70))"""
        from sklift.cameras import calibrate_heights, fit_floor_homography

        fm = fit_floor_homography(d.calib.floor_pixels, d.calib.floor_points[:, :2])
        return returned(calibrate_heights(d.calib.detections, (10.0, np.nan, 70.0), fm))

    add("calibration", "calibrate_heights heights with NaN", calib_heights_nan, (r"height",))

    hc = "height_calibrators"
    json_edits = {
        "fx = 0 (bottom_camera)": None,  # filled below
        "floor H all zeros": lambda c: c["floor_map"].__setitem__("H", [[0] * 3] * 3),
        "floor H NaN": lambda c: c["floor_map"]["H"][0].__setitem__(0, float("nan")),
        "floor H 2x2": lambda c: c["floor_map"].__setitem__("H", [[1, 0], [0, 1]]),
        "height scale all 0": lambda c: c[hc]["side1"].__setitem__("scale", [0.0, 0.0, 0.0]),
        "height scale negative": lambda c: c[hc]["side1"].__setitem__("scale", [-1.0, 1.0, 1.0]),
        "height coef NaN": lambda c: c[hc]["side1"]["coef"].__setitem__(1, float("nan")),
        "height coef too short": lambda c: c[hc]["side1"].__setitem__("coef", [1.0, 2.0]),
        "height mean a string": lambda c: c[hc]["side1"].__setitem__("mean", "zero"),
        "powers negative": lambda c: c[hc]["side1"]["powers"][1].__setitem__(0, -1),
        'degree "two"': lambda c: c[hc]["side1"].__setitem__("degree", "two"),
        "degree 2.5": lambda c: c[hc]["side1"].__setitem__("degree", 2.5),
        "triangulator [1, 2]": lambda c: c.__setitem__("triangulator", [1, 2]),
        "triangulator likelihood_threshold 5": lambda c: c["triangulator"].__setitem__(
            "likelihood_threshold", 5
        ),
        "triangulator span -3": lambda c: c["triangulator"].__setitem__("span", -3),
        "triangulator unknown key": lambda c: c["triangulator"].__setitem__("colour", "red"),
        'version "1"': lambda c: c.__setitem__("version", "1"),
        "version 99": lambda c: c.__setitem__("version", 99),
        'format "foo"': lambda c: c.__setitem__("format", "foo"),
        "height_calibrators missing": lambda c: c.pop(hc),
        "height_calibrators empty": lambda c: c.__setitem__(hc, {}),
        "height_calibrators a list": lambda c: c.__setitem__(hc, [1, 2]),
        "bottom names no camera": lambda c: c.__setitem__("bottom", "side9"),
        "rmse_mm a string": lambda c: c["floor_map"].__setitem__("rmse_mm", "small"),
    }

    def bottom_cam_fx0(c):
        from sklift.triangulation import OrthogonalTriangulator, write_orthogonal_calibration

        tri = OrthogonalTriangulator.from_calibration(
            d.calib, parallax_correction=True, bottom_camera=d.calib.rig["bottom"]
        )
        path = d.tmp("bc") / "c.json"
        write_orthogonal_calibration(tri, path)
        full = json.loads(path.read_text())
        full["bottom_camera"]["camera"]["K"][0][0] = 0.0
        c.clear()
        c.update(full)

    json_edits["fx = 0 (bottom_camera)"] = bottom_cam_fx0
    words = {
        "floor H": (r"\bH\b|floor", r"cal\.json"),
        "height": (r"side1", r"scale|coef|mean|powers|degree"),
        "degree": (r"degree", r"side1"),
        "triangulator": (r"triangulator",),
        "version": (r"version",),
        "height_calibrators": (r"height_calibrators",),
        "bottom names": (r"side9",),
        "fx = 0": (r"bottom_camera", r"K|fx|focal"),
    }
    for label, edit in json_edits.items():
        expect = next((w for key, w in words.items() if label.startswith(key)), (r"cal\.json",))
        if label.startswith("height_calibrators"):
            expect = words["height_calibrators"]
        if label.startswith("powers"):
            expect = (r"side1", r"powers")

        def read_json(edit=edit):
            """read_orthogonal_calibration of the calibration JSON with one key edited"""
            tri = read_orthogonal_calibration(d.json_cal(edit))
            out = tri.fit_transform(d.det)
            return compare(out, d.ortho_ref, atol=1e-3, what="3D poses")

        add("calibration", f"read_orthogonal_calibration {label}", read_json, expect)

    for label in ("height scale all 0", "height coef NaN", "triangulator [1, 2]", 'degree "two"'):
        edit = json_edits[label]
        expect = next((w for key, w in words.items() if label.startswith(key)), ())

        def tri_json(edit=edit):
            """sklift triangulate --calibration <edited JSON>"""
            out = d.tmp("o") / "o.h5"

            def check(res):
                from sklift.io import read_dlc

                return compare(values(read_dlc(out)), values(d.ref_tri), atol=1e-3, what="3D file")

            return cli_check(
                "triangulate",
                *d.pairs("det_"),
                "--calibration",
                d.json_cal(edit),
                "--out",
                out,
                check=check,
            )

        add("calibration", f"cli triangulate --calibration JSON {label}", tri_json, expect)

    text = json.dumps(d.cal_json)
    for label, t in {
        "truncated JSON": text[: len(text) // 2],
        "JSON list": "[1, 2]",
        "JSON null": "null",
        "JSON with a trailing comma": text[:-1] + ",}",
    }.items():
        add(
            "calibration",
            f"read_orthogonal_calibration {label}",
            lambda t=t: returned(read_orthogonal_calibration(d.json_cal(None, text=t))),
            (r"cal\.json",),
        )
        add(
            "calibration",
            f"cli fit --calibration {label}",
            lambda t=t: cli_check(
                "fit",
                d.root / "truth3d.h5",
                "--calibration",
                d.json_cal(None, text=t),
                "--out",
                d.tmp("o") / "m.skops",
                *SMALL,
            ),
            (r"cal\.json",),
        )


def file_cases(d):
    from sklift.io import (
        read_anipose_calibration,
        read_detections,
        read_dlc,
        read_sleap,
    )
    from sklift.triangulation import read_orthogonal_calibration
    from sklift.utils import load_model

    r = d.root
    api = [
        ("read_dlc", read_dlc, r / "det_bottom.h5"),
        ("read_dlc", read_dlc, r / "det_bottom.csv"),
        ("read_detections", read_detections, r / "det_bottom.h5"),
        ("read_detections", read_detections, r / "det_bottom.csv"),
        ("read_detections", read_detections, r / "bottom.slp"),
        ("read_sleap", read_sleap, r / "bottom.slp"),
        ("read_sleap", read_sleap, r / "bottom.analysis.h5"),
        ("read_anipose_calibration", read_anipose_calibration, r / "cal.toml"),
        ("read_orthogonal_calibration", read_orthogonal_calibration, r / "cal.json"),
        ("load_model", load_model, r / "model.skops"),
        ("load_model", load_model, r / "model.joblib"),
    ]
    for kind in BAD_FILES:
        for fname, fn, src in api:

            def read(fn=fn, src=src, kind=kind):
                """a reader given an empty, half or random-bytes copy of a valid file"""
                path = d.bad_file(src, kind)
                keep(path, path.name)
                return returned(fn(path))

            add("files", f"{fname} {kind} {src.suffix}", read, (re.escape(src.name),))

    for fname, fn, suffix in [
        ("read_dlc", read_dlc, ".h5"),
        ("read_detections", read_detections, ".slp"),
        ("read_sleap", read_sleap, ".slp"),
        ("read_anipose_calibration", read_anipose_calibration, ".toml"),
        ("read_orthogonal_calibration", read_orthogonal_calibration, ".json"),
        ("load_model", load_model, ".skops"),
    ]:
        add(
            "files",
            f"{fname} a folder named *{suffix}",
            lambda fn=fn, suffix=suffix: returned(fn(_folder(d, suffix))),
            (r"folder|directory|not a file",),
        )
        add(
            "files",
            f"{fname} a missing file",
            lambda fn=fn, suffix=suffix: returned(fn(d.root / f"missing{suffix}")),
            (r"missing" + re.escape(suffix), r"not found|no such|does not exist"),
        )

    def h5_other_key():
        """read_dlc of a valid HDF5 file with one unrelated dataset"""
        import h5py

        path = d.tmp("h5") / "other.h5"
        with h5py.File(path, "w") as f:
            f["weights"] = np.zeros(3)
        return returned(read_dlc(path))

    add("files", "read_dlc HDF5 without a DataFrame", h5_other_key, (r"other\.h5",))

    def csv_no_header():
        """read_dlc of a CSV of numbers without DeepLabCut's header rows"""
        path = d.tmp("csv") / "plain.csv"
        np.savetxt(path, np.ones((5, 6)), delimiter=",")
        return returned(read_dlc(path))

    add("files", "read_dlc CSV without header rows", csv_no_header, (r"plain\.csv", r"header"))

    def csv_cut_row():
        """read_dlc of a DeepLabCut CSV whose last row is cut mid-way"""
        text = (r / "det_bottom.csv").read_text()
        path = d.tmp("csv") / "cut.csv"
        path.write_text(text[: len(text) - 40])
        return returned(read_dlc(path))

    add("files", "read_dlc CSV last row cut", csv_cut_row, (r"cut\.csv", r"row|line|truncat"))

    def sleap_nan_inf():
        """read_sleap of an analysis file with inf in its tracks"""
        import h5py

        path = d.tmp("slp") / "inf.analysis.h5"
        shutil.copy(r / "bottom.analysis.h5", path)
        with h5py.File(path, "r+") as f:
            tracks = f["tracks"][...]
            tracks[0, 0, 0, 5] = np.inf
            f["tracks"][...] = tracks
        df = read_sleap(path)
        got = df.iloc[5, 0]
        if np.isnan(got):
            return silent(
                "no error: the inf at frame 5 was read as a missing point, without a word"
            )
        return silent(f"no error: the inf at frame 5 was read as {got}")

    add("files", "read_sleap inf in tracks", sleap_nan_inf, (r"inf",))

    # The command line: a damaged copy of each input file of each command.
    def tri_det(kind, src):
        def run():
            """sklift triangulate with one camera's file damaged"""
            bad = d.bad_file(src, kind, name=f"det_bottom{src.suffix}")
            pairs = d.pairs("det_", bottom=bad)
            return cli_check(
                "triangulate", *pairs, "--calibration", r / "cal.json", "--out", d.tmp("o") / "o.h5"
            )

        return run

    def tri_cal(kind, src):
        def run():
            """sklift triangulate with the calibration damaged"""
            return cli_check(
                "triangulate",
                *d.pairs("det_"),
                "--calibration",
                d.bad_file(src, kind),
                "--out",
                d.tmp("o") / "o.h5",
            )

        return run

    def cylinder(kind, which):
        def run():
            """sklift calibrate cylinder with a damaged detection or floor-marks file"""
            marks = r / "marks.csv"
            pairs = d.pairs("cal_")
            if which == "marks":
                marks = d.bad_file(marks, kind)
            else:
                pairs = d.pairs("cal_", bottom=d.bad_file(r / "cal_bottom.h5", kind))

            def check(res):
                tail = (
                    marks.read_text(errors="replace").splitlines()[-1:]
                    if marks.stat().st_size
                    else []
                )
                return silent(f"exit 0 on a damaged floor-marks file (its last line {tail})")

            return cli_check(
                "calibrate",
                "cylinder",
                *pairs,
                "--heights",
                "10,40,70",
                "--floor-marks",
                marks,
                "--out",
                d.tmp("o") / "c.json",
                check=check,
            )

        return run

    for kind in BAD_FILES:
        for src in (r / "det_bottom.h5", r / "det_bottom.csv", r / "bottom.slp"):
            add(
                "files",
                f"cli triangulate {kind} detections {src.suffix}",
                tri_det(kind, src),
                (re.escape(f"det_bottom{src.suffix}"),),
            )
        for src in (r / "cal.json", r / "cal.toml"):
            add(
                "files",
                f"cli triangulate {kind} calibration {src.suffix}",
                tri_cal(kind, src),
                (re.escape(src.name),),
            )
        add(
            "files",
            f"cli calibrate cylinder {kind} detections",
            cylinder(kind, "det"),
            (r"cal_bottom\.h5",),
        )
        add(
            "files",
            f"cli calibrate cylinder {kind} floor marks",
            cylinder(kind, "marks"),
            (r"marks\.csv",),
        )
        add(
            "files",
            f"cli fit {kind} 3D file",
            lambda kind=kind: cli_check(
                "fit", d.bad_file(r / "truth3d.h5", kind), "--out", d.tmp("o") / "m.skops", *SMALL
            ),
            (r"truth3d\.h5",),
        )
        add(
            "files",
            f"cli fit {kind} --calibration",
            lambda kind=kind: cli_check(
                "fit",
                r / "truth3d.h5",
                "--calibration",
                d.bad_file(r / "cal.json", kind),
                "--out",
                d.tmp("o") / "m.skops",
                *SMALL,
            ),
            (r"cal\.json",),
        )
        add(
            "files",
            f"cli lift {kind} model .skops",
            lambda kind=kind: cli_check(
                "lift", d.bad_file(d.model, kind), r / "truth_xy.csv", "--out", d.tmp("o") / "o.h5"
            ),
            (r"model\.skops",),
        )
        add(
            "files",
            f"cli lift --trust-pickle {kind} .joblib",
            lambda kind=kind: cli_check(
                "lift",
                "--trust-pickle",
                d.bad_file(r / "model.joblib", kind),
                r / "truth_xy.csv",
                "--out",
                d.tmp("o") / "o.h5",
            ),
            (r"model\.joblib",),
        )
        add(
            "files",
            f"cli lift {kind} detections",
            lambda kind=kind: cli_check(
                "lift", d.model, d.bad_file(r / "truth_xy.csv", kind), "--out", d.tmp("o") / "o.h5"
            ),
            (r"truth_xy\.csv",),
        )
        add(
            "files",
            f"cli evaluate {kind} 3D file",
            lambda kind=kind: cli_check(
                "evaluate",
                d.bad_file(r / "truth3d.csv", kind),
                "--preset",
                "small",
                "--splits",
                "1",
                "--epochs",
                "1",
                "--threads",
                "1",
            ),
            (r"truth3d\.csv",),
        )

    def board(kind):
        def run():
            """sklift calibrate board with folders of unreadable images"""
            folders = []
            for cam in ("cam1", "cam2"):
                folder = d.tmp(cam) / "images"
                folder.mkdir()
                if kind != "no images":
                    for i in range(3):
                        data = b"" if kind == "empty" else np.random.default_rng(i).bytes(2048)
                        (folder / f"img{i}.png").write_bytes(data)
                folders.append(f"{cam}={folder}")
            return cli_check(
                "calibrate",
                "board",
                *folders,
                "--board",
                "9x6",
                "--square",
                "25",
                "--out",
                d.tmp("o") / "c.toml",
            )

        return run

    for kind in ("empty", "random", "no images"):
        add(
            "files",
            f"cli calibrate board {kind} image files",
            board(kind),
            (r"img0\.png|images|image",),
        )


def _folder(d, suffix):
    path = d.tmp("dir") / f"folder{suffix}"
    path.mkdir()
    return path


def frame_cases(d):
    from sklift.lifting import ViewLifter, make_lifting_data
    from sklift.nn import LinearLifter, TemporalConvLifter
    from sklift.preprocessing import (
        ConfidenceFilter,
        GapFiller,
        PoseScaler,
        align_egocentric,
        fill_gaps,
    )
    from sklift.triangulation import DLTTriangulator, OrthogonalTriangulator

    def lin():
        return LinearLifter(hidden_size=8, n_blocks=1, max_epochs=1, num_threads=1, random_state=0)

    vl = ViewLifter("xy", lin()).fit(d.X2d, d.Y3d)
    tcn = TemporalConvLifter(window=9, channels=8, max_epochs=1, num_threads=1, random_state=0)
    tcn.fit(values(d.lift_X), values(d.lift_y))
    ZERO = (r"0 frames|no frames|empty|0 sample|at least|minimum",)

    def one_frame_equal(got, ref, what):
        return compare(got, ref, what=what, atol=1e-6)

    for n in (0, 1):
        sl = slice(0, n)
        expect = ZERO if n == 0 else (r"frame|sample|at least",)

        def mld(sl=sl, n=n):
            """make_lifting_data on 0 or 1 frames"""
            X, y = make_lifting_data(d.Y3d.iloc[sl])
            if n == 0:
                return returned(X, "an empty result")
            ref_X, ref_y = make_lifting_data(d.Y3d)
            return one_frame_equal(
                np.c_[values(X), values(y)],
                np.c_[values(ref_X), values(ref_y)][:1],
                "1-frame result",
            )

        add("frames", f"make_lifting_data {n} frames", mld, expect)

        def align(sl=sl, n=n):
            """align_egocentric on 0 or 1 frames"""
            out = align_egocentric(
                d.Y3d.iloc[sl], nose="Nose", tail="Tail_0", return_transform=False
            )
            if n == 0:
                return returned(out, "an empty result")
            ref = align_egocentric(d.Y3d, nose="Nose", tail="Tail_0", return_transform=False)
            return one_frame_equal(out, values(ref)[:1], "1-frame result")

        add("frames", f"align_egocentric {n} frames", align, expect)

        def scaler(sl=sl, n=n):
            """PoseScaler().fit_transform on 0 or 1 frames"""
            out = PoseScaler().fit_transform(values(d.Y3d)[sl])
            return returned(out) if n == 0 else bounded(out, what="1-frame result")

        add("frames", f"PoseScaler {n} frames", scaler, expect)

        def fill(sl=sl, n=n):
            """fill_gaps on 0 or 1 frames"""
            out = fill_gaps(values(d.Y3d)[sl])
            return returned(out) if n == 0 else one_frame_equal(out, values(d.Y3d)[:1], "1 frame")

        add("frames", f"fill_gaps {n} frames", fill, expect)

        def gapfiller(sl=sl, n=n):
            """GapFiller().fit_transform on 0 or 1 frames"""
            out = GapFiller().fit_transform(values(d.Y3d)[sl])
            return returned(out) if n == 0 else one_frame_equal(out, values(d.Y3d)[:1], "1 frame")

        add("frames", f"GapFiller {n} frames", gapfiller, expect)

        def conf(sl=sl, n=n):
            """ConfidenceFilter().fit_transform on 0 or 1 frames of detections"""
            out = ConfidenceFilter().fit_transform(d.det.iloc[sl])
            return returned(out) if n == 0 else ok(f"1 frame: shape {np.shape(out)}")

        add("frames", f"ConfidenceFilter {n} frames", conf, expect)

        def ortho(sl=sl, n=n):
            """OrthogonalTriangulator.fit_transform on 0 or 1 frames"""
            tri = OrthogonalTriangulator.from_calibration(d.calib)
            out = tri.fit_transform(d.det.iloc[sl])
            if n == 0:
                return returned(out)
            return bounded(out[np.isfinite(out)], bound=1e3, what="1-frame poses")

        add("frames", f"OrthogonalTriangulator {n} frames", ortho, expect)

        def dlt(sl=sl, n=n):
            """DLTTriangulator.fit_transform on 0 or 1 frames"""
            out = DLTTriangulator(d.cameras).fit_transform(d.det.iloc[sl])
            if n == 0:
                return returned(out)
            return one_frame_equal(out, d.dlt_ref[:1], "1-frame poses")

        add("frames", f"DLTTriangulator {n} frames", dlt, expect)

        def lin_fit(sl=sl, n=n):
            """LinearLifter.fit on 0 or 1 frames"""
            return returned(lin().fit(values(d.lift_X)[sl], values(d.lift_y)[sl]), "a model")

        add("frames", f"LinearLifter.fit {n} frames", lin_fit, expect)

        def tcn_pred(sl=sl, n=n):
            """fitted TemporalConvLifter.predict on 0 or 1 frames"""
            out = tcn.predict(values(d.lift_X)[sl])
            if n == 0:
                return returned(out)
            return bounded(out, what="1-frame prediction")

        add("frames", f"TemporalConvLifter.predict {n} frames", tcn_pred, expect)

        def vl_fit(sl=sl, n=n):
            """ViewLifter.fit on 0 or 1 frames"""
            return returned(ViewLifter("xy", lin()).fit(d.X2d.iloc[sl], d.Y3d.iloc[sl]), "a model")

        add("frames", f"ViewLifter.fit {n} frames", vl_fit, expect)

        def vl_pred(sl=sl, n=n):
            """fitted ViewLifter.predict on 0 or 1 frames"""
            out = vl.predict(d.X2d.iloc[sl])
            if n == 0:
                shape = np.shape(out)
                return (
                    ok(f"an empty prediction of shape {shape}")
                    if shape == (0, 18)
                    else silent(f"0 frames gave shape {shape}")
                )
            return compare(out, vl.predict(d.X2d)[:1], atol=1e-4, what="1-frame prediction")

        add("frames", f"ViewLifter.predict {n} frames", vl_pred, expect)

    def all_nan_fit():
        """ViewLifter.fit on poses that are all NaN"""
        Y = d.Y3d * np.nan
        return returned(ViewLifter("xy", lin()).fit(d.X2d, Y), "a model")

    add(
        "frames",
        "ViewLifter.fit all-NaN poses",
        all_nan_fit,
        (r"NaN|missing|complete|finite|without any value",),
    )

    # Files with 0 and 1 frames through the command.
    from sklift.io import write_dlc

    def files_n(n):
        """Files of n frames, as CSV (an empty DataFrame written to .h5 holds no table)."""
        folder = d.tmp(f"f{n}")
        write_dlc(d.det.iloc[:n], {c: folder / f"det_{c}.csv" for c in CAMERAS})
        write_dlc(d.truth.iloc[:n], folder / "p3d.csv")
        write_dlc(d.truth_xy.iloc[:n], folder / "xy.csv")
        return folder

    def roundtrip_empty(suffix):
        def run():
            """write_dlc of a 0-frame DataFrame, then read_dlc of the file it wrote"""
            from sklift.io import read_dlc

            path = d.tmp("e") / f"empty{suffix}"
            write_dlc(d.truth.iloc[:0], path)
            try:
                back = read_dlc(path)
            except ValueError as exc:
                return silent(f"write_dlc wrote a file that read_dlc refuses: {_first_line(exc)}")
            return (
                ok(f"round trip: {back.shape}")
                if back.shape == (0, 24)
                else silent(f"round trip gave shape {back.shape}")
            )

        return run

    for suffix in (".h5", ".csv"):
        add(
            "frames",
            f"write_dlc 0 frames then read_dlc ({suffix})",
            roundtrip_empty(suffix),
            (r"empty", r"frame"),
        )

    for n in (0, 1):
        expect = (r"no frames|0 frames|empty|frame",)

        def tri(n=n):
            """sklift triangulate on detection files of 0 or 1 frames"""
            folder = files_n(n)
            out = folder / "o.h5"

            def check(res):
                from sklift.io import read_dlc

                got = read_dlc(out)
                if n == 0:
                    return silent(f"exit 0 on 0 frames: wrote {got.shape}")
                return ok(f"1 frame triangulated: shape {got.shape}")

            pairs = [f"{c}={folder / f'det_{c}.csv'}" for c in CAMERAS]
            return cli_check(
                "triangulate",
                *pairs,
                "--calibration",
                d.root / "cal.json",
                "--out",
                out,
                check=check,
            )

        add("frames", f"cli triangulate {n} frames", tri, expect)

        def fit(n=n):
            """sklift fit on a 3D file of 0 or 1 frames"""
            folder = files_n(n)
            return cli_check("fit", folder / "p3d.csv", "--out", folder / "m.skops", *SMALL)

        add("frames", f"cli fit {n} frames", fit, expect)

        def lift(n=n):
            """sklift lift on a 2D file of 0 or 1 frames"""
            folder = files_n(n)
            out = folder / "o.h5"

            def check(res):
                from sklift.io import read_dlc

                got = read_dlc(out)
                if n == 0:
                    return silent(f"exit 0 on 0 frames: wrote {got.shape}")
                return bounded(values(got), bound=1e3, what="1 lifted frame")

            return cli_check("lift", d.model, folder / "xy.csv", "--out", out, check=check)

        add("frames", f"cli lift {n} frames", lift, expect)

        def evaluate(n=n):
            """sklift evaluate on a 3D file of 0 or 1 frames"""
            folder = files_n(n)
            return cli_check(
                "evaluate",
                folder / "p3d.csv",
                "--preset",
                "small",
                "--splits",
                "1",
                "--epochs",
                "1",
                "--threads",
                "1",
                "--models",
                "linear",
                "--scenarios",
                "xy",
            )

        add("frames", f"cli evaluate {n} frames", evaluate, expect)

    def short_eval():
        """sklift evaluate on a 3D file of 12 frames (shorter than a split needs)"""
        folder = d.tmp("short")
        write_dlc(d.truth.iloc[:12], folder / "p3d.h5")
        return cli_check(
            "evaluate",
            folder / "p3d.h5",
            "--preset",
            "small",
            "--splits",
            "1",
            "--epochs",
            "1",
            "--threads",
            "1",
            "--scenarios",
            "xy",
        )

    add("frames", "cli evaluate 12 frames", short_eval, (r"frame",))


def column_cases(d):
    from sklearn.base import clone

    from sklift.lifting import ViewLifter, make_lifting_data
    from sklift.nn import LinearLifter
    from sklift.preprocessing import (
        ConfidenceFilter,
        EgocentricAligner,
        GapFiller,
        PoseScaler,
        ViewRotator,
        ViewSelector,
        align_egocentric,
        rotate_view,
        scale_poses,
        split_view,
    )
    from sklift.triangulation import DLTTriangulator, OrthogonalTriangulator

    Y = d.Y3d
    rng = np.random.default_rng(3)
    kp_perm = rng.permutation(len(d.mouse_kps))
    shuffles = {
        "keypoints permuted": [f"{d.mouse_kps[i]}_{c}" for i in kp_perm for c in "xyz"],
        "coords z,x,y": [f"{k}_{c}" for k in d.mouse_kps for c in "zxy"],
        "all columns shuffled": list(rng.permutation(Y.columns)),
    }
    transformers = {
        "EgocentricAligner": lambda: EgocentricAligner(nose="Nose", tail="Tail_0"),
        "ViewRotator": lambda: ViewRotator(angle=45.0),
        "ViewSelector": lambda: ViewSelector("xy"),
        "PoseScaler": lambda: PoseScaler(),
        "PoseScaler(per='axis')": lambda: PoseScaler(per="axis"),
        "GapFiller": lambda: GapFiller(),
    }
    functions = {
        "align_egocentric": lambda X: align_egocentric(
            X, nose="Nose", tail="Tail_0", return_transform=False
        ),
        "rotate_view": lambda X: rotate_view(X, 45.0),
        "split_view": lambda X: split_view(X, "xy")[0],
        "scale_poses": lambda X: scale_poses(X),
        "scale_poses(per='axis')": lambda X: scale_poses(X, per="axis"),
        "make_lifting_data": lambda X: make_lifting_data(X)[1],
    }
    WORDS = (r"order|column|feature name",)
    for sname, cols in shuffles.items():
        for tname, make in transformers.items():

            def tr(make=make, cols=cols):
                """a preprocessing transformer on a DataFrame whose columns are shuffled"""
                ref = make().set_output(transform="pandas").fit_transform(Y)
                X = keep(Y[cols])
                out = make().set_output(transform="pandas").fit_transform(X)
                return by_names(out, ref)

            add("columns", f"{tname} {sname}", tr, WORDS)
        for fname, fn in functions.items():

            def fu(fn=fn, cols=cols):
                """a preprocessing function on a DataFrame whose columns are shuffled"""
                ref = fn(Y)
                X = keep(Y[cols])
                out = fn(X)
                if not isinstance(out, pd.DataFrame) and np.shape(out) == Y.shape:
                    # An array in the input's column order: compare with the reference's
                    # columns taken in that order.
                    ref = pd.DataFrame(values(ref), columns=Y.columns)[cols]
                    out = pd.DataFrame(values(out), columns=cols)
                elif not isinstance(ref, pd.DataFrame):
                    ref = pd.DataFrame(values(ref))
                return by_names(out, ref)

            add("columns", f"{fname} {sname}", fu, WORDS)

    lin = LinearLifter(hidden_size=8, n_blocks=1, max_epochs=1, num_threads=1, random_state=0)
    vl = ViewLifter("xy", lin).fit(d.X2d, Y)
    ref_pred = vl.predict(d.X2d)
    perm_x = [f"{d.mouse_kps[i]}_{c}" for i in kp_perm for c in "xy"]
    swapped_x = [f"{k}_{c}" for k in d.mouse_kps for c in "yx"]
    for sname, cols in {"keypoints permuted": perm_x, "coords y,x": swapped_x}.items():

        def pred(cols=cols):
            """fitted ViewLifter.predict on X2d whose columns are shuffled"""
            X = keep(d.X2d[cols])
            return compare(vl.predict(X), ref_pred, what="prediction")

        add("columns", f"ViewLifter.predict {sname}", pred, WORDS)

    def vl_fit_shuffled():
        """ViewLifter.fit(X2d, Y3d with coords z,x,y)"""
        Yz = keep(Y[shuffles["coords z,x,y"]])
        model = ViewLifter("xy", clone(lin)).fit(d.X2d, Yz)
        out = model.predict(d.X2d)
        return by_names(
            pd.DataFrame(values(out), columns=model.get_feature_names_out()),
            pd.DataFrame(ref_pred, columns=vl.get_feature_names_out()),
        )

    add("columns", "ViewLifter.fit Y3d coords z,x,y", vl_fit_shuffled, WORDS)

    det_cols = list(d.det.columns)
    order = rng.permutation(len(det_cols))
    shuffled_det = d.det[[det_cols[i] for i in order]]
    conf_ref = ConfidenceFilter().set_output(transform="pandas").fit_transform(d.det)
    add(
        "columns",
        "ConfidenceFilter detections shuffled",
        lambda: by_names(
            ConfidenceFilter()
            .set_output(transform="pandas")
            .fit_transform(keep(shuffled_det.copy())),
            conf_ref,
        ),
        WORDS,
    )
    add(
        "columns",
        "OrthogonalTriangulator.transform detections shuffled",
        lambda: compare(d.ortho.transform(keep(shuffled_det.copy())), d.ortho_ref, atol=1e-6),
        WORDS,
    )
    add(
        "columns",
        "DLTTriangulator.transform detections shuffled",
        lambda: compare(d.dlt.transform(keep(shuffled_det.copy())), d.dlt_ref, atol=1e-6),
        WORDS,
    )

    def named(est, out):
        return pd.DataFrame(values(out), columns=est.get_feature_names_out())

    def fit_shuffled(make, ref_est, ref):
        def run():
            """a triangulator fitted on detections whose columns are shuffled (by name)"""
            est = make()
            out = est.fit_transform(keep(shuffled_det.copy()))
            return by_names(named(est, out), named(ref_est, ref), what="3D poses")

        return run

    add(
        "columns",
        "OrthogonalTriangulator.fit_transform detections shuffled",
        fit_shuffled(
            lambda: OrthogonalTriangulator.from_calibration(d.calib), d.ortho, d.ortho_ref
        ),
        WORDS,
    )
    add(
        "columns",
        "DLTTriangulator.fit_transform detections shuffled",
        fit_shuffled(lambda: DLTTriangulator(d.cameras), d.dlt, d.dlt_ref),
        WORDS,
    )

    def tri_cli_shuffled():
        """sklift triangulate on DeepLabCut files whose columns are shuffled"""
        folder = d.tmp("shuf")
        pairs = d.det_files(shuffled_det, folder)
        out = folder / "o.h5"

        def check(res):
            from sklift.io import read_dlc

            return by_names(read_dlc(out), d.ref_tri, what="3D file")

        return cli_check(
            "triangulate", *pairs, "--calibration", d.root / "cal.json", "--out", out, check=check
        )

    add("columns", "cli triangulate shuffled file columns", tri_cli_shuffled, WORDS)

    def lift_cli_shuffled():
        """sklift lift on a 2D file whose coords are ordered y, x"""
        folder = d.tmp("shuf")
        cols = [(k, c) for k in d.truth_xy.columns.get_level_values(0).unique() for c in "yx"]
        path = d.write_dlc(d.truth_xy[cols], folder / "yx.csv")
        out = folder / "o.h5"

        def check(res):
            from sklift.io import read_dlc

            return by_names(read_dlc(out), d.ref_lift, what="lifted file")

        return cli_check("lift", d.model, path, "--out", out, check=check)

    add("columns", "cli lift coords y,x in the file", lift_cli_shuffled, WORDS)


def string_cases(d):
    from sklift.lifting import make_lifting_data
    from sklift.nn import LinearLifter
    from sklift.preprocessing import PoseScaler
    from sklift.triangulation import DLTTriangulator, OrthogonalTriangulator

    WHERE = (r"nose|Nose|column|side1|bottom", r"abc|n/a|text|string|numer|number")

    def det_with(cell, cam="side1"):
        det = d.det.copy()
        col = (cam, "nose", "x")
        det[col] = det[col].astype(object)
        det.loc[5, col] = cell
        return det

    for cell in ("abc", "n/a", "1,5"):
        add(
            "strings",
            f"OrthogonalTriangulator string cell {cell!r}",
            lambda cell=cell: compare(
                OrthogonalTriangulator.from_calibration(d.calib).fit_transform(
                    keep(det_with(cell, "bottom"))
                ),
                d.ortho_ref,
                atol=1e-3,
                what="3D poses",
            ),
            WHERE,
        )
        add(
            "strings",
            f"DLTTriangulator string cell {cell!r}",
            lambda cell=cell: compare(
                DLTTriangulator(d.cameras).fit_transform(keep(det_with(cell))),
                d.dlt_ref,
                atol=1e-3,
                what="3D poses",
            ),
            WHERE,
        )

    def numeric_string():
        """DLTTriangulator with one cell holding the string '512.25' (a number as text)"""
        det = det_with("512.25")
        keep(det)
        out = DLTTriangulator(d.cameras).fit_transform(det)
        return bounded(out[np.isfinite(out).all(axis=1)], bound=1e3, what="3D poses")

    add("strings", "DLTTriangulator numeric string cell", numeric_string, WHERE)

    def poses_str():
        poses = d.Y3d.copy()
        poses["Nose_x"] = poses["Nose_x"].astype(object)
        poses.loc[5, "Nose_x"] = "n/a"
        return keep(poses)

    add(
        "strings",
        "make_lifting_data string cell",
        lambda: returned(make_lifting_data(poses_str())),
        WHERE,
    )
    add(
        "strings",
        "PoseScaler string cell",
        lambda: returned(PoseScaler().fit_transform(poses_str())),
        WHERE,
    )
    add(
        "strings",
        "LinearLifter.fit string cell",
        lambda: returned(
            LinearLifter(hidden_size=8, max_epochs=1, num_threads=1).fit(
                poses_str().iloc[:, :12], d.lift_y
            )
        ),
        (r"string|float|numer|number",),
    )
    add(
        "strings",
        "PoseScaler complex numbers",
        lambda: returned(PoseScaler().fit_transform(values(d.Y3d) + 1j)),
        (r"complex",),
    )

    def csv_text(cell, coord="x"):
        text_rows = (d.root / "det_bottom.csv").read_text().splitlines()
        header_n = 3
        row = text_rows[header_n + 5].split(",")
        row[1 if coord == "x" else 3] = cell
        text_rows[header_n + 5] = ",".join(row)
        path = d.tmp("csv") / "det_bottom.csv"
        path.write_text("\n".join(text_rows) + "\n")
        return path

    from sklift.io import read_dlc

    for cell in ("abc", "nan%"):
        add(
            "strings",
            f"read_dlc CSV text cell {cell!r}",
            lambda cell=cell: returned(read_dlc(csv_text(cell))),
            (r"det_bottom\.csv", r"nose|column|row"),
        )
    add(
        "strings",
        "read_dlc CSV decimal comma '\"1,5\"'",
        lambda: returned(read_dlc(csv_text('"1,5"'))),
        (r"det_bottom\.csv",),
    )

    def tri_text():
        """sklift triangulate with a text cell in the bottom camera's CSV"""
        path = csv_text("abc")
        return cli_check(
            "triangulate",
            *d.pairs("det_", bottom=path),
            "--calibration",
            d.root / "cal.json",
            "--out",
            d.tmp("o") / "o.h5",
        )

    add("strings", "cli triangulate CSV text cell", tri_text, (r"det_bottom\.csv", r"nose|column"))

    def fit_text():
        """sklift fit on a 3D CSV with a text cell"""
        lines = (d.root / "truth3d.csv").read_text().splitlines()
        row = lines[3 + 5].split(",")
        row[2] = "abc"
        lines[3 + 5] = ",".join(row)
        path = d.tmp("csv") / "p3d.csv"
        path.write_text("\n".join(lines) + "\n")
        return cli_check("fit", path, "--out", d.tmp("o") / "m.skops", *SMALL)

    add("strings", "cli fit 3D CSV text cell", fit_text, (r"p3d\.csv", r"abc|text|number|numer"))


def coord_cases(d):
    from sklift.io import read_dlc
    from sklift.triangulation import DLTTriangulator, OrthogonalTriangulator

    def renamed(new, cams=CAMERAS):
        det = d.det.copy()
        det.columns = pd.MultiIndex.from_tuples(
            [
                (c, k, new if (coord == "likelihood" and c in cams) else coord)
                for c, k, coord in det.columns
            ],
            names=det.columns.names,
        )
        return det

    for new in ("prob", "score", "confidence", "Likelihood", "lik", "pcutoff"):
        WORDS = (re.escape(new), r"likelihood")
        add(
            "coords",
            f"OrthogonalTriangulator coord {new!r} for likelihood",
            lambda new=new: compare(
                OrthogonalTriangulator.from_calibration(d.calib).fit_transform(keep(renamed(new))),
                d.ortho_ref,
                atol=1e-3,
            ),
            WORDS,
        )
        add(
            "coords",
            f"DLTTriangulator coord {new!r} for likelihood",
            lambda new=new: compare(
                DLTTriangulator(d.cameras).fit_transform(keep(renamed(new))), d.dlt_ref, atol=1e-3
            ),
            WORDS,
        )

    def upper_xy():
        """detections with coords 'X', 'Y' (upper case)"""
        det = d.det.copy()
        det.columns = pd.MultiIndex.from_tuples(
            [(c, k, coord.upper() if coord in "xy" else coord) for c, k, coord in det.columns]
        )
        keep(det)
        return compare(DLTTriangulator(d.cameras).fit_transform(det), d.dlt_ref, atol=1e-3)

    add("coords", "DLTTriangulator coords 'X', 'Y'", upper_xy, (r"'x'|x, y|coord",))

    def file_prob():
        """read_dlc of a CSV whose likelihood coord is named 'prob'"""
        text = (d.root / "det_bottom.csv").read_text().replace("likelihood", "prob")
        path = d.tmp("csv") / "prob.csv"
        path.write_text(text)
        return returned(read_dlc(path))

    add("coords", "read_dlc CSV coord 'prob'", file_prob, (r"prob\.csv", r"prob", r"likelihood"))

    def tri_prob():
        """sklift triangulate on files whose likelihood coord is named 'prob'"""
        folder = d.tmp("prob")
        pairs = d.det_files(renamed("prob"), folder)
        out = folder / "o.h5"

        def check(res):
            return compare(values(read_dlc(out)), values(d.ref_tri), atol=1e-3, what="3D file")

        return cli_check(
            "triangulate", *pairs, "--calibration", d.root / "cal.json", "--out", out, check=check
        )

    add("coords", "cli triangulate coord 'prob'", tri_prob, (r"prob", r"likelihood"))

    def fit_height():
        """sklift fit on a 3D file whose coords are x, y, height"""
        t = d.truth.copy()
        t.columns = pd.MultiIndex.from_tuples(
            [(k, "height" if c == "z" else c) for k, c in t.columns]
        )
        folder = d.tmp("h")
        path = d.write_dlc(t, folder / "p.h5")
        return cli_check("fit", path, "--out", folder / "m.skops", *SMALL)

    add("coords", "cli fit coords x, y, height", fit_height, (r"p\.h5", r"z"))

    def lift_3d_as_2d():
        """sklift lift on a 2D file that has a likelihood named 'score'"""
        t = d.truth_xy.copy()
        for k in t.columns.get_level_values(0).unique():
            t[(k, "score")] = 0.99
        t = t[
            [
                (k, c)
                for k in d.truth_xy.columns.get_level_values(0).unique()
                for c in ("x", "y", "score")
            ]
        ]
        folder = d.tmp("s")
        path = d.write_dlc(t, folder / "xy.csv")
        out = folder / "o.h5"
        return cli_check(
            "lift",
            d.model,
            path,
            "--out",
            out,
            check=lambda res: compare(
                values(read_dlc(out)), values(d.ref_lift), what="lifted file"
            ),
        )

    add("coords", "cli lift 2D file coord 'score'", lift_3d_as_2d, (r"score", r"likelihood"))


def param_cases(d):
    from sklift.lifting import ViewLifter
    from sklift.model_selection import ChunkShuffleSplit
    from sklift.nn import LinearLifter, TemporalConvLifter
    from sklift.preprocessing import (
        EgocentricAligner,
        GapFiller,
        PoseScaler,
        ViewRotator,
        align_egocentric,
    )
    from sklift.triangulation import (
        DLTTriangulator,
        OrthogonalTriangulator,
        triangulate_dlt,
        triangulate_orthogonal,
    )

    X, y = values(d.lift_X), values(d.lift_y)
    est = {
        "DLTTriangulator(n_jobs=0)": lambda: DLTTriangulator(d.cameras, n_jobs=0).fit_transform(
            d.det
        ),
        "OrthogonalTriangulator(n_jobs=0)": lambda: OrthogonalTriangulator.from_calibration(
            d.calib, n_jobs=0
        ).fit_transform(d.det),
        "triangulate_dlt(n_jobs=0)": lambda: triangulate_dlt(
            np.zeros((5, 10, 2)) + 500, d.cameras, n_jobs=0
        ),
        "triangulate_orthogonal(n_jobs=0)": lambda: triangulate_orthogonal(
            d.det, d.ortho.floor_map, d.ortho.height_calibrators, n_jobs=0
        ),
        "DLTTriangulator(n_jobs=True)": lambda: DLTTriangulator(
            d.cameras, n_jobs=True
        ).fit_transform(d.det),
        "DLTTriangulator(min_cameras=1)": lambda: DLTTriangulator(
            d.cameras, min_cameras=1
        ).fit_transform(d.det),
        "LinearLifter(num_threads=0)": lambda: LinearLifter(num_threads=0, max_epochs=1).fit(X, y),
        "LinearLifter(max_epochs=0)": lambda: LinearLifter(max_epochs=0, hidden_size=8).fit(X, y),
        "LinearLifter(batch_size=0)": lambda: LinearLifter(
            batch_size=0, hidden_size=8, max_epochs=1
        ).fit(X, y),
        "LinearLifter(hidden_size=0)": lambda: LinearLifter(hidden_size=0, max_epochs=1).fit(X, y),
        "LinearLifter(dropout=1.5)": lambda: LinearLifter(
            dropout=1.5, hidden_size=8, max_epochs=1
        ).fit(X, y),
        "LinearLifter(lr=-1)": lambda: LinearLifter(lr=-1.0, hidden_size=8, max_epochs=1).fit(X, y),
        "LinearLifter(hidden_size=8.5)": lambda: LinearLifter(hidden_size=8.5, max_epochs=1).fit(
            X, y
        ),
        "TemporalConvLifter(window=4)": lambda: TemporalConvLifter(
            window=4, channels=8, max_epochs=1
        ).fit(X, y),
        "TemporalConvLifter(window=0)": lambda: TemporalConvLifter(
            window=0, channels=8, max_epochs=1
        ).fit(X, y),
        "TemporalConvLifter(channels=0)": lambda: TemporalConvLifter(
            window=9, channels=0, max_epochs=1
        ).fit(X, y),
        "TemporalConvLifter(filter_widths=(3, 0))": lambda: TemporalConvLifter(
            filter_widths=(3, 0), channels=8, max_epochs=1
        ).fit(X, y),
        "LinearLifter y of 5 rows": lambda: LinearLifter(
            hidden_size=8, max_epochs=1, num_threads=1
        ).fit(X, y[:5]),
        "GapFiller(span=0)": lambda: GapFiller(span=0).fit_transform(X),
        "GapFiller(max_gap=-1)": lambda: GapFiller(max_gap=-1).fit_transform(X),
        "GapFiller(method='magic')": lambda: GapFiller(method="magic").fit_transform(X),
        "PoseScaler(n_dims=0)": lambda: PoseScaler(n_dims=0).fit_transform(X),
        "PoseScaler(per='frame')": lambda: PoseScaler(per="frame").fit_transform(X),
        "ViewRotator(angle=nan)": lambda: ViewRotator(angle=float("nan")).fit_transform(d.Y3d),
        "ViewRotator(axis='w')": lambda: ViewRotator(axis="w").fit_transform(d.Y3d),
        "EgocentricAligner(nose=tail)": lambda: EgocentricAligner(
            nose="Nose", tail="Nose"
        ).fit_transform(d.Y3d),
        "align_egocentric(nose=0, tail=0)": lambda: align_egocentric(values(d.Y3d), nose=0, tail=0),
        "EgocentricAligner(nose='Snout')": lambda: EgocentricAligner(
            nose="Snout", tail="Tail_0"
        ).fit_transform(d.Y3d),
        "ViewLifter(view='ab')": lambda: ViewLifter("ab").fit(d.X2d, d.Y3d),
        "ViewLifter(lifter=PoseScaler())": lambda: ViewLifter("xy", PoseScaler()).fit(d.X2d, d.Y3d),
        "ViewLifter X2d of 3 columns": lambda: ViewLifter(
            "xy", LinearLifter(hidden_size=8, max_epochs=1, num_threads=1)
        ).fit(values(d.X2d)[:, :3], d.Y3d),
        "ChunkShuffleSplit(chunk_size=0)": lambda: list(ChunkShuffleSplit(chunk_size=0).split(X)),
        "ChunkShuffleSplit(test_size=1.5)": lambda: list(
            ChunkShuffleSplit(chunk_size=10, test_size=1.5).split(X)
        ),
        "ChunkShuffleSplit(n_splits=0)": lambda: list(
            ChunkShuffleSplit(chunk_size=10, n_splits=0).split(X)
        ),
    }
    for name, fn in est.items():
        param = re.split(r"[(=]", name.split("(", 1)[-1])[0] if "(" in name else ""
        expect = (re.escape(param),) if param and "=" in name else ()
        add("params", name, lambda fn=fn: returned(fn()), expect, f"{name}: fit or call it")

    def one_d_y():
        """LinearLifter.fit(X, 1-D y): must equal the fit on y as one column"""

        def make():
            return LinearLifter(hidden_size=8, max_epochs=1, num_threads=1, random_state=0)

        flat = make().fit(X, y[:, 0]).predict(X)
        column = make().fit(X, y[:, :1]).predict(X)
        return compare(np.reshape(flat, (len(X), -1)), column, atol=1e-5, what="prediction")

    add("params", "LinearLifter 1-D y", one_d_y, (r"y",))

    def cli_param(name, args, expect):
        add("params", name, lambda: cli_check(*args), expect, "sklift " + " ".join(map(str, args)))

    tri = ["triangulate", *d.pairs("det_"), "--calibration", d.root / "cal.toml"]
    cli_param(
        "cli triangulate --jobs 0",
        [*tri, "--jobs", "0", "--out", d.root / "out" / "j.h5"],
        (r"--jobs",),
    )
    fit = ["fit", d.root / "truth3d.h5", "--out", d.root / "out" / "m.skops"]
    for opt, value in (
        ("--epochs", "0"),
        ("--window", "4"),
        ("--threads", "0"),
        ("--batch-size", "0"),
        ("--channels", "-1"),
        ("--window", "nine"),
    ):
        expect = (r"window",) if opt == "--window" else (opt,)
        cli_param(f"cli fit {opt} {value}", [*fit, "--preset", "small", opt, value], expect)
    cli_param(
        "cli fit --hidden 0 --model linear",
        [*fit, "--preset", "small", "--model", "linear", "--hidden", "0"],
        (r"--hidden",),
    )
    cli_param(
        "cli fit --nose tailbase --tail tailbase",
        [*fit, *SMALL, "--nose", "tailbase", "--tail", "tailbase"],
        (r"nose|tail",),
    )
    cli_param(
        "cli fit --keypoints nose,nose", [*fit, *SMALL, "--keypoints", "nose,nose"], (r"nose",)
    )
    cli_param(
        "cli evaluate --splits 0",
        ["evaluate", d.root / "truth3d.h5", "--preset", "small", "--splits", "0"],
        (r"--splits",),
    )
    cli_param(
        "cli calibrate cylinder --degree two",
        [
            "calibrate",
            "cylinder",
            *d.pairs("cal_"),
            "--heights",
            "10,40,70",
            "--floor-marks",
            d.root / "marks.csv",
            "--degree",
            "two",
            "--out",
            d.root / "out" / "c.json",
        ],
        (r"--degree",),
    )
    cli_param(
        "cli calibrate cylinder --heights 10,40 (3 markers)",
        [
            "calibrate",
            "cylinder",
            *d.pairs("cal_"),
            "--heights",
            "10,40",
            "--floor-marks",
            d.root / "marks.csv",
            "--out",
            d.root / "out" / "c.json",
        ],
        (r"--heights|height", r"marker"),
    )
    cli_param(
        "cli calibrate cylinder --heights 10,nan,70",
        [
            "calibrate",
            "cylinder",
            *d.pairs("cal_"),
            "--heights",
            "10,nan,70",
            "--floor-marks",
            d.root / "marks.csv",
            "--out",
            d.root / "out" / "c.json",
        ],
        (r"--heights|height", r"nan|finite"),
    )
    cli_param(
        "cli triangulate camera given twice",
        [
            "triangulate",
            *d.pairs("det_"),
            f"bottom={d.root / 'det_bottom.h5'}",
            "--calibration",
            d.root / "cal.json",
            "--out",
            d.root / "out" / "t.h5",
        ],
        (r"bottom", r"twice"),
    )
    cli_param(
        "cli triangulate --cameras unknown",
        [*tri, "--cameras", "bottom,nope", "--out", d.root / "out" / "t2.h5"],
        (r"nope",),
    )
    cli_param(
        "cli triangulate --side-tolerance -5",
        [
            "triangulate",
            *d.pairs("det_"),
            "--calibration",
            d.root / "cal.json",
            "--side-tolerance",
            "-5",
            "--out",
            d.root / "out" / "t3.h5",
        ],
        (r"--side-tolerance",),
    )
    cli_param(
        "cli triangulate --reject-views 0",
        [*tri, "--reject-views", "0", "--out", d.root / "out" / "t4.h5"],
        (r"--reject-views",),
    )


def device_cases(d):
    import torch

    from sklift.lifting import ViewLifter
    from sklift.nn import LinearLifter, TemporalConvLifter
    from sklift.utils import load_model, save_model

    X, y = values(d.lift_X), values(d.lift_y)
    has_cuda = torch.cuda.is_available()
    WORDS = (r"cuda|CUDA", r"not available|no CUDA|without|unavailable")

    def expect_error(fn):
        def run():
            out = fn()
            if has_cuda:
                return ok("CUDA is available here: it trained")
            return returned(out, "a model")

        return run

    add(
        "device",
        "LinearLifter(device='cuda').fit",
        expect_error(lambda: LinearLifter(hidden_size=8, max_epochs=1, device="cuda").fit(X, y)),
        WORDS,
    )
    add(
        "device",
        "TemporalConvLifter(device='cuda:3').fit",
        expect_error(
            lambda: TemporalConvLifter(window=9, channels=8, max_epochs=1, device="cuda:3").fit(
                X, y
            )
        ),
        (r"cuda",),
    )
    add(
        "device",
        "ViewLifter(LinearLifter(device='cuda')).fit",
        expect_error(
            lambda: ViewLifter("xy", LinearLifter(hidden_size=8, max_epochs=1, device="cuda")).fit(
                d.X2d, d.Y3d
            )
        ),
        WORDS,
    )
    add(
        "device",
        "LinearLifter(device='tpu').fit",
        lambda: returned(LinearLifter(hidden_size=8, max_epochs=1, device="tpu").fit(X, y)),
        (r"device", r"tpu"),
    )
    add(
        "device",
        "LinearLifter(device=3).fit",
        lambda: returned(LinearLifter(hidden_size=8, max_epochs=1, device=3).fit(X, y)),
        (r"device",),
    )
    fit = ["fit", d.root / "truth3d.h5", *SMALL]
    add(
        "device",
        "cli fit --device cuda",
        lambda: (
            ok("CUDA available")
            if has_cuda
            else cli_check(*fit, "--device", "cuda", "--out", d.tmp("o") / "m.skops")
        ),
        WORDS,
    )
    add(
        "device",
        "cli fit --device gpu",
        lambda: cli_check(*fit, "--device", "gpu", "--out", d.tmp("o") / "m.skops"),
        (r"--device|device", r"gpu"),
    )

    def saved_on_cuda():
        """a model whose lifter says device='cuda', saved on a CPU machine, then loaded"""
        model = LinearLifter(
            hidden_size=8, n_blocks=1, max_epochs=1, num_threads=1, random_state=0
        ).fit(X, y)
        ref = model.predict(X)
        model.set_params(device="cuda")
        path = save_model(model, d.tmp("cuda") / "m.skops")
        loaded = load_model(path)
        return compare(loaded.predict(X), ref, what="prediction of the loaded model")

    add("device", "load_model of a lifter with device='cuda'", saved_on_cuda, WORDS)


class _Payload:
    """Unpickling this creates ``marker``: the test of whether a loader ran code."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (Path(self.marker),))


def pickle_cases(d):
    import joblib
    import skops.io as sio
    import torch

    from sklift.utils import load_model

    WORDS = (r"pickle|joblib|not an sklift|not a|untrusted|not trusted|trust",)

    def payload_file(kind):
        folder = d.tmp("evil")
        marker = folder / "PAYLOAD_RAN"
        STATE.markers.append(marker)
        evil = _Payload(marker)
        if kind == "joblib":
            path = folder / "evil.joblib"
            joblib.dump(evil, path)
        elif kind == "joblib compressed":
            path = folder / "evil.joblib"
            joblib.dump(evil, path, compress=3)
        elif kind == "pickle protocol 0 named .skops":
            path = folder / "evil.skops"
            path.write_bytes(pickle.dumps(evil, protocol=0))
        elif kind == "pickle protocol 1 named .skops":
            path = folder / "evil.skops"
            path.write_bytes(pickle.dumps(evil, protocol=1))
        elif kind == "torch.save zip named .skops":
            path = folder / "evil.skops"
            torch.save(evil, path)
        elif kind == "skops holding os.system":
            path = folder / "evil.skops"
            path.write_bytes(
                sio.dumps({"format": "sklift-model", "format_version": 1, "estimator": os.system})
            )
        elif kind == "zip holding a pickle":
            import zipfile

            path = folder / "evil.skops"
            with zipfile.ZipFile(path, "w") as z:
                z.writestr(
                    "schema.json",
                    json.dumps(
                        {
                            "__class__": "dict",
                            "__module__": "builtins",
                            "__loader__": "DictNode",
                            "content": {},
                            "protocol": 1,
                        }
                    ),
                )
                z.writestr("payload.pkl", pickle.dumps(evil))
        return path

    kinds = (
        "joblib",
        "joblib compressed",
        "pickle protocol 0 named .skops",
        "pickle protocol 1 named .skops",
        "torch.save zip named .skops",
        "skops holding os.system",
        "zip holding a pickle",
    )
    for kind in kinds:
        add(
            "pickle",
            f"load_model {kind}",
            lambda kind=kind: returned(load_model(payload_file(kind)), "a model"),
            WORDS,
            "load_model(a file whose unpickling creates a marker file)",
        )
        add(
            "pickle",
            f"cli lift {kind}",
            lambda kind=kind: cli_check(
                "lift", payload_file(kind), d.root / "truth_xy.csv", "--out", d.tmp("o") / "o.h5"
            ),
            WORDS,
            "sklift lift <a file whose unpickling creates a marker file> ...",
        )

    def wrong_estimator():
        """sklift lift with a .skops file of a PoseScaler (not a ViewLifter)"""
        from sklift.preprocessing import PoseScaler
        from sklift.utils import save_model

        path = save_model(PoseScaler().fit(values(d.Y3d)), d.tmp("m") / "scaler.skops")
        return cli_check("lift", path, d.root / "truth_xy.csv", "--out", d.tmp("o") / "o.h5")

    add("pickle", "cli lift a .skops PoseScaler", wrong_estimator, (r"ViewLifter|PoseScaler",))

    def skops_array():
        """load_model of a skops file holding a numpy array"""
        path = d.tmp("m") / "array.skops"
        path.write_bytes(sio.dumps(np.zeros(3)))
        return returned(load_model(path))

    add("pickle", "load_model a skops file of an array", skops_array, (r"array\.skops",))


def output_cases(d):
    from sklift.io import (
        read_dlc,
        write_anipose_calibration,
        write_dlc,
    )
    from sklift.triangulation import write_orthogonal_calibration
    from sklift.utils import load_model, save_model

    r = d.root
    REFUSED = (r"input",)

    def copies(names):
        folder = d.tmp("io")
        out = {}
        for n in names:
            shutil.copy(r / n, folder / n)
            out[n] = keep(folder / n, n)
        return folder, out

    def tri_out_is_input(link):
        def run():
            """sklift triangulate --force --out <one of its input files (or a link to it)>"""
            folder, f = copies([f"det_{c}.h5" for c in CAMERAS])
            target = f["det_bottom.h5"]
            out = target
            if link == "symlink":
                out = folder / "link.h5"
                os.symlink(target, out)
            elif link == "hard link":
                out = folder / "hard.h5"
                os.link(target, out)

            def check(res):
                # The rename replaced the name --out; the input's data must be intact (the
                # runner compares its bytes).
                return ok(f"exit 0: {out.name} was replaced by the output; det_bottom.h5 is intact")

            return cli_check(
                "triangulate",
                *d.pairs("det_", folder=folder),
                "--calibration",
                r / "cal.json",
                "--force",
                "--out",
                out,
                check=check,
            )

        return run

    for link in ("same path", "symlink", "hard link"):
        add(
            "outputs",
            f"cli triangulate --out is an input ({link})",
            tri_out_is_input(link),
            REFUSED,
        )

    def lift_out_is_input():
        """sklift lift --force --out <its input file>"""
        folder, f = copies(["truth_xy.csv"])
        return cli_check("lift", d.model, f["truth_xy.csv"], "--force", "--out", f["truth_xy.csv"])

    add("outputs", "cli lift --out is the input", lift_out_is_input, REFUSED)

    def lift_out_is_model():
        """sklift lift --force --out <the model file, through a link named .h5>"""
        folder = d.tmp("io")
        model = folder / "model.skops"
        shutil.copy(d.model, model)
        keep(model, "model.skops")
        os.symlink(model, folder / "o.h5")
        return cli_check("lift", model, r / "truth_xy.csv", "--force", "--out", folder / "o.h5")

    add("outputs", "cli lift --out links to the model", lift_out_is_model, REFUSED)

    def fit_out_is_input():
        """sklift fit --force --out <a link named .skops to its 3D input file>"""
        folder, f = copies(["truth3d.h5"])
        os.symlink(f["truth3d.h5"], folder / "m.skops")
        return cli_check("fit", f["truth3d.h5"], "--force", "--out", folder / "m.skops", *SMALL)

    add("outputs", "cli fit --out links to the input", fit_out_is_input, REFUSED)

    def cyl_out_is_input():
        """sklift calibrate cylinder --force --out <the floor-marks file, named .json>"""
        folder = d.tmp("io")
        marks = folder / "marks.json"
        shutil.copy(r / "marks.csv", marks)
        keep(marks, "marks.json")
        return cli_check(
            "calibrate",
            "cylinder",
            *d.pairs("cal_"),
            "--heights",
            "10,40,70",
            "--floor-marks",
            marks,
            "--force",
            "--out",
            marks,
        )

    add("outputs", "cli calibrate cylinder --out is the floor marks", cyl_out_is_input, REFUSED)

    def eval_out_is_input():
        """sklift evaluate --force --out <its 3D input, a .csv>"""
        folder, f = copies(["truth3d.csv"])
        return cli_check(
            "evaluate",
            f["truth3d.csv"],
            "--preset",
            "small",
            "--splits",
            "1",
            "--epochs",
            "1",
            "--threads",
            "1",
            "--models",
            "linear",
            "--scenarios",
            "xy",
            "--force",
            "--out",
            f["truth3d.csv"],
        )

    add("outputs", "cli evaluate --out is the input", eval_out_is_input, REFUSED)

    def lift_two_inputs_one_out():
        """sklift lift model a.csv b.csv --out one.h5 (no {stem}: both would write one file)"""
        folder = d.tmp("two")
        a = d.write_dlc(d.truth_xy.iloc[:100], folder / "a.csv")
        b = d.write_dlc(d.truth_xy.iloc[100:], folder / "b.csv")
        out = folder / "one.h5"
        return cli_check(
            "lift",
            d.model,
            a,
            b,
            "--out",
            out,
            check=lambda res: silent(
                f"exit 0; one.h5 holds {len(read_dlc(out))} frames of two inputs"
            ),
        )

    add("outputs", "cli lift two inputs, one --out", lift_two_inputs_one_out, (r"\{stem\}",))

    def kept_on_failure():
        """sklift triangulate --force over an existing output, with a damaged input"""
        folder = d.tmp("keep")
        out = folder / "o.h5"
        shutil.copy(r / "ref_tri.h5", out)
        keep(out, "the existing output")
        bad = d.bad_file(r / "det_bottom.h5", "truncated")
        return cli_check(
            "triangulate",
            *d.pairs("det_", bottom=bad),
            "--calibration",
            r / "cal.json",
            "--force",
            "--out",
            out,
        )

    add(
        "outputs",
        "cli triangulate --force keeps the old output on an error",
        kept_on_failure,
        (r"det_bottom\.h5",),
    )

    def missing_folder(args_fn, name):
        def run():
            """an --out inside a folder that does not exist"""
            out = d.root / "out" / f"missing_{name}" / "sub" / name
            args = args_fn(out)

            def check(res):
                return (
                    ok(f"exit 0; the folder was created and {out.name} written")
                    if out.exists()
                    else silent(f"exit 0 but {out} was not written")
                )

            return cli_check(*args, check=check)

        return run

    commands = {
        "o.h5": lambda out: [
            "triangulate",
            *d.pairs("det_"),
            "--calibration",
            r / "cal.json",
            "--out",
            out,
        ],
        "m.skops": lambda out: ["fit", r / "truth3d.h5", "--out", out, *SMALL],
        "l.h5": lambda out: ["lift", d.model, r / "truth_xy.csv", "--out", out],
        "c.json": lambda out: [
            "calibrate",
            "cylinder",
            *d.pairs("cal_"),
            "--heights",
            "10,40,70",
            "--floor-marks",
            r / "marks.csv",
            "--out",
            out,
        ],
        "t.md": lambda out: [
            "evaluate",
            r / "truth3d.h5",
            "--preset",
            "small",
            "--splits",
            "1",
            "--epochs",
            "1",
            "--threads",
            "1",
            "--models",
            "linear",
            "--scenarios",
            "xy",
            "--out",
            out,
        ],
    }
    MISSING = (r"folder|directory|does not exist|not found",)
    for name, fn in commands.items():
        add(
            "outputs",
            f"cli {fn(Path('x'))[0]} --out in a missing folder",
            missing_folder(fn, name),
            MISSING,
        )

    def demo_out_is_file():
        """sklift demo --out <an existing file> (no --force)"""
        path = d.tmp("demo") / "not_a_folder.txt"
        path.write_text("keep me")
        keep(path, "not_a_folder.txt")
        return cli_check("demo", "--quick", "--no-figures", "--out", path)

    add("outputs", "cli demo --out an existing file", demo_out_is_file, (r"exists|--force",))

    api_writers = {
        "write_dlc": lambda m: write_dlc(d.truth, m / "p.h5"),
        "write_dlc .csv": lambda m: write_dlc(d.truth, m / "p.csv"),
        "save_model": lambda m: save_model(load_model(d.model), m / "m.skops"),
        "write_orthogonal_calibration": lambda m: write_orthogonal_calibration(
            d.ortho, m / "c.json"
        ),
        "write_anipose_calibration": lambda m: write_anipose_calibration(d.cameras, m / "c.toml"),
    }
    for name, fn in api_writers.items():

        def w(fn=fn, name=name):
            """a writer of sklift.io/utils given a path in a folder that does not exist"""
            missing = d.tmp("w") / "no_such_folder"
            fn(missing)
            written = list(missing.rglob("*")) if missing.exists() else []
            return (
                ok(f"created the folder and wrote {written[-1].name}")
                if written
                else silent("returned, but wrote nothing")
            )

        add("outputs", f"{name} into a missing folder", w, (*MISSING, r"no_such_folder"))

    def write_dlc_exists():
        """write_dlc(force=False) over an existing file"""
        path = d.tmp("w") / "p.h5"
        shutil.copy(r / "truth3d.h5", path)
        keep(path, "p.h5")
        write_dlc(d.truth_xy, path, force=False)
        return silent("replaced an existing file with force=False")

    add("outputs", "write_dlc force=False over a file", write_dlc_exists, (r"p\.h5", r"exists"))

    def write_dlc_txt():
        """write_dlc to a .txt path"""
        write_dlc(d.truth, d.tmp("w") / "p.txt")
        return silent("wrote a .txt")

    add("outputs", "write_dlc .txt", write_dlc_txt, (r"p\.txt", r"\.h5|\.csv"))

    def write_dlc_bad_frame():
        """write_dlc of a DataFrame with a text cell, over an existing file"""
        path = d.tmp("w") / "p.h5"
        shutil.copy(r / "truth3d.h5", path)
        keep(path, "p.h5 (must stay whole)")
        bad = d.truth.copy()
        bad[bad.columns[0]] = bad[bad.columns[0]].astype(object)
        bad.iloc[3, 0] = "abc"
        write_dlc(bad, path)
        return silent("wrote it")

    add(
        "outputs",
        "write_dlc text cell over an existing file",
        write_dlc_bad_frame,
        (r"numer|number|abc",),
    )

    def umask(mask):
        def run():
            """sklift triangulate under a umask: the output's permissions follow it"""
            out = d.tmp("umask") / "o.h5"
            old = os.umask(mask)
            try:
                result = cli(
                    "triangulate", *d.pairs("det_"), "--calibration", r / "cal.json", "--out", out
                )
            finally:
                os.umask(old)
            if result.code != 0:
                raise CliFailed(result)
            mode = out.stat().st_mode & 0o777
            want = 0o666 & ~mask
            return (
                ok(f"mode {mode:o}")
                if mode == want
                else silent(f"mode {mode:o}, the umask {mask:03o} asks for {want:o}")
            )

        return run

    for mask in (0o022, 0o002, 0o077):
        add("outputs", f"cli triangulate output mode under umask {mask:03o}", umask(mask))

    def umask_other(command):
        def run():
            """a command's output file under umask 022: mode 644"""
            folder = d.tmp("umask")
            out = folder / ("m.skops" if command == "fit" else "c.json")
            args = (
                ["fit", r / "truth3d.h5", *SMALL]
                if command == "fit"
                else [
                    "calibrate",
                    "cylinder",
                    *d.pairs("cal_"),
                    "--heights",
                    "10,40,70",
                    "--floor-marks",
                    r / "marks.csv",
                ]
            )
            old = os.umask(0o022)
            try:
                result = cli(*args, "--out", out)
            finally:
                os.umask(old)
            if result.code != 0:
                raise CliFailed(result)
            mode = out.stat().st_mode & 0o777
            return (
                ok(f"mode {mode:o}") if mode == 0o644 else silent(f"mode {mode:o} under umask 022")
            )

        return run

    add("outputs", "cli fit output mode under umask 022", umask_other("fit"))
    add("outputs", "cli calibrate output mode under umask 022", umask_other("calibrate"))


def misc_cases(d):
    from sklift.io import from_movement, read_detections, read_dlc, to_movement
    from sklift.metrics import mpjpe, p_mpjpe

    Y = values(d.Y3d)

    def metric(fn, mutate, what):
        def run():
            """a metric given a prediction with one bad value"""
            pred = Y + 1.0
            pred = mutate(pred.copy())
            keep(pred, "y_pred")
            score = fn(Y, pred, n_dims=3)
            if not np.isfinite(score):
                return silent(f"no error: the score is {score}")
            if score > 1e3:
                return silent(f"no error: the score is {score:.3g} mm")
            return ok(f"score {score:.3g} ({what})")

        return run

    bad = {
        "NaN": lambda p: (p.__setitem__((5, 0), np.nan), p)[1],
        "1e30": lambda p: (p.__setitem__((5, 0), 1e30), p)[1],
        "inf": lambda p: (p.__setitem__((5, 0), np.inf), p)[1],
    }
    for label, mutate in bad.items():
        for name, fn in (("mpjpe", mpjpe), ("p_mpjpe", p_mpjpe)):
            add(
                "misc",
                f"{name} y_pred with {label}",
                metric(fn, mutate, label),
                (r"y_pred", r"NaN|inf|finite|beyond|1e\+?30"),
            )
    add("misc", "mpjpe shapes differ", lambda: returned(mpjpe(Y, Y[:, :-3], n_dims=3)), (r"shape",))
    add("misc", "mpjpe n_dims=4", lambda: returned(mpjpe(Y, Y, n_dims=4)), (r"n_dims|4",))
    add(
        "misc",
        "from_movement of a DataFrame",
        lambda: returned(from_movement(d.Y3d)),
        (r"Dataset|movement",),
    )
    add(
        "misc",
        "to_movement 1e30 in a pose",
        lambda: returned(to_movement(keep(with_value(d.Y3d, 1e30)))),
        HUGE_WORDS,
    )

    pups = SHARED_DATA / "dlc_labeled_data_pups_collecteddata.csv"
    deepof = SHARED_DATA / "dlc_topview_square_arena_deepof.h5"

    def real_read(path, **kw):
        def run():
            """a reader on the real DeepLabCut files of ../shared/data"""
            df = read_detections(path, **kw)
            return ok(f"read {df.shape}")

        return run

    add("misc", "read_detections real DeepLabCut .h5 (deepof)", real_read(deepof))
    add("misc", "read_detections real labels .csv (pups)", real_read(pups))
    add(
        "misc",
        "read_dlc real labels individual='nobody'",
        lambda: returned(read_dlc(pups, individual="nobody")),
        (r"nobody", r"single|pup"),
    )
    add(
        "misc",
        "cli lift real deepof file with a model of other keypoints",
        lambda: cli_check("lift", d.model, deepof, "--out", d.tmp("o") / "o.h5"),
        (r"keypoint", r"nose|tailbase"),
    )
    add(
        "misc",
        "cli triangulate real deepof file as the bottom camera",
        lambda: cli_check(
            "triangulate",
            *d.pairs("det_", bottom=deepof),
            "--calibration",
            d.root / "cal.json",
            "--out",
            d.tmp("o") / "o.h5",
        ),
        (r"keypoint|bodypart|frame count",),
    )
    add(
        "misc",
        "cli triangulate real pups labels (several individuals)",
        lambda: cli_check(
            "triangulate",
            *d.pairs("det_", bottom=pups),
            "--calibration",
            d.root / "cal.json",
            "--out",
            d.tmp("o") / "o.h5",
        ),
        (r"individual",),
    )


# ----------------------------------------------------------------------------------------------
# Real processes: signals and concurrent runs
# ----------------------------------------------------------------------------------------------


def process_cases(d):
    """Real processes, all started at once (their start-up is most of their time)."""
    env = dict(os.environ, PYTHONPATH=str(REPO), OMP_NUM_THREADS="1", PYTHONUNBUFFERED="1")
    r = d.root
    logs = Path(tempfile.mkdtemp(prefix="logs_", dir=r))
    cache = {}
    fit = ["fit", r / "truth3d.h5", "--preset", "small", "--epochs", "400", "--threads", "1"]
    tri = ["triangulate", *d.pairs("det_"), "--calibration", r / "cal.toml"]
    # name: (signal or None, command, output name, folder shared with another run)
    plan = {
        "fit SIGTERM": (signal.SIGTERM, fit, "m.skops", None),
        "demo SIGTERM": (signal.SIGTERM, ["demo", "--quick", "--no-figures"], "demo", None),
        "race .csv a": (None, tri, "o.csv", "race_csv"),
        "race .csv b": (None, tri, "o.csv", "race_csv"),
    }

    def batch():
        if cache:
            return cache
        folders, runs = {}, {}
        for name, (sig, args, out, shared) in plan.items():
            key = shared or name
            if key not in folders:
                folders[key] = d.tmp(key.replace(" ", "_"))
            folder = folders[key]
            log = logs / f"{name.replace(' ', '_')}.log"
            handle = log.open("w")
            proc = subprocess.Popen(
                [sys.executable, "-m", "sklift.cli", *map(str, args), "--out", folder / out],
                cwd=folder,
                env=env,
                stdout=handle,
                stderr=subprocess.STDOUT,
                text=True,
            )
            runs[name] = (sig, folder, proc, log, handle)
        # Signal each once its work has begun (training epochs; the demo's second step), with
        # a temporary output open.
        pending = {n: v for n, v in runs.items() if v[0] is not None}
        started = time.time()
        while pending and time.time() - started < 60:
            time.sleep(0.25)
            for name, (sig, _, proc, log, _) in list(pending.items()):
                text = log.read_text(errors="replace")
                busy = "epoch" in text if name.startswith("fit") else "[2/" in text
                if proc.poll() is not None:
                    del pending[name]
                elif busy:
                    time.sleep(0.5)
                    proc.send_signal(sig)
                    del pending[name]
        for name, (sig, _, proc, _, _) in runs.items():
            if name in pending:
                proc.send_signal(sig)
        for name, (sig, folder, proc, log, handle) in runs.items():
            try:
                proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
            handle.close()
            cache[name] = (sig, folder, proc.returncode, log.read_text(errors="replace"))
        return cache

    def last_said(text):
        said = re.findall(r"sklift [a-z ]+: [^\r\n]*", text)
        lines = [ln for ln in re.split(r"[\r\n]+", text) if ln.strip()]
        return said[-1] if said else (lines[-1] if lines else "")

    def judge(name):
        def run():
            """a real `sklift` process sent a signal mid-work: nothing may be left behind"""
            sig, folder, code, text = batch()[name]
            left = sorted(p.name for p in folder.iterdir())
            last = last_said(text)
            want = 128 + sig
            if code == 0:
                return silent(f"finished before the signal (exit 0); folder holds {left}")
            if left:
                return silent(f"exit {code}; left {left} behind: {last}")
            if code != want or "Traceback" in text:
                return Verdict("unclear error", f"exit {code} (want {want}): {last}")
            return ok(f"exit {code}, nothing left behind: {last}")

        return run

    for name in ("fit SIGTERM", "demo SIGTERM"):
        add("processes", f"{name.split()[1]} during sklift {name.split()[0]}", judge(name))

    def race(suffix):
        def run():
            """two real `sklift triangulate` processes writing one new --out at once"""
            results = [batch()[f"race {suffix} {x}"] for x in "ab"]
            folder = results[0][1]
            out = folder / f"o{suffix}"
            codes = [res[2] for res in results]
            left = [p.name for p in folder.iterdir() if p.name != out.name]
            if left:
                return silent(f"exits {codes}; left {left}")
            if sorted(codes) != [0, 1]:
                return silent(f"exits {codes}: both claim to have written {out.name}")
            loser = last_said(results[codes.index(1)][3])
            back = read_dlc_values(out)
            return ok(f"exits {codes}; the loser said: {loser} (the file holds {back.shape})")

        return run

    add("processes", "two triangulate runs, one new --out (.csv)", race(".csv"))


def read_dlc_values(path):
    from sklift.io import read_dlc

    return values(read_dlc(path))


# ----------------------------------------------------------------------------------------------
# Reports
# ----------------------------------------------------------------------------------------------


def write_reports(records, meta):
    df = pd.DataFrame(records)
    table = pd.crosstab(df["category"], df["outcome"], margins=True, margins_name="total")
    table = table.reindex(columns=[*[o for o in OUTCOMES if o in table.columns], "total"])
    lines = [
        "# Adversarial trial (issue 15)",
        "",
        f"{len(df)} cases against the API and the `sklift` command, "
        f"{meta['seconds']:.0f} s on {meta['machine']}; made by `benchmarks/adversarial.py` "
        f"at commit {meta.get('commit', '?')[:10]}"
        + (
            f" with uncommitted changes to {', '.join(meta['sklift_files_changed_since'])}"
            if meta.get("sklift_files_changed_since")
            else ""
        )
        + ".",
        "",
        table.to_markdown(),
        "",
        "## Cases that are neither a clear error nor ok",
        "",
    ]
    rank = {"silent": 0, "traceback": 1, "unclear error": 2}
    bad = df[~df["outcome"].isin(["clear error", "ok"])].copy()
    bad["rank"] = bad["outcome"].map(rank)
    bad = bad.sort_values(["rank", "category", "name"])
    if bad.empty:
        lines.append("None.")
    else:
        shown = bad[["outcome", "category", "name", "message"]].copy()
        shown["message"] = shown["message"].str.replace("|", "\\|", regex=False)
        lines.append(shown.to_markdown(index=False))
    write_results(
        RESULTS / "adversarial.json", {"meta": meta, "cases": records}, markdown="\n".join(lines)
    )
    return table


GROUPS = {
    "huge": huge_cases,
    "likelihood": likelihood_cases,
    "calibration": calibration_cases,
    "files": file_cases,
    "frames": frame_cases,
    "columns": column_cases,
    "strings": string_cases,
    "coords": coord_cases,
    "params": param_cases,
    "device": device_cases,
    "pickle": pickle_cases,
    "outputs": output_cases,
    "misc": misc_cases,
    "processes": process_cases,
}


def main(argv=None):
    global SKLIFT_DIR
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", help="run only cases whose 'category name' matches REGEX")
    parser.add_argument("--no-processes", action="store_true", help="skip the real processes")
    parser.add_argument("--no-write", action="store_true", help="print only; write no results")
    args = parser.parse_args(argv)

    start = time.perf_counter()
    import torch

    import sklift

    torch.set_num_threads(1)
    SKLIFT_DIR = str(Path(sklift.__file__).resolve().parent) + os.sep
    signal.signal(signal.SIGALRM, _on_alarm)
    root = Path(tempfile.mkdtemp(prefix="sklift_adversarial_"))
    STATE.root = root
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            data = Data(root)
        for name, build in GROUPS.items():
            if name == "processes" and args.no_processes:
                continue
            build(data)
        cases = STATE.cases
        if args.only:
            cases = [c for c in cases if re.search(args.only, f"{c.category} {c.name}")]
        records = []
        for c in cases:
            rec = run_case(c)
            records.append(rec)
            print(
                f"{rec['outcome']:13s} {rec['category']:11s} {rec['name']}: {rec['message'][:160]}",
                flush=True,
            )
    finally:
        shutil.rmtree(root, ignore_errors=True)
    seconds = time.perf_counter() - start
    meta = {
        "seconds": round(seconds, 1),
        "n_cases": len(records),
        "machine": f"{platform.machine()}, {os.cpu_count()} CPU cores",
        "python": platform.python_version(),
        "sklift": sklift.__version__,
        "torch": torch.__version__,
        "cuda_available": bool(torch.cuda.is_available()),
        "command": "PYTHONPATH=$PWD .venv/bin/python benchmarks/adversarial.py"
        + (f" --only {args.only!r}" if args.only else "")
        + (" --no-processes" if args.no_processes else ""),
    }
    state = git_state()
    meta.update(
        commit=state["commit"] or "?",
        sklift_files_changed_since=[f for f in state["changed_files"] if f.startswith("sklift/")],
    )
    df = pd.DataFrame(records)
    print(pd.crosstab(df["category"], df["outcome"], margins=True).to_string())
    print(f"{len(records)} cases in {seconds:.0f} s")
    if not args.no_write:
        write_reports(records, meta)
    return 0


if __name__ == "__main__":
    sys.exit(main())
