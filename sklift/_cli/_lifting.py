"""``sklift fit`` and ``sklift lift``: train a ViewLifter on 3D files, apply it to one camera's file.

A saved model is a joblib file holding exactly one fitted :class:`sklift.lifting.ViewLifter`,
which knows its view, keypoints, alignment keypoints and (bottom view) camera; ``sklift lift``
loads it and calls ``predict``.  joblib files are pickles: load only models you trust.
"""

from __future__ import annotations

import warnings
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
    comma_list,
    poses_frame,
    read_poses3d,
)

MODEL_SUFFIXES = (".joblib", ".pkl")
VIEWS = ("xy", "xz", "xz45", "zy")

FIT_DESCRIPTION = """\
Train a lifter for one camera view on 3D poses and save it (a sklift ViewLifter, joblib).

POSES3D are DeepLabCut-style 3D files (coords x, y, z per keypoint, as `sklift
triangulate` writes), each one continuous recording. The model learns to lift the view's
2D keypoints to 3D: it aligns them egocentrically from the 2D alone (tail base -> nose
along +x, body centre at x = y = 0), z-scores them and trains a lifter for the depth:

  --view xy    (x, y) -> z   bottom camera: infer the height
  --view xz    (x, z) -> y   side view along the body (body-frame input, research use)
  --view xz45  (x, z) -> y   after a 45 degree rotation about x: a diagonal view from above
  --view zy    (z, y) -> x   view along the body axis

  --model temporal   temporal convolutions over a window of frames (Pavllo et al. 2019)
  --model linear     a residual MLP, frame by frame (Martinez et al. 2017)

With --calibration (sklift's JSON calibration, bottom view only) the model lifts from the
bottom camera's pixels: it trains on the 3D poses seen through that camera (its floor map
and, when the calibration has it, its centre), and lifted keypoints are put on their
lines of sight. Without it, the model lifts from floor positions in mm.

--preset sets the size (quick: minutes on a laptop CPU; paper: the paper's 1024 channels,
window 135, 150 epochs, a GPU job; small: seconds, for tests); --window, --epochs,
--channels, --hidden and --batch-size override it. Missing points are filled over time
(EWMA) inside the model."""

FIT_EXAMPLE = """\
examples:
  sklift fit poses3d.h5 --view xy --model temporal --window 27 --epochs 20 \\
      --out bottom_lifter.joblib
  sklift fit poses3d.h5 --view xy --calibration calibration.json --out pixel_lifter.joblib"""

LIFT_DESCRIPTION = """\
Apply a saved lifter (from `sklift fit`) to one camera's 2D poses -> 3D poses in mm.

What DETECTIONS must hold:
  - a bottom-view (xy) model: a DeepLabCut or 2D file of the bottom camera. Its x, y are
    floor positions in mm for a model fitted without --calibration (for instance the x, y
    of `sklift triangulate`'s output), or the bottom camera's pixels for a model fitted
    with --calibration. Detections with a likelihood at or below --likelihood-threshold
    are dropped and filled over time. The output is in the arena's frame.
  - any model: a 3D file (coords x, y, z). The view's 2D input is made from it as in
    training (for a pixel model, the 3D points seen through its camera) and lifted; the
    3D error against the file's own poses is printed (a check on held-out 3D data).
A side-view model (xz, xz45, zy) needs the view's coordinates in the body frame, which a
single side camera does not give: use a 3D file. A side-view model's output is in the
body frame.

The output is a DeepLabCut-style 3D file (coords x, y, z per keypoint)."""

LIFT_EXAMPLE = """\
examples:
  sklift lift bottom_lifter.joblib bottom_mm.h5 --out lifted3d.h5
  sklift lift pixel_lifter.joblib bottom.h5 --out lifted3d.h5"""


