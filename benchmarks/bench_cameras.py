"""One view-invariant model against a model per camera, on the six real cameras of DANNCE.

The bundled real mouse (``load_mouse3d``, origin github.com/talmolab/stac-mjx, BSD-3-Clause;
the 8 keypoints of ``benchmarks/paper.py``) is put in the middle of the arena of the real
six-camera rig of DANNCE (``load_dannce_rig``, github.com/spoonsso/dannce, MIT): both are in
mm with the floor at z = 0.  Blocked protocol: every model trains on the first 80 % of the
recording and is tested on the last 20 %, a stretch it did not train near.  Every camera sees
the frames with its real lens distortion and 1 px of Gaussian detection noise.

- ``invariant``: one :class:`~sklift.lifting.CameraLifter` trained on the training frames
  seen through ``--views`` virtual cameras (``make_virtual_views``: random azimuth, elevation
  from -90 to 85 degrees, the rig's range of distances and focal lengths), never through the
  real cameras; it lifts every real camera with that camera's calibration.
  ``--ensemble N`` averages N such networks, each with its own seed (scikit-learn's
  ``BaggingRegressor`` without bootstrap: a deep ensemble), each trained on
  ``--ensemble-rows`` of the rows drawn at random (all of them by default).
- ``per_camera``: for each real camera, a CameraLifter with the same network trained on the
  training frames seen through that one camera (100 epochs: converged).
- ``mean``: for each real camera, the mean of the training targets (a DummyRegressor in
  place of the network): each keypoint on its line of sight at the mean relative depth.

Error: MPJPE (mm) of the lifted keypoints in the arena frame (``error``), and of the poses
relative to their centroid (``pose_error``: the shape, without the distance along the line
of sight).  Each of ``--seeds`` draws its own virtual cameras, pixel noise and network
initialisations; the table gives each figure as mean ± std over the seeds (one seed moves
the worst camera by more than 1 mm).  Writes ``benchmarks/results/cameras.json`` and
``cameras.md``.

    PYTHONPATH=$PWD python benchmarks/bench_cameras.py --jobs 2    # 3 seeds, ~12 min on 2 CPU cores
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np
import pandas as pd
from _results import RESULTS, machine_info, write_results
from joblib import Parallel, delayed
from sklearn.dummy import DummyRegressor
from sklearn.ensemble import BaggingRegressor

from sklift.datasets import load_dannce_rig, load_mouse3d, make_virtual_views
from sklift.lifting import CameraLifter
from sklift.nn import LinearLifter

KEYPOINTS = ["Nose", "Ear_L", "Ear_R", "Forepaw_L", "Forepaw_R", "MTP_L", "MTP_R", "Tail_0"]
NOISE_PX = 1.0


def lifter(max_epochs, hidden, seed=0):
    return LinearLifter(
        hidden_size=hidden,
        n_blocks=2,
        dropout=0.1,
        max_epochs=max_epochs,
        batch_size=256,
        num_threads=1,  # one thread: the machine's cores run other jobs too
        random_state=seed,
    )


def errors(P, truth):
    error = np.linalg.norm(P - truth, axis=-1).mean()
    centred = (P - P.mean(axis=1, keepdims=True)) - (truth - truth.mean(axis=1, keepdims=True))
    return float(error), float(np.linalg.norm(centred, axis=-1).mean())


def run_seed(seed, args, rig, train, test, arena):
    """Every model and figure of one seed: the virtual cameras, the pixel noise, the networks."""
    rng = np.random.default_rng(seed)

    def seen_by(cam, P):
        pixels = cam.project(P) + rng.normal(scale=NOISE_PX, size=P.shape[:2] + (2,))
        return pixels.reshape(len(P), -1)

    views = make_virtual_views(
        train, n_views=args.views, cameras=rig.cameras, noise=NOISE_PX, random_state=seed
    )
    t = time.perf_counter()
    # calibration_fraction=0: the model kept is the same, fitted once (no return_std needed).
    network = lifter(args.epochs, args.hidden, seed)
    if args.ensemble > 1:
        # A deep ensemble from scikit-learn's own meta-estimator: each member trains on
        # --ensemble-rows of the rows, drawn without replacement (all of them by default),
        # and has its own seed; the prediction is their mean.
        network = BaggingRegressor(
            network,
            n_estimators=args.ensemble,
            max_samples=args.ensemble_rows,
            bootstrap=False,
            random_state=seed,
        )
    invariant = CameraLifter(network, keypoints=KEYPOINTS, calibration_fraction=0.0)
    invariant.fit(views.X, views.y, camera=views.cameras, camera_index=views.camera_index)
    fit_time = time.perf_counter() - t
    print(f"seed {seed}: view-invariant model, {len(views.X)} rows, {fit_time:.0f} s", flush=True)

    rows = []
    y_train = train.reshape(len(train), -1)
    for cam in rig.cameras:
        X_train, X_test = seen_by(cam, train), seen_by(cam, test)
        offset = cam.center - arena
        row = {
            "camera": cam.name,
            "seed": seed,
            "elevation_deg": float(np.degrees(np.arcsin(offset[2] / np.linalg.norm(offset)))),
            "distance_mm": float(np.linalg.norm(offset)),
            "invariant_fit_s": round(fit_time, 1),
        }
        row["error_invariant"], row["pose_error_invariant"] = errors(
            invariant.predict(X_test, camera=cam).reshape(test.shape), test
        )
        t = time.perf_counter()
        per = CameraLifter(
            lifter(args.per_camera_epochs, args.hidden, seed), camera=cam, calibration_fraction=0.0
        )
        per.fit(X_train, y_train)
        row["per_camera_fit_s"] = round(time.perf_counter() - t, 1)
        row["error_per_camera"], row["pose_error_per_camera"] = errors(
            per.predict(X_test).reshape(test.shape), test
        )
        # Its error on its own training frames: a model that fits them well but not the
        # held-out stretch did not generalise to where the animal went next.
        row["train_error_per_camera"] = errors(per.predict(X_train).reshape(train.shape), train)[0]
        mean = CameraLifter(DummyRegressor(), camera=cam, calibration_fraction=0.0)
        mean = mean.fit(X_train, y_train)
        row["error_mean"], row["pose_error_mean"] = errors(
            mean.predict(X_test).reshape(test.shape), test
        )
        row["ratio"] = row["error_invariant"] / row["error_per_camera"]
        rows.append(row)
        print({k: round(v, 2) if isinstance(v, float) else v for k, v in row.items()}, flush=True)
    return rows, len(views.X)


COLUMNS = {
    "error_invariant": "one model, all cameras (mm)",
    "error_per_camera": "a model per camera (mm)",
    "ratio": "ratio",
    "error_mean": "mean pose (mm)",
    "pose_error_invariant": "pose error, one model (mm)",
    "pose_error_per_camera": "pose error, per camera (mm)",
    "train_error_per_camera": "per camera, on its training frames (mm)",
}


def summary(frame):
    """Per camera: its elevation, and each figure as mean +- std over the seeds."""
    grouped = frame.groupby("camera", sort=False)
    table = pd.DataFrame({"elevation (deg)": grouped["elevation_deg"].first().round(2)})
    for key, title in COLUMNS.items():
        mean, std = grouped[key].mean(), grouped[key].std(ddof=0)
        table[title] = [f"{m:.2f} ± {s:.2f}" for m, s in zip(mean, std, strict=True)]
    return table, grouped["error_invariant"].mean()


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--views", type=int, default=24)
    parser.add_argument("--epochs", type=int, default=20)
    parser.add_argument("--per-camera-epochs", type=int, default=100)
    parser.add_argument("--hidden", type=int, default=512)
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument(
        "--ensemble",
        type=int,
        default=1,
        help="networks averaged in the one model (BaggingRegressor, no bootstrap; default 1)",
    )
    parser.add_argument(
        "--ensemble-rows",
        type=float,
        default=1.0,
        help="the fraction of the rows each network of the ensemble trains on (default 1.0)",
    )
    parser.add_argument(
        "--jobs", type=int, default=1, help="seeds run at once (one core each; default 1)"
    )
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    t0 = time.perf_counter()

    rig = load_dannce_rig()
    mouse = load_mouse3d()
    poses = mouse.poses[:, [mouse.keypoints.index(k) for k in KEYPOINTS]].copy()
    arena = np.nanmean(rig.labels3d, axis=(0, 1))
    poses[..., :2] += arena[:2] - poses[..., :2].mean(axis=(0, 1))
    cut = int(0.8 * len(poses))
    train, test = poses[:cut], poses[cut:]
    results = Parallel(n_jobs=args.jobs)(
        delayed(run_seed)(seed, args, rig, train, test, arena) for seed in args.seeds
    )
    rows = [row for seed_rows, _ in results for row in seed_rows]
    frame = pd.DataFrame(rows)
    table, mean_error = summary(frame)
    per_seed_max = frame.groupby("seed")["error_invariant"].max()
    payload = {
        "command": "benchmarks/bench_cameras.py "
        + " ".join(
            f"--{k.replace('_', '-')} {' '.join(map(str, v)) if isinstance(v, list) else v}"
            for k, v in vars(args).items()
            if k != "out"
        ),
        "data": "load_mouse3d() (github.com/talmolab/stac-mjx, BSD-3-Clause), keypoints "
        f"{KEYPOINTS}, in the arena of load_dannce_rig() (github.com/spoonsso/dannce, MIT)",
        "protocol": "train on frames 0-2879, test on frames 2880-3599; 1 px detection noise; "
        "MPJPE (mm) in the arena frame (error) and relative to the centroid (pose_error); "
        "each seed draws its own virtual cameras, pixel noise and network initialisations",
        "seeds": args.seeds,
        "virtual_views": args.views,
        "training_rows_invariant": results[0][1],
        "lifter": lifter(args.epochs, args.hidden, args.seeds[0]).get_params(),
        "per_camera_max_epochs": args.per_camera_epochs,
        "rows": rows,
        "max_mean_error_invariant": float(mean_error.max()),
        "max_error_invariant_per_seed": {int(k): float(v) for k, v in per_seed_max.items()},
        "max_ratio": float(frame["ratio"].max()),
        "machine": machine_info(load_average_at_end=os.getloadavg()),
        "total_wall_time_s": round(time.perf_counter() - t0, 1),
    }
    md = table.to_markdown()
    write_results(args.out / "cameras.json", payload, markdown=md)
    print(md)
    print(f"wrote {args.out / 'cameras.json'} and cameras.md")


if __name__ == "__main__":
    main()
