"""``sklift calibrate cylinder|board``: make a calibration file.

The arguments are in :mod:`sklift._cli._args_calibrate`.
"""

from __future__ import annotations

import argparse
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike

from sklift._cli._common import (
    CommandError,
    Outputs,
    Progress,
    check_input,
    check_probability,
    format_table,
    parse_camera_files,
)
from sklift._cli._detections_in import read_detection_files
from sklift.cameras import (
    Checkerboard,
    HeightCalibrator,
    calibrate_cameras,
    calibrate_heights,
    fit_floor_homography,
)
from sklift.cameras._height_data import TooFewDetectionsError, heights_by_marker
from sklift.io import write_anipose_calibration
from sklift.triangulation import OrthogonalTriangulator, write_orthogonal_calibration

if TYPE_CHECKING:
    from sklift.cameras import FloorHomography

__all__ = [
    "calibrate_cylinder",
    "read_floor_marks",
    "run_board",
    "run_cylinder",
    "write_floor_marks",
]

_IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


def read_floor_marks(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """``(pixels (n, 2), points (n, 2))`` from a CSV with columns u, v, x, y."""
    p = check_input(path, "floor marks file")
    try:
        marks = pd.read_csv(p)
    except (ValueError, OSError, UnicodeDecodeError) as exc:
        raise CommandError(f"{str(p)!r} is not a CSV file: {exc}") from exc
    marks.columns = [str(c).strip().lower() for c in marks.columns]
    missing = [c for c in ("u", "v", "x", "y") if c not in marks.columns]
    if missing:
        raise CommandError(
            f"floor marks file {str(p)!r} needs columns u,v,x,y (bottom-camera px, floor "
            f"mm); missing {missing}, got {list(marks.columns)}"
        )
    try:
        values = marks[["u", "v", "x", "y"]].to_numpy(dtype=float)
    except ValueError as exc:
        raise CommandError(f"floor marks file {str(p)!r} has non-numeric values") from exc
    bad = ~np.isfinite(values).all(axis=1)
    if bad.any():  # an empty cell: a truncated or hand-edited file
        row = int(np.flatnonzero(bad)[0])
        raise CommandError(
            f"floor marks file {str(p)!r} has an empty or non-finite value in data row "
            f"{row + 1} ({marks.iloc[row].tolist()}); every mark needs u, v, x and y"
        )
    return values[:, :2], values[:, 2:]


def write_floor_marks(
    pixels: ArrayLike, points: ArrayLike, path: str | os.PathLike
) -> str | os.PathLike:
    """Write floor marks as the CSV that ``sklift calibrate cylinder`` reads."""
    pixels = np.asarray(pixels, dtype=float)
    points = np.asarray(points, dtype=float)[:, :2]
    frame = pd.DataFrame(np.column_stack([pixels, points]), columns=["u", "v", "x", "y"])
    frame.to_csv(path, index=False)
    return path


def calibrate_cylinder(
    detections: pd.DataFrame,
    heights: Sequence[float],
    pixels: ArrayLike,
    points: ArrayLike,
    *,
    bottom: str = "bottom",
    base: str = "base",
    markers: Sequence[str] | None = None,
    degree: int = 2,
    likelihood_threshold: float = 0.95,
    bottom_center: ArrayLike | None = None,
) -> tuple[OrthogonalTriangulator, FloorHomography, pd.DataFrame]:
    """Floor map + height calibrators -> (triangulator, floor rmse, report)."""
    present = list(dict.fromkeys(detections.columns.get_level_values(0)))
    if bottom not in present:
        raise CommandError(
            f"no detections for the bottom camera {bottom!r}; got {present} (pass "
            f"{bottom}=FILE, or --bottom NAME)"
        )
    floor = fit_floor_homography(pixels, points)
    n_positions = len(detections)
    try:
        result = calibrate_heights(
            detections,
            heights_by_marker(heights, markers),
            floor,
            bottom=bottom,
            base=base,
            calibrator=HeightCalibrator(degree=degree),
            likelihood_threshold=likelihood_threshold,
            cv=5 if n_positions >= 10 else None,
        )
    except TooFewDetectionsError as exc:  # the library's message, in the option's name
        raise CommandError(exc.describe("--likelihood-threshold")) from exc
    center = None
    if bottom_center is not None:
        center = np.asarray(bottom_center, dtype=float)
        if center.shape != (3,) or not center[2] < 0:
            raise CommandError(
                f"--bottom-center must be X,Y,Z in mm with Z < 0 (below the floor), got "
                f"{bottom_center}"
            )
    tri = OrthogonalTriangulator(
        floor,
        result.calibrators,
        bottom=bottom,
        parallax_correction=center is not None,
        bottom_camera=center,
    )
    return tri, floor, result.report


_CYLINDER_THRESHOLD = {"deeplabcut": 0.95, "labels": 0.95, "sleap": 0.0}


def _cylinder_threshold(given: float | None, sources: Mapping[str, str]) -> float:
    """``--likelihood-threshold``, or the default for these files' sources."""
    if given is not None:
        return given
    kinds = {s for s in sources.values() if s != "labels"}
    if len(kinds) > 1:
        raise CommandError(
            f"the files mix sources {sources}, whose confidences mean different things (SLEAP's "
            "scores are not probabilities); pass --likelihood-threshold P"
        )
    return _CYLINDER_THRESHOLD.get(next(iter(kinds), "deeplabcut"), 0.95)


def run_cylinder(args: argparse.Namespace) -> int:
    """``sklift calibrate cylinder``: the orthogonal method's calibration file (JSON)."""
    progress = Progress(3)
    outputs = Outputs()
    check_probability(args.likelihood_threshold, "--likelihood-threshold")
    if args.degree < 1:
        raise CommandError(f"--degree must be a positive integer, got {args.degree}")
    files = parse_camera_files(args.detections)
    out = outputs.check(
        args.out, force=args.force, suffixes=(".json",), inputs=[*files.values(), args.floor_marks]
    )
    pixels, points = read_floor_marks(args.floor_marks)
    with progress.step(f"reading {len(files)} detection file(s)"):
        detections = read_detection_files(files)
    threshold = _cylinder_threshold(args.likelihood_threshold, detections.attrs["source"])
    with progress.step(f"fitting the floor map and {len(files) - 1} height polynomial(s)"):
        tri, floor, report = calibrate_cylinder(
            detections,
            args.heights,
            pixels,
            points,
            bottom=args.bottom,
            base=args.base,
            markers=args.markers,
            degree=args.degree,
            likelihood_threshold=threshold,
            bottom_center=args.bottom_center,
        )
    metadata = {
        "method": "cylinder",
        "heights_mm": list(args.heights),
        "base": args.base,
        "markers": args.markers,
        "n_positions": len(detections),
        "n_floor_marks": len(pixels),
        "floor_rmse_mm": floor.rmse,
        "report": {
            cam: {k: (None if not np.isfinite(v) else float(v)) for k, v in row.items()}
            for cam, row in report.to_dict(orient="index").items()
        },
        "sources": {c: str(p) for c, p in files.items()},
    }
    with progress.step(f"writing {out}"), outputs.atomic_path(out) as tmp:
        write_orthogonal_calibration(tri, tmp, metadata=metadata)
    print(f"Floor map: {len(pixels)} marks, RMS error {floor.rmse:.3f} mm")
    print("Height residuals per side camera (mm; cv_*: on cylinder positions left out):")
    print(format_table(report, digits=3))
    print(f"Wrote {out}")
    return 0


def _images(folder: Path) -> list[Path]:
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in _IMAGE_SUFFIXES)
    if not files:
        raise CommandError(f"no images ({', '.join(_IMAGE_SUFFIXES)}) in {folder}")
    return files


