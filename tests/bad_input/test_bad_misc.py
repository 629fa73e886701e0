"""The metrics and movement's Dataset; the real DeepLabCut files of ``../shared/data``.

A metric given a NaN, 1e30 or inf in ``y_pred`` is an error naming it; the real files read
(ok), and given to a model or a rig they do not fit they are errors saying why.  The cases
on the real files skip without ``../shared/data`` (the ``shared_data`` fixture).
"""

import numpy as np
import pytest
from _inputs import inputs, with_value
from _runner import case, check, cli_check, ok, params, returned, silent, values

HUGE_WORDS = (r"1e\+?(30|12)|inf|beyond|bound|finite|large",)
PUPS = "dlc_labeled_data_pups_collecteddata.csv"
DEEPOF = "dlc_topview_square_arena_deepof.h5"


def _metric(d, name, value):
    import sklift.metrics

    Y = values(d.Y3d)
    pred = Y + 1.0
    pred[5, 0] = value
    score = getattr(sklift.metrics, name)(Y, d.keep(pred, "y_pred"), n_dims=3)
    return ok(f"score {score:.3g}") if np.isfinite(score) and score < 1e3 else silent(f"{score}")


def _mpjpe(d, *args, **kw):
    from sklift.metrics import mpjpe

    return returned(mpjpe(*args, **kw))


def _from_movement(d):
    from sklift.io import from_movement

    return returned(from_movement(d.Y3d))


def _to_movement(d):
    from sklift.io import to_movement

    return returned(to_movement(d.keep(with_value(d.Y3d, 1e30))))


CASES = [
    *(
        case(
            f"{name} y_pred with {label}",
            lambda d, n=name, v=value: _metric(d, n, v),
            (r"y_pred", r"NaN|inf|finite|beyond|1e\+?30"),
        )
        for label, value in (("NaN", np.nan), ("1e30", 1e30), ("inf", np.inf))
        for name in ("mpjpe", "p_mpjpe")
    ),
    case(
        "mpjpe shapes differ",
        lambda d: _mpjpe(d, values(d.Y3d), values(d.Y3d)[:, :-3], n_dims=3),
        (r"shape",),
    ),
    case(
        "mpjpe n_dims=4",
        lambda d: _mpjpe(d, values(d.Y3d), values(d.Y3d), n_dims=4),
        (r"n_dims|4",),
    ),
    case("from_movement of a DataFrame", _from_movement, (r"Dataset|movement",)),
    case("to_movement 1e30 in a pose", _to_movement, HUGE_WORDS),
]


@pytest.mark.parametrize("c", params(CASES))
def test_misc(c, tmp_path_factory):
    check(c, inputs(tmp_path_factory))


def _read(d, name, **kw):
    from sklift.io import read_detections

    return ok(f"read {read_detections(d.shared / name, **kw).shape}")


def _individual(d):
    from sklift.io import read_dlc

    return returned(read_dlc(d.shared / PUPS, individual="nobody"))


def _cli_triangulate_bottom(d, name):
    return cli_check(
        "triangulate", *d.pairs("det_", bottom=d.shared / name),
        "--calibration", d.root / "cal.json", "--out", d.tmp("o") / "o.h5",
    )  # fmt: skip


REAL = [
    case("read_detections real DeepLabCut .h5 (deepof)", lambda d: _read(d, DEEPOF), want="ok"),
    case("read_detections real labels .csv (pups)", lambda d: _read(d, PUPS), want="ok"),
    case(
        "read_dlc real labels individual='nobody'",
        _individual,
        (r"nobody", r"single|pup"),
    ),
    case(
        "cli lift real deepof file with a model of other keypoints",
        lambda d: cli_check("lift", d.model, d.shared / DEEPOF, "--out", d.tmp("o") / "o.h5"),
        (r"keypoint", r"nose|tailbase"),
    ),
    case(
        "cli triangulate real deepof file as the bottom camera",
        lambda d: _cli_triangulate_bottom(d, DEEPOF),
        (r"keypoint|bodypart|frame count",),
    ),
    case(
        "cli triangulate real pups labels (several individuals)",
        lambda d: _cli_triangulate_bottom(d, PUPS),
        (r"individual",),
    ),
]


@pytest.mark.parametrize("c", params(REAL))
def test_real_files(c, tmp_path_factory, shared_data):
    bad = inputs(tmp_path_factory)
    bad.shared = shared_data
    check(c, bad)
