"""One writer for the benchmarks' results: JSON (and Markdown) under ``benchmarks/results/``.

Every script in ``benchmarks/`` writes its figures with :func:`write_results`:

- ``<name>.json`` (and ``<name>.md`` where the script has tables, rendered with
  ``DataFrame.to_markdown``), each written whole or not at all (``sklift.utils._files.
  atomic_write``: a temporary beside the output, renamed over it once written);
- the JSON and the Markdown are rendered before either file is touched, so a failure leaves
  the previous pair as it was;
- numpy scalars and arrays become JSON numbers and lists, paths strings, and any other object
  (an estimator's parameters may hold classes or callables) its ``str``.

:func:`machine_info` is the ``"machine"`` entry of every result: CPU count, platform, the
versions of Python, numpy and torch, and the git commit with a dirty flag (whether the code
that produced the figures, ``sklift/`` and ``benchmarks/`` less ``benchmarks/results/``,
differs from that commit).

Usage from a script in ``benchmarks/`` (run as ``python benchmarks/<script>.py``, so that this
folder is on ``sys.path``)::

    from _results import machine_info, write_results

    payload = {"rows": rows, "machine": machine_info(load_average_at_end=os.getloadavg())}
    write_results(RESULTS / "augment.json", payload, markdown=table.to_markdown())
"""

from __future__ import annotations

import contextlib
import importlib.metadata
import json
import os
import platform
import subprocess
import sys
from pathlib import Path

import numpy as np

from sklift.utils._files import atomic_write

__all__ = ["RESULTS", "atomic_write", "git_state", "machine_info", "write_results"]

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "benchmarks" / "results"
# The code whose changes make a result "dirty": the package and the scripts, not the results.
_CODE = ("sklift", "benchmarks", ":(exclude)benchmarks/results")


def _version(name):
    """The version of ``name``: the imported module's, else the installed one's, else None."""
    module = sys.modules.get(name)
    if module is not None and hasattr(module, "__version__"):
        return str(module.__version__)
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return None


def git_state(repo=REPO):
    """The commit of ``repo`` and whether the benchmarked code differs from it.

    Parameters
    ----------
    repo : path-like, default=the repository of this file
        The git working tree.

    Returns
    -------
    state : dict
        ``commit`` (the ``HEAD`` hash), ``dirty`` (True when a file of ``sklift/`` or
        ``benchmarks/``, results excepted, is changed or new) and ``changed_files`` (those
        files).  ``commit`` and ``dirty`` are None where git or the repository is missing.
    """

    def git(*args):
        proc = subprocess.run(
            ["git", *args], cwd=repo, capture_output=True, text=True, timeout=30, check=True
        )
        return proc.stdout

    try:
        commit = git("rev-parse", "HEAD").strip()
        status = git("status", "--porcelain", "--untracked-files=all", "--", *_CODE)
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None, "changed_files": []}
    changed = sorted(line[3:] for line in status.splitlines() if line.strip())
    return {"commit": commit, "dirty": bool(changed), "changed_files": changed}


def machine_info(**extra):
    """The ``"machine"`` entry of a result: this machine, the versions, the git commit.

    Parameters
    ----------
    **extra
        Entries of the script's own (load averages, thread counts, ...), added after the
        common ones; an extra entry of the same name replaces the common one.

    Returns
    -------
    machine : dict
        ``cpu_count``, ``platform``, ``python``, ``numpy``, ``torch`` (None where torch is not
        installed), ``git`` (:func:`git_state`), then ``extra``.
    """
    info = {
        "cpu_count": os.cpu_count(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "torch": _version("torch"),
        "git": git_state(),
    }
    info.update(extra)
    return info


def _jsonable(obj):
    """``json.dumps``'s fallback: numpy values as numbers and lists, anything else as text."""
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    return str(obj)


def write_results(path, payload=None, *, markdown=None, indent=1):
    """Write a benchmark's results: ``payload`` to ``path`` and ``markdown`` beside it.

    Parameters
    ----------
    path : path-like
        The JSON file, ``benchmarks/results/<name>.json`` by default of every script; its
        folder is created when missing.  The Markdown goes to the same name with ``.md``.
    payload : dict, default=None
        The results.  None writes the Markdown only (a table rendered again from a JSON).
    markdown : str, default=None
        The tables (``DataFrame.to_markdown``) and their text; a final newline is added
        where missing.  None writes no Markdown.
    indent : int, default=1
        JSON indentation.

    Returns
    -------
    written : list of Path
        The files written, the JSON first.

    Raises
    ------
    ValueError
        If ``path`` does not end with ``.json``, or neither ``payload`` nor ``markdown`` is
        given.
    TypeError
        If ``payload`` is not a dict or ``markdown`` not a str.
    """
    path = Path(path)
    if path.suffix != ".json":
        raise ValueError(f"write_results writes a .json file, got the path {str(path)!r}.")
    if payload is None and markdown is None:
        raise ValueError("write_results needs a payload (JSON) or markdown (text); got neither.")
    if payload is not None and not isinstance(payload, dict):
        raise TypeError(f"payload must be a dict, got {type(payload).__name__}.")
    if markdown is not None and not isinstance(markdown, str):
        raise TypeError(f"markdown must be a str, got {type(markdown).__name__}.")
    texts = {}
    if payload is not None:
        texts[path] = json.dumps(payload, indent=indent, default=_jsonable) + "\n"
    if markdown is not None:
        texts[path.with_suffix(".md")] = markdown if markdown.endswith("\n") else markdown + "\n"
    # Every temporary is written before the first is renamed into place.
    with contextlib.ExitStack() as stack:
        for target, text in texts.items():
            tmp = stack.enter_context(atomic_write(target))
            tmp.write_text(text, encoding="utf-8")
    return list(texts)
