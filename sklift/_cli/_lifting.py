"""``sklift fit`` and ``sklift lift``: train a lifter on 3D files, apply it to one camera's file.

A saved model is a joblib file holding a dict: the fitted estimator (the paper's standard
``TransformedTargetRegressor(Pipeline([PoseScaler, lifter]), PoseScaler)``) and what is needed
to apply it (view, keypoints, the egocentric alignment's nose, tail base and centre, the
sklift version).  joblib files are pickles: load only models you trust.
"""

from __future__ import annotations

import datetime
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

MODEL_FORMAT = "sklift.lifter"
MODEL_VERSION = 1
MODEL_SUFFIXES = (".joblib", ".pkl")
VIEWS = ("xy", "xz", "xz45", "zy")

FIT_DESCRIPTION = """\
Train a lifting model for one camera view on 3D poses and save it (joblib).

POSES3D are DeepLabCut-style 3D files (coords x, y, z per keypoint, as `sklift
triangulate` writes), each one continuous recording. The poses are aligned egocentrically
(tail base -> nose along +x, body centre at x = y = 0; z is the height), split into the
view's two coordinates and the depth to infer, z-scored, and a lifter is trained:

  --view xy    (x, y) -> z   bottom camera: infer the height
  --view xz    (x, z) -> y   side view along the body
  --view xz45  (x, z) -> y   after a 45 degree rotation about x: a diagonal view from above
  --view zy    (z, y) -> x   view along the body axis

  --model temporal   temporal convolutions over a window of frames (Pavllo et al. 2019)
  --model linear     a residual MLP, frame by frame (Martinez et al. 2017)

--preset sets the size (quick: minutes on a laptop CPU; paper: the paper's 1024 channels,
window 135, 150 epochs, a GPU job; small: seconds, for tests); --window, --epochs,
--channels, --hidden and --batch-size override it. Missing points are filled over time
(EWMA) first. The model file records the view, keypoints and alignment, for `sklift lift`."""

FIT_EXAMPLE = """\
example:
  sklift fit poses3d.h5 --view xy --model temporal --window 27 --epochs 20 \\
      --out bottom_lifter.joblib"""

LIFT_DESCRIPTION = """\
Apply a saved lifter (from `sklift fit`) to one camera's 2D poses -> 3D poses in mm.

What DETECTIONS must hold:
  - a model for the bottom view (xy): a DeepLabCut file of the bottom camera. Its x, y are
    taken as floor positions in mm (for instance the x, y of `sklift triangulate`'s
    output), or, with --calibration (sklift's JSON calibration), as bottom-camera pixels,
    mapped to the floor through the calibration's floor map (and corrected for the
    parallax when the calibration has the bottom camera's centre). Detections with a
    likelihood at or below --likelihood-threshold are dropped and filled over time.
    The output is in the arena's frame: the lifted poses are rotated and moved back from
    the body frame the model works in.
  - any model: a 3D file (coords x, y, z). Its poses are aligned as in training, the view's
    two coordinates are kept and the depth is lifted; the error against the file's own
    depth is printed (a check of the model on held-out 3D data).
A side-view model (xz, xz45, zy) needs the view's coordinates in the body frame, which a
single side camera does not give: use a 3D file.

The output is a DeepLabCut-style 3D file (coords x, y, z per keypoint)."""

LIFT_EXAMPLE = """\
examples:
  sklift lift bottom_lifter.joblib bottom_mm.h5 --out lifted3d.h5
  sklift lift bottom_lifter.joblib bottom.h5 --calibration calibration.json --out lifted3d.h5"""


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
        "--calibration",
        default=None,
        metavar="CAL.json",
        help="bottom view: map pixels to floor mm with this calibration",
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


def save_model(path, bundle):
    """Write a model bundle atomically."""
    import joblib

    with atomic_path(path) as tmp:
        joblib.dump(bundle, tmp, compress=3)
    return str(path)


