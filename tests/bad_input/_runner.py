"""Run one bad-input case and classify what happened.

A case feeds one bad input to the Python API or to the ``sklift`` command (in-process through
:func:`sklift.cli.main`) and either raises or returns a :class:`Verdict`.  The outcome is one of

- ``clear error``: a ValueError / TypeError / OSError (or sklift's ``CommandError``) raised by
  sklift's own code or by scikit-learn's parameter and array validation, or a command's exit
  1/2 whose last line is ``sklift <cmd>: error: ...``, whose message holds the words the case
  lists (the file, the camera, the key, the bound, ...);
- ``unclear error``: such an error whose message misses them, or a command's one-line error
  that is a library's exception;
- ``traceback``: another exception type, or one raised inside numpy / pandas / HDF5 / torch /
  skops (the traceback's last frame is outside sklift), or a command's traceback;
- ``silent``: no error but a wrong, NaN-flooded or lost result, an input modified in place, a
  temporary ``.part`` file left behind, or a pickle payload that ran;
- ``ok``: handled correctly (a correct result, with the documented warning where there is one).

:func:`check` asserts the outcome the case expects: ``clear error`` or ``ok``.
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import sklift

SKLIFT_DIR = str(Path(sklift.__file__).resolve().parent) + os.sep
# Exception types a user can catch and act on; anything else (KeyError, AttributeError,
# IndexError, RuntimeError, tables.HDF5ExtError, ...) is a traceback.
CLEAR_TYPES = (ValueError, TypeError, OSError)
# scikit-learn's parameter constraints and array validation are the uniform messages the
# project's rules ask for: an error raised there counts as raised at sklift's door.
SKLEARN_VALIDATION = (
    os.path.join("sklearn", "utils", "_param_validation.py"),
    os.path.join("sklearn", "utils", "validation.py"),
)
CLEAR, OK = "clear error", "ok"


@dataclass
class Verdict:
    outcome: str
    message: str


def ok(message):
    return Verdict(OK, message)


def silent(message):
    return Verdict("silent", message)


@dataclass
class Case:
    """One row of a case table: ``fn(d)`` feeds the bad input, ``expect`` are regexes."""

    name: str
    fn: object
    expect: tuple = ()
    want: str = CLEAR
    marks: tuple = ()


def case(name, fn, expect=(), *, want=CLEAR, marks=()):
    return Case(name, fn, tuple(expect), want, tuple(marks))


def params(cases):
    """The table as ``pytest.param``s, one id per case name (names must be unique)."""
    names = [c.name for c in cases]
    dup = sorted({n for n in names if names.count(n) > 1})
    assert not dup, f"case names given twice: {dup}"
    return [pytest.param(c, id=c.name, marks=c.marks) for c in cases]


# ----------------------------------------------------------------------------------------------
# The command, in-process
# ----------------------------------------------------------------------------------------------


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
    """A command exited non-zero; the runner classifies its output."""

    def __init__(self, result):
        super().__init__(result.last_line())
        self.result = result


def cli(*args):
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
    cmd = args[0] + (f" {args[1]}" if args[0] == "calibrate" and len(args) > 1 else "")
    return Cli(args, code, out.getvalue(), err.getvalue(), caught.get("exc"), cmd)


def cli_check(*args, check=None):
    """Run a command: non-zero is classified by the runner; exit 0 gives ``check(result)``."""
    result = cli(*args)
    if result.code != 0:
        raise CliFailed(result)
    if check is None:
        return silent(f"exit 0 (no error): {result.last_line()}")
    return check(result)


# ----------------------------------------------------------------------------------------------
# Verdicts on a returned result
# ----------------------------------------------------------------------------------------------


def values(x):
    return np.asarray(x, dtype=float)


def returned(result, what="a result"):
    """The verdict for a call that should have raised but returned."""
    return silent(f"no error: returned {what} ({type(result).__name__})")


def compare(got, ref, *, rows=None, bad_rows=None, bad_atol=5.0, atol=1e-6, what="result"):
    """ok if ``got`` equals ``ref`` (on ``rows``), else silent with how much it differs.

    ``bad_rows`` (the rows near the corrupt value) must be NaN or within ``bad_atol`` of
    ``ref``; the other rows must equal it within ``atol``.
    """
    got, ref = values(got), values(ref)
    if got.shape != ref.shape:
        return silent(f"no error: {what} of shape {got.shape}, expected {ref.shape}")
    if bad_rows is not None:
        rest = np.setdiff1d(np.arange(len(got)), bad_rows)
        verdict = compare(got, ref, rows=rest, atol=atol, what=what)
        off = np.abs(got[bad_rows] - ref[bad_rows])
        off = off[np.isfinite(off)]
        if verdict.outcome == OK and off.size and off.max() > bad_atol:
            return silent(f"no error: {what} near the corrupt value is {off.max():.3g} off")
        return verdict
    if rows is not None:
        got, ref = got[rows], ref[rows]
    nan_flood = np.isfinite(ref) & ~np.isfinite(got)
    if nan_flood.mean() > 0.01:
        return silent(f"no error: {what} {100 * nan_flood.mean():.0f}% NaN where it should not be")
    both = np.isfinite(got) & np.isfinite(ref)
    diff = np.abs(got - ref)[both]
    if diff.size and diff.max() > atol:
        return silent(f"no error: {what} differs from the clean input's by {diff.max():.3g}")
    extra = ~np.isfinite(ref) & np.isfinite(got)
    if extra.any():
        return silent(
            f"no error: {what} has {int(extra.sum())} values where the clean one's is NaN"
        )
    return ok(f"{what} equals the clean input's (within {atol:g})")


def bounded(result, bound=1e4, what="result"):
    """ok if every value is finite and below ``bound``, else silent."""
    arr = values(result)
    if not np.isfinite(arr).all():
        return silent(f"no error: {what} {100 * (1 - np.isfinite(arr).mean()):.0f}% non-finite")
    big = float(np.abs(arr).max()) if arr.size else 0.0
    return ok(f"{what} finite, max |v| {big:.3g}") if big <= bound else silent(f"{what}: {big:.3g}")


def by_names(got, ref, *, what="output"):
    """Compare two DataFrames column by column name (the input's columns were shuffled)."""
    if not isinstance(got, pd.DataFrame):
        if values(got).shape == ref.shape and np.allclose(got, values(ref), equal_nan=True):
            return ok(f"{what} equals the unshuffled input's")
        return silent(f"no error: {what} (an unnamed array) differs from the unshuffled input's")
    names, ref_names = [str(c) for c in got.columns], [str(c) for c in ref.columns]
    if set(names) != set(ref_names):
        return silent(f"no error: {what} columns {names[:4]}... are not {ref_names[:4]}...")
    g = pd.DataFrame(values(got), columns=names)[ref_names]
    if not np.allclose(values(g), values(ref), equal_nan=True, atol=1e-6):
        return silent(f"no error: {what} columns hold other values than their names say")
    return ok(f"{what} matches the unshuffled input's by name")


# ----------------------------------------------------------------------------------------------
# Classification
# ----------------------------------------------------------------------------------------------


def _last_frame(exc):
    tb, last = exc.__traceback__, None
    while tb is not None:
        last, tb = tb, tb.tb_next
    return (last.tb_frame.f_code.co_filename, last.tb_lineno) if last else ("?", 0)


def _raised_at_door(exc):
    """Whether ``exc`` was raised by sklift's own code or scikit-learn's validation."""
    filename, _ = _last_frame(exc)
    return filename.startswith(SKLIFT_DIR) or filename.endswith(SKLEARN_VALIDATION)


def _first_line(text):
    lines = [line.strip() for line in str(text).strip().splitlines() if line.strip()]
    return lines[0] if lines else ""


def _missing(message, expect):
    return [pattern for pattern in expect if not re.search(pattern, message, re.IGNORECASE)]


def classify_exception(exc, expect):
    msg = _first_line(exc) or type(exc).__name__
    if not isinstance(exc, CLEAR_TYPES) or not _raised_at_door(exc):
        filename, lineno = _last_frame(exc)
        return Verdict("traceback", f"{type(exc).__name__}: {msg} [raised in {filename}:{lineno}]")
    missing = _missing(str(exc), expect)
    if missing or len(msg) < 20:
        return Verdict("unclear error", f"{type(exc).__name__}: {msg} [lacks {missing}]")
    return Verdict(CLEAR, f"{type(exc).__name__}: {msg}")


def classify_cli(result, expect):
    from sklift._cli._common import CommandError

    text = result.err + "\n" + result.out
    last = result.last_line()
    if "Traceback (most recent call last)" in text:
        return Verdict("traceback", f"exit {result.code}, traceback: {last}")
    prefix = f"sklift {result.cmd}: error: "
    if result.code not in (1, 2) or not last.startswith(prefix):
        return Verdict("unclear error", f"exit {result.code}, no one-line error: {last!r}")
    exc = result.exc
    if exc is not None and (
        not isinstance(exc, (*CLEAR_TYPES, CommandError)) or not _raised_at_door(exc)
    ):
        filename, lineno = _last_frame(exc)
        return Verdict(
            "unclear error", f"{last} [a library's {type(exc).__name__}, {filename}:{lineno}]"
        )
    missing = _missing(last[len(prefix) :], expect)
    if missing:
        return Verdict("unclear error", f"exit {result.code}: {last} [lacks {missing}]")
    return Verdict(CLEAR, f"exit {result.code}: {last}")


# ----------------------------------------------------------------------------------------------
# Running a case
# ----------------------------------------------------------------------------------------------


@dataclass
class Watch:
    """What a case must leave as it was: its inputs, no payload run, no ``.part`` file."""

    root: Path
    kept: list = field(default_factory=list)
    markers: list = field(default_factory=list)


def run_case(c, d):
    """Run case ``c`` on the inputs ``d``; its Verdict."""
    d.watch = Watch(d.root)
    before = set(_leftovers(d.root))
    with warnings.catch_warnings(record=True):
        warnings.simplefilter("always")
        try:
            verdict = c.fn(d)
            if not isinstance(verdict, Verdict):
                verdict = silent(f"the case returned {verdict!r}")
        except CliFailed as exc:
            verdict = classify_cli(exc.result, c.expect)
        except (Exception, SystemExit) as exc:
            verdict = classify_exception(exc, c.expect)
    modified = [name for name, obj, snap in d.watch.kept if not _same(_now(obj), snap)]
    if modified:
        verdict = silent(f"modified in place: {modified}; then {verdict.message}")
    ran = [str(m) for m in d.watch.markers if Path(m).exists()]
    if ran:
        verdict = silent(f"THE PAYLOAD RAN (wrote {ran}); then {verdict.message}")
    left = sorted(set(_leftovers(d.root)) - before)
    if left:
        verdict = silent(f"left temporary files {left[:3]}; then {verdict.message}")
    return verdict


def check(c, d):
    """Run case ``c`` and assert the outcome it expects (``clear error`` or ``ok``)."""
    verdict = run_case(c, d)
    message = verdict.message.replace(str(d.root), "<tmp>")
    assert verdict.outcome == c.want, f"want {c.want}, got {verdict.outcome}: {message}"


def snapshot(obj):
    """A copy of ``obj`` (the bytes' digest of a file) to compare with after the case."""
    if isinstance(obj, Path):
        return obj.read_bytes() if obj.is_file() else None
    if isinstance(obj, (pd.DataFrame, np.ndarray)):
        return obj.copy()
    return obj


def _now(obj):
    return snapshot(obj) if isinstance(obj, Path) else obj


def _same(a, b):
    if isinstance(a, pd.DataFrame):
        return a.columns.equals(b.columns) and a.index.equals(b.index) and a.equals(b)
    if isinstance(a, np.ndarray):
        if a.shape != b.shape or a.dtype != b.dtype:
            return False
        return bool(np.array_equal(a, b, equal_nan=a.dtype.kind in "fc"))
    return a == b


def _leftovers(root):
    return [str(p) for p in Path(root).rglob("*") if ".part" in p.name]