def run_board(args: argparse.Namespace) -> int:
    """``sklift calibrate board``: an anipose calibration (TOML) from checkerboard images."""
    progress = Progress(2)
    outputs = Outputs()
    out = outputs.check(args.out, force=args.force, suffixes=(".toml",))
    folders = parse_camera_files(args.images, what="folder", must_be="dir")
    images = {c: _images(f) for c, f in folders.items()}
    counts = {c: len(v) for c, v in images.items()}
    if len(set(counts.values())) > 1:
        raise CommandError(
            f"cameras have different numbers of images: {counts}; image i of every camera "
            "must show the same board pose"
        )
    if not (np.isfinite(args.square) and args.square > 0):
        raise CommandError(f"--square must be a positive length in mm, got {args.square:g}")
    try:
        # args.board is (n_cols, n_rows) (board_size); mypy cannot tell from a Namespace.
        board = Checkerboard(*args.board, square_size=args.square)  # type: ignore[misc]
    except ValueError as exc:
        raise CommandError(str(exc)) from exc
    n = next(iter(counts.values()))
    with progress.step(
        f"detecting the {args.board[0]}x{args.board[1]} board in {len(images)} x {n} images "
        "and calibrating (intrinsics, then bundle adjustment)"
    ):
        try:
            cameras, report = calibrate_cameras(
                {c: [str(p) for p in v] for c, v in images.items()}, board
            )
        except ValueError as exc:
            raise CommandError(str(exc)) from exc
    with progress.step(f"writing {out}"), outputs.atomic_path(out) as tmp:
        write_anipose_calibration(
            cameras,
            tmp,
            metadata={"board": f"{args.board[0]}x{args.board[1]}", "square_mm": args.square},
        )
    print("Reprojection error per camera (px):")
    print(format_table(report, digits=3))
    print(f"Wrote {out}")
    return 0