def load_model(path):
    """Read and check a model bundle written by :func:`save_model`."""
    import joblib

    p = check_input(path, "model file")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            bundle = joblib.load(p)
    except Exception as exc:  # a file that is not a joblib pickle fails in many ways
        raise CommandError(
            f"{str(p)!r} is not an sklift model (made by `sklift fit`): {type(exc).__name__}"
        ) from exc
    if not isinstance(bundle, dict) or bundle.get("format") != MODEL_FORMAT:
        raise CommandError(f"{str(p)!r} is not an sklift model (made by `sklift fit`)")
    if int(bundle.get("version", 0)) > MODEL_VERSION:
        raise CommandError(
            f"{str(p)!r} was written by a newer sklift ({bundle.get('sklift_version')}); "
            "upgrade sklift"
        )
    return bundle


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


def fit_with_groups(estimator, X, y, groups):
    """Fit the standard pipeline; several sequences reach the lifter as ``groups``."""
    import sklearn

    if np.unique(groups).size == 1:
        return estimator.fit(X, y)
    with sklearn.config_context(enable_metadata_routing=True):
        estimator.regressor.named_steps["lift"].set_fit_request(groups=True)
        return estimator.fit(X, y, groups=groups)


def train_lifter(
    poses,
    keypoints,
    groups,
    *,
    view,
    model,
    preset,
    params,
    random_state,
    select=None,
    nose=None,
    tail=None,
    progress_label="",
    quiet=False,
):
    """Align, split, fit; returns ``(estimator, X, y, bundle)`` (the bundle without sources)."""
    import sklift
    from sklift._cli._progress import EpochProgress
    from sklift.model_selection import make_lifter, make_lifting_data

    nose_name, tail_name = alignment_keypoints(keypoints, nose, tail)
    X, y = make_lifting_data(
        poses,
        keypoints,
        scenario=view,
        nose=nose_name,
        tail=tail_name,
        select=select,
        groups=groups,
    )
    callbacks = [EpochProgress(progress_label, quiet=quiet)]
    estimator = make_lifter(
        model, preset=preset, random_state=random_state, callbacks=callbacks, **params
    )
    fit_with_groups(estimator, X, y, groups)
    lifter = estimator.regressor_.named_steps["lift"]
    bundle = {
        "format": MODEL_FORMAT,
        "version": MODEL_VERSION,
        "sklift_version": sklift.__version__,
        "estimator": estimator,
        "view": view,
        "model": model,
        "preset": preset,
        "keypoints": [c.rsplit("_", 1)[0] for c in y.columns],
        "input_columns": list(X.columns),
        "target_columns": list(y.columns),
        "alignment": {"nose": nose_name, "tail": tail_name, "center": "midpoint"},
        "receptive_field": int(getattr(lifter, "receptive_field_", 1)),
        "lifter_params": {k: v for k, v in lifter.get_params().items() if k != "callbacks"},
        "n_frames": int(len(X)),
        "n_sequences": int(np.unique(groups).size),
        "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
    }
    return estimator, X, y, bundle


_NOSE_NAMES = ("nose", "snout", "nosetip", "nose_tip")
_TAIL_NAMES = ("tailbase", "tail_base", "tail_0", "tail0", "tailroot", "tail_root", "tail")


def alignment_keypoints(keypoints, nose=None, tail=None):
    """The nose and tail-base names for the alignment: as given, or found by name (any case)."""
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


def run_fit(args):
    progress = Progress(3)
    out = check_output(args.out, force=args.force, suffixes=MODEL_SUFFIXES)
    params = _lifter_overrides(args)
    with progress.step(f"reading {len(args.poses3d)} 3D file(s)"):
        poses, keypoints, groups = read_poses3d(args.poses3d)
        poses, n_filled = fill_missing(poses, groups)
        if np.isnan(poses).any():
            bad = [k for k, m in zip(keypoints, np.isnan(poses).any(axis=(0, 2)), strict=True) if m]
            raise CommandError(
                f"keypoint(s) {bad} have no value at all in a file; drop them with --keypoints"
            )
    if n_filled:
        progress.write(f"      filled {n_filled} missing points over time")
    with progress.step(
        f"training the {args.model} lifter for view {args.view} on {len(poses)} frames"
    ):
        alignment_keypoints(keypoints, args.nose, args.tail)
        for k in args.keypoints or []:
            if k not in keypoints:
                raise CommandError(f"unknown keypoint {k!r}; the files have {keypoints}")
        estimator, X, y, bundle = train_lifter(
            poses,
            keypoints,
            groups,
            view=args.view,
            model=args.model,
            preset=args.preset,
            params=params,
            random_state=args.random_state,
            select=args.keypoints,
            nose=args.nose,
            tail=args.tail,
        )
    bundle["sources"] = [str(p) for p in args.poses3d]
    with progress.step(f"writing {out}"):
        save_model(out, bundle)
    pred = _predict_per_sequence(estimator, X, groups)
    err = float(np.mean(np.abs(pred - y.to_numpy())))
    print(
        f"Trained {args.model} lifter, view {args.view}: {len(X)} frames, "
        f"{len(bundle['keypoints'])} keypoints, receptive field {bundle['receptive_field']}"
    )
    print(f"Training error of the depth (MPJPE, mm): {err:.2f}")
    print(f"Wrote {out}")
    return 0


