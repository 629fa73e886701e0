"""Training augmentation of ViewLifter: test error with and without each augmentation.

The bundled real mouse (``load_mouse3d``, origin github.com/talmolab/stac-mjx, BSD-3-Clause),
its 8 keypoints of ``benchmarks/paper.py``, the bottom view (x, y) -> 3D, the "quick" temporal
lifter.  Each setting of ``ViewLifter(augment=...)`` is scored on the blocked protocol
(``BlockShuffleSplit``: two held-out blocks of 10 % of the frames each, a gap of the window on
each side), test MPJPE (mm) of all keypoints' 3D poses, mean over the splits:

- ``none``: the training frames as they are;
- ``mirror``: plus their mirror image (left and right keypoints swapped, the body frame's
  lateral axis negated);
- ``scale``: plus a copy with the animal 0.9 to 1.1 times as large (one factor per 250
  frames);
- ``mirror+scale``: both copies.

Rotation about the vertical axis is not a setting: ViewLifter aligns every frame to the
body's heading from the 2D, so a rotated copy would be the same frame again (and
``make_virtual_views`` draws every azimuth for ``CameraLifter``).  Writes
``benchmarks/results/augment.json``.

    PYTHONPATH=$PWD python benchmarks/bench_augment.py           # ~10 min on 2 CPU cores
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

from _results import RESULTS, machine_info, write_results

from sklift.datasets import load_mouse3d
from sklift.lifting import make_view_lifter, view_coordinates
from sklift.model_selection import BlockShuffleSplit, evaluate_lifter

KEYPOINTS = ["Nose", "Ear_L", "Ear_R", "Forepaw_L", "Forepaw_R", "MTP_L", "MTP_R", "Tail_0"]
SETTINGS = {
    "none": (),
    "mirror": ("mirror",),
    "scale": ("scale",),
    "mirror+scale": ("mirror", "scale"),
}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n-splits", type=int, default=2)
    parser.add_argument("--n-jobs", type=int, default=2)
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)

    mouse = load_mouse3d(return_X=True, as_frame=True)
    Y = mouse.X[[f"{k}_{c}" for k in KEYPOINTS for c in "xyz"]]
    X = view_coordinates(Y, "xy")
    params = {"num_threads": 1} if args.n_jobs > 1 else {}
    probe = make_view_lifter("xy", "temporal", preset="quick")
    window = probe.lifter.window
    cv = BlockShuffleSplit(args.n_splits, test_size=0.2, n_blocks=2, gap=window, random_state=0)

    rows = []
    t0 = time.perf_counter()
    for name, augment in SETTINGS.items():
        model = make_view_lifter("xy", "temporal", preset="quick", random_state=0, **params)
        model.set_params(augment=augment, calibration_fraction=0.0, random_state=0)
        t = time.perf_counter()
        result = evaluate_lifter(model, X, Y, cv=cv, scoring="mpjpe", n_jobs=args.n_jobs)
        test = result.splits["test_error"]
        rows.append(
            {
                "setting": name,
                "augment": list(augment),
                "test_error_mm": round(float(test.mean()), 4),
                "test_error_std_mm": round(float(test.std(ddof=1)), 4),
                "splits_mm": [round(float(v), 4) for v in test],
                "wall_time_s": round(time.perf_counter() - t, 1),
            }
        )
        print(rows[-1], flush=True)
    base = rows[0]["test_error_mm"]
    for row in rows:
        row["ratio_to_none"] = round(row["test_error_mm"] / base, 3)
    payload = {
        "command": "benchmarks/bench_augment.py",
        "data": "load_mouse3d() (github.com/talmolab/stac-mjx, BSD-3-Clause), 3600 frames, "
        f"keypoints {KEYPOINTS}",
        "protocol": f"{cv!r}; test MPJPE (mm) of all keypoints' lifted 3D poses",
        "lifter": probe.lifter.get_params(),
        "rows": rows,
        "machine": machine_info(load_average_at_end=os.getloadavg()),
        "total_wall_time_s": round(time.perf_counter() - t0, 1),
    }
    write_results(args.out / "augment.json", payload)
    print(f"wrote {args.out / 'augment.json'}")


if __name__ == "__main__":
    main()
