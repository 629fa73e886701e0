"""``sklift triangulate``: one DeepLabCut file per camera + a calibration -> a 3D file."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sklift._cli._common import (
    DLC_SUFFIXES,
    CommandError,
    HelpFormatter,
    Progress,
    atomic_path,
    check_input,
    check_output,
    format_table,
    parse_camera_files,
    poses_frame,
)

DESCRIPTION = """\
Triangulate 2D detections (one DeepLabCut .h5/.csv file per camera) into 3D poses in mm.

Two methods:
  orthogonal  the paper's method: x, y from the bottom camera through the floor map, z from
              the side cameras through their height polynomials; points without a reliable
              view are filled over time (EWMA). Needs sklift's JSON calibration file
              (made by `sklift calibrate cylinder`).
  dlt         classic multi-view triangulation (likelihood-weighted DLT). Needs an anipose
              calibration TOML (made by anipose or `sklift calibrate board`).
The method defaults to the calibration file's kind (.toml: dlt, otherwise orthogonal).

The output is a DeepLabCut-style file with coords x, y, z per keypoint, plus
n_side_cameras and filled (1 where the point was filled) for the orthogonal method, or
error (reprojection, px) and ncams for DLT. The coverage report is printed."""

EXAMPLE = """\
example:
  sklift triangulate bottom=bottom.h5 side1=side1.h5 side2=side2.h5 \\
      --calibration calibration.json --out poses3d.h5"""


def add_parser(sub):
    p = sub.add_parser(
        "triangulate",
        help="per-camera DeepLabCut files + calibration -> 3D poses",
        description=DESCRIPTION,
        epilog=EXAMPLE,
        formatter_class=HelpFormatter,
    )
    p.add_argument(
        "detections",
        nargs="+",
        metavar="CAMERA=FILE",
        help="one DeepLabCut file per camera, e.g. bottom=bottom.h5 side1=side1.h5",
    )
    p.add_argument(
        "--calibration",
        required=True,
        metavar="FILE",
        help="sklift's JSON calibration (orthogonal) or an anipose TOML (dlt)",
    )
    p.add_argument(
        "--method",
        choices=("orthogonal", "dlt"),
        default=None,
        help="triangulation method (default: from the calibration file)",
    )
    p.add_argument("--out", required=True, metavar="OUT.h5|OUT.csv", help="the 3D file to write")
    p.add_argument(
        "--likelihood-threshold",
        type=float,
        default=None,
        metavar="P",
        help="detections at or below it are not used (default: 0.95 for the side "
        "cameras of the orthogonal method, as in the paper, or the calibration "
        "file's; 0.5 for dlt)",
    )
    p.add_argument(
        "--no-fill",
        action="store_true",
        help="orthogonal: leave points without a reliable view NaN instead of "
        "filling them over time",
    )
    p.add_argument(
        "--outlier-threshold",
        type=float,
        default=None,
        metavar="MM",
        help="orthogonal: leave out side views whose heights disagree by more than MM "
        "(beyond the paper; e.g. 5)",
    )
    p.add_argument(
        "--refine",
        action="store_true",
        help="dlt: refine each point on the reprojection error with a robust loss "
        "(about ten times slower; limits the damage of confident wrong detections)",
    )
    p.add_argument(
        "--jobs",
        type=int,
        default=None,
        metavar="N",
        help="dlt: threads (-1: all cores; default 1)",
    )
    p.add_argument("--force", action="store_true", help="overwrite the output")
    p.set_defaults(func=run)
    return p


def _method(args, calibration):
    if args.method is not None:
        return args.method
    return "dlt" if calibration.suffix.lower() == ".toml" else "orthogonal"


def _read_detections(files):
    from sklift.io import read_dlc

    try:
        return read_dlc({c: str(p) for c, p in files.items()})
    except (ValueError, OSError) as exc:
        raise CommandError(str(exc)) from exc


def _check_cameras(needed, present, calibration):
    missing = [c for c in needed if c not in present]
    if missing:
        raise CommandError(
            f"camera(s) {missing} of the calibration {str(calibration)!r} have no detections; "
            f"got detections for {present} (pass e.g. {missing[0]}=FILE)"
        )
    return [c for c in present if c not in needed]


def triangulate_orthogonal_files(
    detections, calibration, *, likelihood_threshold=None, fill=True, outlier_threshold=None
):
    from sklift.io import read_orthogonal_calibration

    params = {}
    if likelihood_threshold is not None:
        params["likelihood_threshold"] = likelihood_threshold
    if not fill:
        params["fill"] = None
    if outlier_threshold is not None:
        if not outlier_threshold > 0:
            raise CommandError(f"--outlier-threshold must be > 0 mm, got {outlier_threshold}")
        params["outlier_threshold"] = outlier_threshold
    try:
        tri = read_orthogonal_calibration(calibration, **params)
    except (ValueError, OSError) as exc:
        raise CommandError(str(exc)) from exc
    present = list(dict.fromkeys(detections.columns.get_level_values(0)))
    extra = _check_cameras([tri.bottom, *tri.height_calibrators], present, calibration)
    result = tri.fit(detections).triangulate(detections)
    frame = poses_frame(
        result.poses,
        result.keypoints,
        {
            "n_side_cameras": result.n_side_cameras.astype(float),
            "filled": result.filled.astype(float),
        },
    )
    return frame, result, result.coverage, extra


def triangulate_dlt_files(
    detections, calibration, *, likelihood_threshold=None, refine=False, n_jobs=None
):
    try:
        from sklift.io import read_anipose_calibration
        from sklift.triangulation import DLTTriangulator
    except ImportError as exc:  # pragma: no cover - until the DLT method is installed
        raise CommandError(f"the dlt method is not available in this sklift: {exc}") from exc
    try:
        cameras = read_anipose_calibration(calibration)
    except (ValueError, OSError) as exc:
        raise CommandError(str(exc)) from exc
    names = [c.name for c in cameras]
    present = list(dict.fromkeys(detections.columns.get_level_values(0)))
    extra = _check_cameras(names, present, calibration)
    detections = detections.loc[:, names]
    params = {} if likelihood_threshold is None else {"likelihood_threshold": likelihood_threshold}
    if n_jobs == 0:
        raise CommandError("--jobs must be a positive number of threads or -1 (all cores)")
    tri = DLTTriangulator(cameras, refine=refine, n_jobs=n_jobs, **params).fit(detections)
    result = tri.triangulate(detections)
    frame = poses_frame(
        result.points,
        result.keypoints,
        {"error": result.reprojection_error, "ncams": result.n_cameras.astype(float)},
    )
    import pandas as pd

    ok = np.isfinite(result.points).all(axis=-1)
    err = np.where(ok, result.reprojection_error, np.nan)
    with np.errstate(invalid="ignore"):
        table = pd.DataFrame(
            {
                "triangulated": np.append(ok.mean(axis=0), ok.mean()),
                "mean_cameras": np.append(
                    np.nanmean(np.where(ok, result.n_cameras, np.nan), axis=0),
                    np.nanmean(np.where(ok, result.n_cameras, np.nan)),
                ),
                "median_error_px": np.append(np.nanmedian(err, axis=0), np.nanmedian(err)),
            },
            index=pd.Index([*result.keypoints, "(all)"], name="keypoint"),
        )
    return frame, result, table, extra


def run(args):
    progress = Progress(3)
    out = check_output(args.out, force=args.force, suffixes=DLC_SUFFIXES)
    calibration = check_input(args.calibration, "calibration file")
    files = parse_camera_files(args.detections)
    method = _method(args, calibration)
    with progress.step(f"reading {len(files)} DeepLabCut file(s)"):
        detections = _read_detections(files)
    with progress.step(f"triangulating {len(detections)} frames ({method})"):
        if method == "orthogonal":
            frame, _, table, extra = triangulate_orthogonal_files(
                detections,
                calibration,
                likelihood_threshold=args.likelihood_threshold,
                fill=not args.no_fill,
                outlier_threshold=args.outlier_threshold,
            )
        else:
            frame, _, table, extra = triangulate_dlt_files(
                detections,
                calibration,
                likelihood_threshold=args.likelihood_threshold,
                refine=args.refine,
                n_jobs=args.jobs,
            )
    with progress.step(f"writing {out}"):
        from sklift.io import write_dlc

        with atomic_path(out) as tmp:
            write_dlc(frame, tmp)
    if extra:
        print(f"Cameras not in the calibration, not used: {extra}")
    print(f"Coverage ({method}, fractions of frames per keypoint):")
    print(format_table(table))
    print(f"Wrote {len(frame)} frames x {frame.columns.levshape[0]} keypoints to {Path(out)}")
    return 0