def add_parsers(sub):
    f = sub.add_parser(
        "fit",
        help="train a lifter for one view on 3D files and save it",
        description=FIT_DESCRIPTION,
        epilog=FIT_EXAMPLE,
        formatter_class=HelpFormatter,
    )
    f.add_argument(
        "poses3d",
        nargs="+",
        metavar="POSES3D",
        help="3D pose files (.h5/.csv with x, y, z), one recording each",
    )
    f.add_argument("--view", choices=VIEWS, default="xy", help="the camera view to lift from")
    f.add_argument("--model", choices=("temporal", "linear"), default="temporal", help="the lifter")
    f.add_argument(
        "--preset",
        choices=("quick", "paper", "small"),
        default="quick",
        help="lifter size and training length",
    )
    f.add_argument(
        "--window",
        type=int,
        default=None,
        help="temporal window in frames (odd; 27, 81, 135, 243, ...)",
    )
    f.add_argument("--epochs", type=int, default=None, help="training epochs")
    f.add_argument("--channels", type=int, default=None, help="temporal model: channels")
    f.add_argument("--hidden", type=int, default=None, help="linear model: hidden units")
    f.add_argument("--batch-size", type=int, default=None, help="mini-batch size")
    f.add_argument(
        "--keypoints",
        type=comma_list,
        default=None,
        metavar="K1,K2,...",
        help="keypoints to lift (default all)",
    )
    f.add_argument(
        "--nose", default=None, help="nose keypoint for the alignment (default: found by name)"
    )
    f.add_argument(
        "--tail", default=None, help="tail-base keypoint for the alignment (default: found by name)"
    )
    f.add_argument(
        "--calibration",
        default=None,
        metavar="CAL.json",
        help="bottom view: lift from the bottom camera's pixels of this calibration",
    )
    f.add_argument("--device", default="auto", help="torch device: auto, cpu, cuda")
    f.add_argument(
        "--threads",
        type=int,
        default=None,
        help="torch CPU threads (default: torch's; 1 is best for small models on a busy machine)",
    )
    f.add_argument("--random-state", type=int, default=0, help="seed of the training")
    f.add_argument("--out", required=True, metavar="MODEL.joblib", help="the model to write")
    f.add_argument("--force", action="store_true", help="overwrite the output")
    f.set_defaults(func=run_fit)

    lift = sub.add_parser(
        "lift",
        help="apply a saved lifter to one camera's 2D poses -> 3D",
        description=LIFT_DESCRIPTION,
        epilog=LIFT_EXAMPLE,
        formatter_class=HelpFormatter,
    )
    lift.add_argument("model", metavar="MODEL.joblib", help="a model saved by `sklift fit`")
    lift.add_argument(
        "detections",
        nargs="+",
        metavar="DETECTIONS",
        help="DeepLabCut file(s) of one camera, or 3D files; one recording each",
    )
    lift.add_argument(
        "--likelihood-threshold",
        type=float,
        default=0.6,
        metavar="P",
        help="2D detections at or below it are dropped and filled",
    )
    lift.add_argument(
        "--out",
        required=True,
        metavar="OUT.h5|OUT.csv",
        help="the 3D file to write (with several inputs: one per input, "
        "'{stem}' in the name is replaced by the input's name)",
    )
    lift.add_argument("--force", action="store_true", help="overwrite the output")
    lift.set_defaults(func=run_lift)
    return f, lift


# ----------------------------------------------------------------------------------------------
# The model file
# ----------------------------------------------------------------------------------------------


def save_model(path, model):
    """Write a fitted ViewLifter atomically (joblib)."""
    import joblib

    with atomic_path(path) as tmp:
        joblib.dump(model, tmp, compress=3)
    return str(path)


def load_model(path):
    """Read and check a model written by :func:`save_model`: one fitted ViewLifter."""
    import joblib

    from sklift.lifting import ViewLifter

    p = check_input(path, "model file")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            model = joblib.load(p)
    except Exception as exc:  # a file that is not a joblib pickle fails in many ways
        raise CommandError(
            f"{str(p)!r} is not an sklift model (made by `sklift fit`): {type(exc).__name__}"
        ) from exc
    if not isinstance(model, ViewLifter) or not hasattr(model, "lifter_"):
        raise CommandError(
            f"{str(p)!r} is not an sklift model (made by `sklift fit`): it holds a "
            f"{type(model).__name__}, not a fitted ViewLifter"
        )
    return model


def _lifter_overrides(args):
    params = {}
    if args.epochs is not None:
        params["max_epochs"] = args.epochs
    if args.batch_size is not None:
        params["batch_size"] = args.batch_size
    if args.model == "temporal":
        if args.hidden is not None:
            raise CommandError("--hidden is for --model linear; use --channels")
        if args.channels is not None:
            params["channels"] = args.channels
        if args.window is not None:
            params["window"] = args.window
    else:
        if args.channels is not None or args.window is not None:
            raise CommandError("--channels and --window are for --model temporal")
        if args.hidden is not None:
            params["hidden_size"] = args.hidden
    params["device"] = args.device
    if args.threads is not None:
        if args.threads < 1:
            raise CommandError(f"--threads must be at least 1, got {args.threads}")
        params["num_threads"] = args.threads
    return params


def fill_missing(poses, groups):
    """Fill NaN over time per sequence (EWMA); returns the poses and how many were filled."""
    from sklift.preprocessing import fill_gaps
    from sklift.utils import to_flat, to_pose_array

    n_missing = int(np.isnan(poses).any(axis=-1).sum())
    if not n_missing:
        return poses, 0
    filled = to_pose_array(fill_gaps(to_flat(poses), groups=groups), poses.shape[-1])
    return filled, n_missing


