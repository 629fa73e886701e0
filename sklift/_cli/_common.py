"""What the subcommands share: argument parsing, file checks, safe writes, progress lines."""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

__all__ = [
    "CommandError",
    "alignment_keypoints",
    "Progress",
    "atomic_folder",
    "atomic_path",
    "check_output",
    "check_probability",
    "comma_floats",
    "comma_list",
    "format_table",
    "parse_camera_files",
    "read_poses3d",
]

DLC_SUFFIXES = (".h5", ".hdf5", ".csv")


class CommandError(Exception):
    """An error reported to the user as one line, with a non-zero exit status."""


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Keeps the line breaks of descriptions and examples; shows defaults."""

    def _get_help_string(self, action):
        text = action.help or ""
        default = action.default
        shown = default is not None and default is not False and default is not argparse.SUPPRESS
        if shown and action.option_strings and "default" not in text:
            text += " (default: %(default)s)"
        return text


# ----------------------------------------------------------------------------------------------
# Arguments
# ----------------------------------------------------------------------------------------------


def comma_list(text):
    """``"a,b , c"`` -> ``["a", "b", "c"]`` (an argparse type)."""
    items = [t.strip() for t in str(text).split(",")]
    if not all(items):
        raise argparse.ArgumentTypeError(f"expected a comma-separated list, got {text!r}")
    return items


def comma_floats(text):
    """``"10,40,70"`` -> ``[10.0, 40.0, 70.0]`` (an argparse type)."""
    try:
        return [float(t) for t in comma_list(text)]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated numbers, got {text!r}"
        ) from None


def parse_camera_files(items, *, what="file", must_be="file"):
    """``["bottom=b.h5", "side1=s1.h5"]`` -> ``{"bottom": Path("b.h5"), ...}``.

    Every item must be ``camera=path``; cameras must be unique and every path must exist
    (a file, or a folder with ``must_be="dir"``).
    """
    out = {}
    for item in items:
        camera, sep, path = str(item).partition("=")
        camera = camera.strip()
        if not sep or not camera or not path:
            raise CommandError(
                f"expected camera={what} pairs such as bottom=bottom.h5, got {item!r}"
            )
        if camera in out:
            raise CommandError(f"camera {camera!r} is given twice")
        p = Path(path)
        if must_be == "dir":
            if not p.is_dir():
                raise CommandError(f"camera {camera!r}: folder not found: {path}")
        elif not p.is_file():
            raise CommandError(f"camera {camera!r}: file not found: {path}")
        out[camera] = p
    if not out:
        raise CommandError(f"no camera={what} pairs given")
    return out


def check_input(path, what="file"):
    """The path of an existing, readable file."""
    p = Path(path)
    if not p.is_file():
        raise CommandError(f"{what} not found: {path}")
    if not os.access(p, os.R_OK):
        raise CommandError(f"{what} is not readable: {path}")
    return p


def check_probability(value, option):
    """A threshold option in [0, 1] (None passes), else a one-line error naming the option."""
    if value is None:
        return None
    if not (math.isfinite(value) and 0 <= value <= 1):
        hint = " (a percentage? divide it by 100)" if 1 < value <= 100 else ""
        raise CommandError(f"{option} must be a number in [0, 1], got {value:g}{hint}")
    return float(value)


# ----------------------------------------------------------------------------------------------
# Outputs: checked before any long work, written whole or not at all
# ----------------------------------------------------------------------------------------------

# The outputs that did not exist when :func:`check_output` checked them (absolute paths): the
# command creates them exclusively, so that a concurrent run that created one meanwhile makes
# this one fail instead of being silently replaced.  ``main`` clears it around each command.
_NEW_OUTPUTS = set()


def _key(path):
    return os.path.abspath(os.fspath(path))


def _same_file(a, b):
    """Whether two paths name one file (the same name, a symlink or a hard link to it)."""
    if Path(a).resolve() == Path(b).resolve():
        return True
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def check_output(path, *, force, suffixes=None, what="output", inputs=()):
    """Check an output path before any long work.

    Its suffix, that it is none of ``inputs`` (refused even with ``force``: writing it would
    destroy an input), that it does not exist unless ``force``, and that its folder is
    writable.  A path that does not exist yet is remembered: :func:`atomic_path` creates it
    exclusively.
    """
    p = Path(path)
    if suffixes is not None and p.suffix.lower() not in suffixes:
        raise CommandError(
            f"{what} {str(p)!r} must end in {' or '.join(suffixes)}, got "
            f"{p.suffix or 'no extension'!r}"
        )
    for source in inputs:
        if source is not None and _same_file(p, source):
            raise CommandError(
                f"{what} {str(p)!r} is the input {str(source)!r}; writing it would destroy the "
                "input (refused even with --force): write elsewhere"
            )
    exists = p.exists() or p.is_symlink()
    if exists and not force:
        raise CommandError(f"{what} {str(p)!r} exists; pass --force to overwrite it")
    if p.is_dir() and suffixes is not None:
        raise CommandError(f"{what} {str(p)!r} is a folder")
    parent = p.parent if str(p.parent) else Path(".")
    probe = parent
    while not probe.exists():  # the folder will be created: check its first existing parent
        probe = probe.parent
    if not os.access(probe, os.W_OK):
        raise CommandError(f"cannot write {what} {str(p)!r}: {probe} is not writable")
    if exists:
        _NEW_OUTPUTS.discard(_key(p))
    else:
        _NEW_OUTPUTS.add(_key(p))
    return p


def _created_meanwhile(path, what):
    return CommandError(
        f"{what} {str(path)!r} was created by another process while this command ran; it was "
        "not replaced (run again with --force to replace it)"
    )


@contextlib.contextmanager
def atomic_path(path, *, exclusive=None):
    """A temporary path beside ``path`` that becomes ``path`` only if the block succeeds.

    The temporary name is unique (:func:`sklift.utils._files.atomic_write`) and keeps the
    suffix (``x.h5`` -> ``.x.h5.<random>.part.h5``), so writers that look at it (DeepLabCut's
    ``.h5`` / ``.csv``) pick the right format.  ``exclusive`` (default: whether
    :func:`check_output` found no ``path``) never replaces a file that appeared meanwhile.
    """
    from sklift.utils._files import atomic_write

    if exclusive is None:
        exclusive = _key(path) in _NEW_OUTPUTS
    state = "before"
    try:
        with atomic_write(path, force=not exclusive) as tmp:
            state = "writing"
            yield tmp
            state = "written"
    except FileExistsError:
        if state == "writing":  # the writer's own error, not the output's
            raise
        raise _created_meanwhile(path, "output") from None


@contextlib.contextmanager
def atomic_folder(path, *, force):
    """A temporary folder beside ``path`` that replaces ``path`` only if the block succeeds.

    ``force`` replaces a folder that exists; without it, a folder that appeared meanwhile (a
    concurrent run) makes the command fail instead of being replaced.
    """
    from sklift.utils._files import atomic_write

    path = Path(path)
    if not force and (path.exists() or path.is_symlink()):
        raise CommandError(f"output folder {str(path)!r} exists; pass --force")
    state = "before"
    try:
        with atomic_write(path, force=force, folder=True) as tmp:
            state = "writing"
            yield tmp
            state = "written"
    except FileExistsError:
        if state == "writing":
            raise
        raise _created_meanwhile(path, "output folder") from None


# ----------------------------------------------------------------------------------------------
# Progress and tables
# ----------------------------------------------------------------------------------------------


class Progress:
    """Numbered progress lines with timings, on stderr (results go to stdout)."""

    def __init__(self, n_steps, *, stream=None, quiet=False):
        self.n_steps = n_steps
        self.i = 0
        self.stream = sys.stderr if stream is None else stream
        self.quiet = quiet
        self.start = time.perf_counter()

    def write(self, text):
        if not self.quiet:
            print(text, file=self.stream, flush=True)

    @contextlib.contextmanager
    def step(self, text):
        self.i += 1
        t0 = time.perf_counter()
        self.write(f"[{self.i}/{self.n_steps}] {text} ...")
        yield self
        self.write(f"      done in {time.perf_counter() - t0:.1f} s")

    @property
    def elapsed(self):
        return time.perf_counter() - self.start


def _table(df, tablefmt, digits, index):
    """``DataFrame.to_markdown`` (tabulate): floats with ``digits`` decimals, ints as ints."""
    import pandas as pd

    # tabulate reads the rows of the frame's values, which a float column turns to floats:
    # integer columns go as Python ints.
    ints = {c: object for c in df.columns if pd.api.types.is_integer_dtype(df[c])}
    return df.astype(ints).to_markdown(tablefmt=tablefmt, floatfmt=f".{digits}f", index=index)


def format_table(df, *, digits=2, index=True):
    """A pandas DataFrame as a plain-text table for the terminal."""
    return _table(df, "simple", digits, index)


def markdown_table(df, *, digits=2, index=True):
    """A pandas DataFrame as a Markdown table."""
    return _table(df, "pipe", digits, index)


# ----------------------------------------------------------------------------------------------
# 3D files
# ----------------------------------------------------------------------------------------------


def read_poses3d(paths, *, keypoints=None, return_filled=False):
    """Read DeepLabCut-style 3D files (coords x, y, z and maybe more): one sequence per file.

    Coords other than ``x, y, z`` (``filled`` and ``n_side_cameras`` of ``sklift
    triangulate``, ``x_std, y_std, z_std`` of ``sklift lift``) are not keypoints: they are
    left out (``filled`` gives ``return_filled``'s mask).

    Returns
    -------
    poses : ndarray of shape (n_frames, n_keypoints, 3)
        All files stacked in time.
    keypoints : list of str
    groups : ndarray of shape (n_frames,) of int
        The file index of each frame.
    filled : ndarray of shape (n_frames, n_keypoints) of bool
        Only with ``return_filled``: the points missing in the file (a NaN coordinate) or
        marked as filled over time by its ``filled`` coord, when it has one.
    """
    from sklift.io import read_dlc

    arrays, names, masks = [], None, []
    for path in paths:
        p = check_input(path, "3D pose file")
        try:
            df = read_dlc(p)
        except (ValueError, OSError) as exc:
            raise CommandError(str(exc)) from exc
        if df.columns.nlevels != 2:
            raise CommandError(f"{str(p)!r} holds several individuals; give one 3D file per animal")
        coords = list(dict.fromkeys(df.columns.get_level_values(1)))
        if not {"x", "y", "z"} <= set(coords):
            raise CommandError(
                f"{str(p)!r} is not a 3D pose file: expected coords x, y, z (as sklift "
                f"triangulate writes), got {coords}"
            )
        kps = list(dict.fromkeys(df.columns.get_level_values(0)))
        if keypoints is not None:
            unknown = [k for k in keypoints if k not in kps]
            if unknown:
                raise CommandError(f"{str(p)!r} has no keypoint(s) {unknown}; it has {kps}")
            kps = list(keypoints)
        if names is None:
            names = kps
        elif set(kps) != set(names):
            raise CommandError(f"{str(p)!r} has keypoints {kps}, unlike the first file's {names}")
        cols = [(k, c) for k in names for c in ("x", "y", "z")]
        values = df.loc[:, cols].to_numpy(dtype=float).reshape(len(df), len(names), 3)
        if values.shape[0] == 0:
            raise CommandError(f"{str(p)!r} has no frames")
        arrays.append(values)
        if return_filled:
            mask = np.isnan(values).any(axis=-1)
            flags = [(k, "filled") for k in names]
            if all(c in df.columns for c in flags):
                try:
                    flag = df.loc[:, flags].to_numpy(dtype=float)
                except (TypeError, ValueError):
                    raise CommandError(
                        f"{str(p)!r}: its 'filled' coord holds values that are not numbers "
                        "(sklift triangulate writes 1 where a point was filled, else 0)"
                    ) from None
                mask |= np.nan_to_num(flag) > 0
            masks.append(mask)
    poses = np.concatenate(arrays, axis=0)
    groups = np.repeat(np.arange(len(arrays)), [a.shape[0] for a in arrays])
    if return_filled:
        return poses, names, groups, np.concatenate(masks, axis=0)
    return poses, names, groups


def poses_frame(poses, keypoints, extra=None):
    """3D poses (and per-point extras such as ``error``) as a DeepLabCut-style DataFrame.

    Parameters
    ----------
    poses : ndarray of shape (n_frames, n_keypoints, 3)
    keypoints : list of str
    extra : dict of str to ndarray of shape (n_frames, n_keypoints), default=None
        More coords per keypoint, after ``x, y, z``.
    """
    import pandas as pd

    extra = {} if extra is None else extra
    coords = ["x", "y", "z", *extra]
    parts = [
        poses[..., 0],
        poses[..., 1],
        poses[..., 2],
        *(np.asarray(v, float) for v in extra.values()),
    ]
    values = np.stack(parts, axis=-1).reshape(poses.shape[0], -1)
    columns = pd.MultiIndex.from_product([list(keypoints), coords], names=["keypoint", "coord"])
    return pd.DataFrame(values, columns=columns)


def alignment_keypoints(keypoints, nose=None, tail=None):
    """The nose and tail-base names for the alignment: as given, or found by name.

    The library's rule (:func:`sklift.lifting._data.find_keypoint`): any case, punctuation
    ignored, so ``Tail(base)`` and ``TailBase`` are the tail base.
    """
    from sklift.lifting._data import _NOSE_NAMES, _TAIL_NAMES, find_keypoint

    out = []
    for value, candidates, what in ((nose, _NOSE_NAMES, "nose"), (tail, _TAIL_NAMES, "tail")):
        if value is None:
            try:
                value = find_keypoint(None, keypoints, candidates, what, who="sklift")
            except ValueError as exc:
                raise CommandError(
                    f"cannot find the {what} keypoint for the egocentric alignment among "
                    f"{keypoints} ({exc}); pass --{what} NAME"
                ) from exc
        elif value not in keypoints:
            raise CommandError(f"--{what} {value!r} is not a keypoint; they are {keypoints}")
        out.append(value)
    if out[0] == out[1]:
        raise CommandError(f"the nose and the tail base are the same keypoint {out[0]!r}")
    return tuple(out)