def _predict_per_sequence(estimator, X, groups):
    """Predict each sequence on its own (no window crosses a sequence boundary)."""
    out = np.empty((len(X), estimator.transformer_.n_features_in_))
    for g in np.unique(groups):  # a loop over the recordings
        rows = np.flatnonzero(groups == g)
        out[rows] = np.asarray(estimator.predict(X.iloc[rows]), dtype=float).reshape(len(rows), -1)
    return out


# ----------------------------------------------------------------------------------------------
# lift
# ----------------------------------------------------------------------------------------------


def _read_input(path, bundle, *, likelihood_threshold):
    """``("3d", poses)`` or ``("2d", xy, reliable)`` for one input file."""
    from sklift.io import read_dlc

    p = check_input(path, "input file")
    try:
        df = read_dlc(p)
    except (ValueError, OSError) as exc:
        raise CommandError(str(exc)) from exc
    if df.columns.nlevels != 2:
        raise CommandError(f"{str(p)!r} holds several individuals; give one file per animal")
    kps = list(dict.fromkeys(df.columns.get_level_values(0)))
    coords = list(dict.fromkeys(df.columns.get_level_values(1)))
    align = bundle["alignment"]
    needed = list(dict.fromkeys([*bundle["keypoints"], align["nose"], align["tail"]]))
    missing = [k for k in needed if k not in kps]
    if missing:
        raise CommandError(
            f"{str(p)!r} lacks keypoint(s) {missing} that the model needs (it lifts "
            f"{bundle['keypoints']}, aligned on {align['nose']!r} and {align['tail']!r})"
        )
    if not {"x", "y"} <= set(coords):
        raise CommandError(f"{str(p)!r} has no x, y coords (got {coords})")
    if len(df) == 0:
        raise CommandError(f"{str(p)!r} has no frames")
    if "z" in coords:
        cols = [(k, c) for k in needed for c in ("x", "y", "z")]
        return "3d", needed, df.loc[:, cols].to_numpy(float).reshape(len(df), len(needed), 3)
    if bundle["view"] != "xy":
        raise CommandError(
            f"the model lifts from the {bundle['view']!r} view, whose coordinates are in the "
            f"body frame, which a 2D file such as {str(p)!r} does not give; pass a 3D file "
            "(x, y, z), or use a model fitted with --view xy for a bottom camera"
        )
    xy = df.loc[:, [(k, c) for k in needed for c in ("x", "y")]].to_numpy(float)
    xy = xy.reshape(len(df), len(needed), 2)
    if "likelihood" in coords:
        lik = df.loc[:, [(k, "likelihood") for k in needed]].to_numpy(float)
        with np.errstate(invalid="ignore"):
            xy = np.where((lik > likelihood_threshold)[..., None], xy, np.nan)
    return "2d", needed, xy