def poses3d_frame(poses, keypoints):
    """3D poses (n_frames, n_keypoints, 3) as a flat DataFrame ``nose_x, nose_y, nose_z, ...``."""
    import pandas as pd

    from sklift.utils import COORDS_3D, make_feature_names, to_flat

    index = pd.RangeIndex(len(poses), name="frame")
    return pd.DataFrame(
        to_flat(poses), index=index, columns=make_feature_names(keypoints, COORDS_3D)
    )


def alignment_keypoints(keypoints, nose=None, tail=None):
    """The nose and tail-base names for the alignment: as given, or found by name (any case)."""
    from sklift.lifting._data import _NOSE_NAMES, _TAIL_NAMES

    lookup = {k.lower(): k for k in keypoints}
    out = []
    for value, candidates, what in ((nose, _NOSE_NAMES, "nose"), (tail, _TAIL_NAMES, "tail")):
        if value is None:
            value = next((lookup[c] for c in candidates if c in lookup), None)
            if value is None:
                raise CommandError(
                    f"cannot find the {what} keypoint for the egocentric alignment among "
                    f"{keypoints} (looked for {', '.join(candidates)}); pass --{what} NAME"
                )
        elif value not in keypoints:
            raise CommandError(f"--{what} {value!r} is not a keypoint; they are {keypoints}")
        out.append(value)
    if out[0] == out[1]:
        raise CommandError(f"the nose and the tail base are the same keypoint {out[0]!r}")
    return tuple(out)


def _read_camera(path, view):
    from sklift.io import read_orthogonal_calibration

    if view != "xy":
        raise CommandError("--calibration gives the bottom camera: it needs --view xy")
    try:
        return read_orthogonal_calibration(check_input(path, "calibration file"))
    except ValueError as exc:
        raise CommandError(str(exc)) from exc


def run_fit(args):
    from sklift.lifting import make_view_lifter, view_coordinates

    progress = Progress(3)
    out = check_output(args.out, force=args.force, suffixes=MODEL_SUFFIXES)
    params = _lifter_overrides(args)
    camera = None if args.calibration is None else _read_camera(args.calibration, args.view)
    with progress.step(f"reading {len(args.poses3d)} 3D file(s)"):
        poses, keypoints, groups = read_poses3d(args.poses3d)
        nose, tail = alignment_keypoints(keypoints, args.nose, args.tail)
        select = keypoints
        if args.keypoints:
            unknown = [k for k in args.keypoints if k not in keypoints]
            if unknown:
                raise CommandError(f"unknown keypoint(s) {unknown}; the files have {keypoints}")
            select = list(dict.fromkeys([*args.keypoints]))
            missing = [k for k in (nose, tail) if k not in select]
            if missing:
                raise CommandError(
                    f"--keypoints must include the nose and tail base {missing}: the model "
                    "aligns the view from them"
                )
            poses = poses[:, [keypoints.index(k) for k in select]]
        Y = poses3d_frame(poses, select)
        X = view_coordinates(Y, args.view, nose=nose, tail=tail, camera=camera)
    model = make_view_lifter(
        args.view,
        args.model,
        preset=args.preset,
        nose=nose,
        tail=tail,
        camera=camera,
        random_state=args.random_state,
        verbose=1,
        **params,
    )
    with progress.step(
        f"training the {args.model} lifter for view {args.view} on {len(poses)} frames"
    ):
        try:
            model.fit(X, Y, groups=groups)
        except ValueError as exc:
            raise CommandError(str(exc)) from exc
    model.lifter_.set_params(verbose=0)  # the saved model predicts quietly
    with progress.step(f"writing {out}"):
        save_model(out, model)
    err = -model.score(X, Y, groups=groups)
    print(
        f"Trained {args.model} lifter, view {args.view}: {len(X)} frames, "
        f"{len(model.keypoints_)} keypoints, receptive field "
        f"{int(getattr(model.lifter_, 'receptive_field_', 1))}"
    )
    print(f"Training error of the 3D poses (MPJPE, mm, evaluation mode): {err:.2f}")
    print(f"Wrote {out}")
    return 0


# ----------------------------------------------------------------------------------------------
# lift
# ----------------------------------------------------------------------------------------------


def _read_input(path, model, *, likelihood_threshold):
    """``(X2d, Y3d or None)`` of one input file, as the model's ``predict`` takes them."""
    import pandas as pd

    from sklift.io import read_dlc
    from sklift.lifting import view_coordinates
    from sklift.utils import make_feature_names

    p = check_input(path, "input file")
    try:
        df = read_dlc(p)
    except (ValueError, OSError) as exc:
        raise CommandError(str(exc)) from exc
    if df.columns.nlevels != 2:
        raise CommandError(f"{str(p)!r} holds several individuals; give one file per animal")
    kps = list(dict.fromkeys(df.columns.get_level_values(0)))
    coords = list(dict.fromkeys(df.columns.get_level_values(1)))
    needed = list(model.keypoints_)
    missing = [k for k in needed if k not in kps]
    if missing:
        raise CommandError(
            f"{str(p)!r} lacks keypoint(s) {missing} that the model needs (it lifts {needed})"
        )
    if not {"x", "y"} <= set(coords):
        raise CommandError(f"{str(p)!r} has no x, y coords (got {coords})")
    if len(df) == 0:
        raise CommandError(f"{str(p)!r} has no frames")
    nose, tail = needed[model.nose_index_], needed[model.tail_index_]
    index = pd.RangeIndex(len(df), name="frame")
    if "z" in coords:
        values = df.loc[:, [(k, c) for k in needed for c in ("x", "y", "z")]].to_numpy(float)
        values = values.reshape(len(df), len(needed), 3)
        values, _ = fill_missing(values, np.zeros(len(values), int))
        _check_complete(values, needed, path)
        Y = poses3d_frame(values, needed)
        X = view_coordinates(Y, model.view, nose=nose, tail=tail, camera=model.camera)
        return X, Y
    if model.view != "xy":
        raise CommandError(
            f"the model lifts from the {model.view!r} view, whose coordinates are in the "
            f"body frame, which a 2D file such as {str(p)!r} does not give; pass a 3D file "
            "(x, y, z), or use a model fitted with --view xy for a bottom camera"
        )
    xy = df.loc[:, [(k, c) for k in needed for c in ("x", "y")]].to_numpy(float)
    if "likelihood" in coords:
        lik = df.loc[:, [(k, "likelihood") for k in needed]].to_numpy(float)
        with np.errstate(invalid="ignore"):
            keep = np.repeat(lik > likelihood_threshold, 2, axis=1)
        xy = np.where(keep, xy, np.nan)
    _check_complete(xy.reshape(len(df), len(needed), 2), needed, path)
    X = pd.DataFrame(xy, index=index, columns=make_feature_names(needed, ("x", "y")))
    return X, None


def _out_paths(template, inputs, *, force):
    if len(inputs) == 1:
        return [check_output(template, force=force, suffixes=DLC_SUFFIXES)]
    if "{stem}" not in template:
        raise CommandError(
            f"{len(inputs)} inputs need one output each: put '{{stem}}' in --out, e.g. "
            "--out lifted_{stem}.h5"
        )
    paths = [template.replace("{stem}", Path(p).stem) for p in inputs]
    if len(set(paths)) != len(paths):
        raise CommandError("two inputs have the same name; '{stem}' cannot tell them apart")
    return [check_output(p, force=force, suffixes=DLC_SUFFIXES) for p in paths]


def run_lift(args):
    from sklift.io import write_dlc

    progress = Progress(3)
    outs = _out_paths(args.out, args.detections, force=args.force)
    model = load_model(args.model)
    with progress.step(f"reading {len(args.detections)} file(s)"):
        inputs = [
            _read_input(p, model, likelihood_threshold=args.likelihood_threshold)
            for p in args.detections
        ]
    results = []
    name = type(model.lifter_).__name__
    with progress.step(f"lifting with the {name} (view {model.view})"):
        for X, Y in inputs:
            try:
                lifted = model.predict(X).reshape(len(X), -1, 3)
                err = None if Y is None else -model.score(X, Y)
            except ValueError as exc:
                raise CommandError(str(exc)) from exc
            results.append((lifted, err))
    with progress.step(f"writing {len(outs)} file(s)"):
        for (lifted, _), out in zip(results, outs, strict=True):
            with atomic_path(out) as tmp:
                write_dlc(poses_frame(lifted, model.keypoints_), tmp)
    for (lifted, err), path, out in zip(results, args.detections, outs, strict=True):
        msg = f"{path}: {len(lifted)} frames lifted -> {out}"
        if err is not None:
            msg += f"; 3D error against the file's own poses (MPJPE): {err:.2f} mm"
        print(msg)
    return 0


def _check_complete(values, keypoints, path):
    bad = np.isnan(values).all(axis=(0, 2))
    if bad.any():
        names = [k for k, b in zip(keypoints, bad, strict=True) if b]
        raise CommandError(
            f"{str(path)!r}: keypoint(s) {names} have no reliable value in any frame; a lifter "
            "needs every keypoint"
        )