def lift_poses3d(bundle, poses, keypoints):
    """Lift from the view's coordinates of 3D poses; returns arena-frame 3D poses."""
    from sklift.model_selection import make_lifting_data
    from sklift.preprocessing import align_egocentric, merge_view, unalign_egocentric

    align = bundle["alignment"]
    X, y_true = make_lifting_data(
        poses,
        keypoints,
        scenario=bundle["view"],
        nose=align["nose"],
        tail=align["tail"],
        center=align["center"],
        select=bundle["keypoints"],
    )
    _, heading, offset = align_egocentric(
        poses, nose=align["nose"], tail=align["tail"], center=align["center"], keypoints=keypoints
    )
    X = X[bundle["input_columns"]]
    y = np.asarray(bundle["estimator"].predict(X), dtype=float).reshape(len(X), -1)
    aligned = merge_view(X.to_numpy(), y, bundle["view"])
    lifted = unalign_egocentric(aligned, heading, offset, n_dims=3)
    return lifted.reshape(len(X), -1, 3), float(np.mean(np.abs(y - y_true.to_numpy())))


def lift_xy(bundle, xy, keypoints):
    """Lift the bottom view from floor positions (mm) ``(n_frames, n_keypoints, 2)``.

    The floor positions get a zero height and go the way of 3D input: the bottom view's
    coordinates (and the alignment) do not depend on the height.
    """
    poses = np.concatenate([xy, np.zeros(xy.shape[:-1] + (1,))], axis=-1)
    return lift_poses3d(bundle, poses, keypoints)[0]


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
    from sklift.io import read_orthogonal_calibration, write_dlc

    progress = Progress(3)
    outs = _out_paths(args.out, args.detections, force=args.force)
    bundle = load_model(args.model)
    floor_map = center = None
    if args.calibration is not None:
        if bundle["view"] != "xy":
            raise CommandError("--calibration maps bottom-camera pixels: it needs an xy model")
        try:
            tri = read_orthogonal_calibration(check_input(args.calibration, "calibration file"))
        except ValueError as exc:
            raise CommandError(str(exc)) from exc
        floor_map = tri.floor_map
        if tri.bottom_camera is not None and tri.parallax_correction:
            bc = tri.bottom_camera
            center = np.asarray(getattr(bc, "center", bc), dtype=float)
    with progress.step(f"reading {len(args.detections)} file(s)"):
        inputs = [
            _read_input(p, bundle, likelihood_threshold=args.likelihood_threshold)
            for p in args.detections
        ]
    results = []
    with progress.step(f"lifting with the {bundle['model']} model (view {bundle['view']})"):
        for (kind, kps, values), path in zip(inputs, args.detections, strict=True):
            if kind == "3d":
                values, _ = fill_missing(values, np.zeros(len(values), int))
                _check_complete(values, kps, path)
                lifted, err = lift_poses3d(bundle, values, kps)
            else:
                if floor_map is not None:
                    values = np.asarray(floor_map.transform(values), dtype=float)
                values, _ = fill_missing(values, np.zeros(len(values), int))
                _check_complete(values, kps, path)
                lifted = lift_xy(bundle, values, kps)
                if center is not None:  # move x, y along the bottom camera's rays, re-lift
                    floor_xy = values
                    for _ in range(2):
                        scale = (lifted[..., 2] - center[2]) / (-center[2])
                        idx = [kps.index(k) for k in bundle["keypoints"]]
                        corrected = floor_xy.copy()
                        corrected[:, idx] = (
                            center[:2] + (floor_xy[:, idx] - center[:2]) * (scale[..., None])
                        )
                        lifted = lift_xy(bundle, corrected, kps)
                err = None
            results.append((lifted, err))
    with progress.step(f"writing {len(outs)} file(s)"):
        for (lifted, _), out in zip(results, outs, strict=True):
            with atomic_path(out) as tmp:
                write_dlc(poses_frame(lifted, bundle["keypoints"]), tmp)
    for (lifted, err), path, out in zip(results, args.detections, outs, strict=True):
        msg = f"{path}: {len(lifted)} frames lifted -> {out}"
        if err is not None:
            msg += f"; depth error against the file's own 3D (MPJPE): {err:.2f} mm"
        print(msg)
    return 0


def _check_complete(values, keypoints, path):
    bad = np.isnan(values).any(axis=(0, 2))
    if bad.any():
        names = [k for k, b in zip(keypoints, bad, strict=True) if b]
        raise CommandError(
            f"{str(path)!r}: keypoint(s) {names} have no reliable value in any frame; a lifter "
            "needs every keypoint"
        )
