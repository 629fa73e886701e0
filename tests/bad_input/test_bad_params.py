"""Bad parameters and options: zero, negative, fractional, unknown or contradictory values.

Each is an error naming the parameter (or the command's option, not the model parameter
behind it).  A 1-D ``y`` is fitted as one column (ok).
"""

import re

import numpy as np
import pytest
from _inputs import SMALL, inputs
from _runner import OK, case, check, cli_check, compare, params, returned, values


def _lin(**kw):
    from sklift.nn import LinearLifter

    return LinearLifter(**{"hidden_size": 8, "max_epochs": 1, "num_threads": 1, **kw})


def _tcn(**kw):
    from sklift.nn import TemporalConvLifter

    return TemporalConvLifter(
        **{"window": 9, "channels": 8, "max_epochs": 1, "num_threads": 1, **kw}
    )


def _xy(d):
    return values(d.lift_X), values(d.lift_y)


def _tri(name):
    import sklift.triangulation

    return getattr(sklift.triangulation, name)


def _pre(name):
    import sklift.preprocessing

    return getattr(sklift.preprocessing, name)


def _view_lifter(*args):
    from sklift.lifting import ViewLifter

    return ViewLifter(*args)


def _chunks(**kw):
    from sklift.model_selection import ChunkShuffleSplit

    return ChunkShuffleSplit(**kw)


# name (its parameter named in the error, when it has one): what is called with it
API = {
    "DLTTriangulator(n_jobs=0)": lambda d: _tri("DLTTriangulator")(d.cameras, n_jobs=0).fit_transform(d.det),
    "OrthogonalTriangulator(n_jobs=0)": lambda d: _tri("OrthogonalTriangulator")
    .from_calibration(d.calib, n_jobs=0)
    .fit_transform(d.det),
    "triangulate_dlt(n_jobs=0)": lambda d: _tri("triangulate_dlt")(
        np.zeros((5, 10, 2)) + 500, d.cameras, n_jobs=0
    ),
    "triangulate_orthogonal(n_jobs=0)": lambda d: _tri("triangulate_orthogonal")(
        d.det, d.ortho.floor_map, d.ortho.height_calibrators, n_jobs=0
    ),
    "DLTTriangulator(n_jobs=True)": lambda d: _tri("DLTTriangulator")(d.cameras, n_jobs=True).fit_transform(d.det),
    "DLTTriangulator(min_cameras=1)": lambda d: _tri("DLTTriangulator")(d.cameras, min_cameras=1).fit_transform(d.det),
    "triangulate_dlt(min_cameras=1)": lambda d: _tri("triangulate_dlt")(d.det, d.cameras, min_cameras=1),
    "triangulate_dlt(min_camera=3)": lambda d: _tri("triangulate_dlt")(d.det, d.cameras, min_camera=3),
    "DLTSettings(loss='bogus')": lambda d: _tri("triangulate_dlt")(d.det, d.cameras, settings=_tri("DLTSettings")(loss="bogus")),
    "LinearLifter(num_threads=0)": lambda d: _lin(num_threads=0).fit(*_xy(d)),
    "LinearLifter(max_epochs=0)": lambda d: _lin(max_epochs=0).fit(*_xy(d)),
    "LinearLifter(batch_size=0)": lambda d: _lin(batch_size=0).fit(*_xy(d)),
    "LinearLifter(hidden_size=0)": lambda d: _lin(hidden_size=0).fit(*_xy(d)),
    "LinearLifter(dropout=1.5)": lambda d: _lin(dropout=1.5).fit(*_xy(d)),
    "LinearLifter(lr=-1)": lambda d: _lin(lr=-1.0).fit(*_xy(d)),
    "LinearLifter(hidden_size=8.5)": lambda d: _lin(hidden_size=8.5).fit(*_xy(d)),
    "TemporalConvLifter(window=4)": lambda d: _tcn(window=4).fit(*_xy(d)),
    "TemporalConvLifter(window=0)": lambda d: _tcn(window=0).fit(*_xy(d)),
    "TemporalConvLifter(channels=0)": lambda d: _tcn(channels=0).fit(*_xy(d)),
    "TemporalConvLifter(filter_widths=(3, 0))": lambda d: _tcn(filter_widths=(3, 0)).fit(*_xy(d)),
    "LinearLifter y of 5 rows": lambda d: _lin().fit(_xy(d)[0], _xy(d)[1][:5]),
    "GapFiller(span=0)": lambda d: _pre("GapFiller")(span=0).fit_transform(_xy(d)[0]),
    "GapFiller(max_gap=-1)": lambda d: _pre("GapFiller")(max_gap=-1).fit_transform(_xy(d)[0]),
    "GapFiller(method='magic')": lambda d: _pre("GapFiller")(method="magic").fit_transform(_xy(d)[0]),
    "PoseScaler(n_dims=0)": lambda d: _pre("PoseScaler")(n_dims=0).fit_transform(_xy(d)[0]),
    "PoseScaler(per='frame')": lambda d: _pre("PoseScaler")(per="frame").fit_transform(_xy(d)[0]),
    "ViewRotator(angle=nan)": lambda d: _pre("ViewRotator")(angle=float("nan")).fit_transform(d.Y3d),
    "ViewRotator(axis='w')": lambda d: _pre("ViewRotator")(axis="w").fit_transform(d.Y3d),
    "EgocentricAligner(nose=tail)": lambda d: _pre("EgocentricAligner")(nose="Nose", tail="Nose").fit_transform(d.Y3d),
    "align_egocentric(nose=0, tail=0)": lambda d: _pre("align_egocentric")(values(d.Y3d), nose=0, tail=0),
    "EgocentricAligner(nose='Snout')": lambda d: _pre("EgocentricAligner")(nose="Snout", tail="Tail_0").fit_transform(d.Y3d),
    "ViewLifter(view='ab')": lambda d: _view_lifter("ab").fit(d.X2d, d.Y3d),
    "ViewLifter(lifter=PoseScaler())": lambda d: _view_lifter("xy", _pre("PoseScaler")()).fit(d.X2d, d.Y3d),
    "ViewLifter X2d of 3 columns": lambda d: _view_lifter("xy", _lin()).fit(values(d.X2d)[:, :3], d.Y3d),
    "ChunkShuffleSplit(chunk_size=0)": lambda d: list(_chunks(chunk_size=0).split(_xy(d)[0])),
    "ChunkShuffleSplit(test_size=1.5)": lambda d: list(_chunks(chunk_size=10, test_size=1.5).split(_xy(d)[0])),
    "ChunkShuffleSplit(n_splits=0)": lambda d: list(_chunks(chunk_size=10, n_splits=0).split(_xy(d)[0])),
}  # fmt: skip


def _param_words(name):
    """The parameter a name like ``LinearLifter(dropout=1.5)`` sets, as the error's word."""
    if "(" not in name or "=" not in name:
        return ()
    return (re.escape(re.split(r"[(=]", name.split("(", 1)[-1])[0]),)


def _one_d_y(d):
    """LinearLifter.fit(X, 1-D y) equals the fit on y as one column."""
    X, y = _xy(d)
    flat = _lin(n_blocks=1, random_state=0).fit(X, y[:, 0]).predict(X)
    column = _lin(n_blocks=1, random_state=0).fit(X, y[:, :1]).predict(X)
    return compare(np.reshape(flat, (len(X), -1)), column, atol=1e-5)


def _cylinder(d, *options):
    return [
        "calibrate", "cylinder", *d.pairs("cal_"), "--floor-marks", d.root / "marks.csv",
        *options, "--out", d.tmp("o") / "c.json",
    ]  # fmt: skip


def _triangulate(d, *options, calibration="cal.toml", pairs=None):
    pairs = d.pairs("det_") if pairs is None else pairs
    return [
        "triangulate", *pairs, "--calibration", d.root / calibration, *options,
        "--out", d.tmp("o") / "t.h5",
    ]  # fmt: skip


def _fit(d, *options):
    return ["fit", d.root / "truth3d.h5", "--out", d.tmp("o") / "m.skops", *options]


# name: (the command's arguments, the words its error must hold)
CLI = {
    "cli triangulate --jobs 0": (lambda d: _triangulate(d, "--jobs", "0"), (r"--jobs",)),
    **{
        f"cli fit {opt} {value}": (
            lambda d, opt=opt, value=value: _fit(d, "--preset", "small", opt, value),
            (r"window",) if opt == "--window" else (opt,),
        )
        for opt, value in (
            ("--epochs", "0"),
            ("--window", "4"),
            ("--threads", "0"),
            ("--batch-size", "0"),
            ("--channels", "-1"),
            ("--window", "nine"),
        )
    },
    "cli fit --hidden 0 --model linear": (
        lambda d: _fit(d, "--preset", "small", "--model", "linear", "--hidden", "0"),
        (r"--hidden",),
    ),
    "cli fit --nose tailbase --tail tailbase": (
        lambda d: _fit(d, *SMALL, "--nose", "tailbase", "--tail", "tailbase"),
        (r"nose|tail",),
    ),
    "cli fit --keypoints nose,nose": (
        lambda d: _fit(d, *SMALL, "--keypoints", "nose,nose"),
        (r"nose",),
    ),
    "cli evaluate --splits 0": (
        lambda d: ["evaluate", d.root / "truth3d.h5", "--preset", "small", "--splits", "0"],
        (r"--splits",),
    ),
    "cli calibrate cylinder --degree two": (
        lambda d: _cylinder(d, "--heights", "10,40,70", "--degree", "two"),
        (r"--degree",),
    ),
    "cli calibrate cylinder --heights 10,40 (3 markers)": (
        lambda d: _cylinder(d, "--heights", "10,40"),
        (r"--heights|height", r"marker"),
    ),
    "cli calibrate cylinder --heights 10,nan,70": (
        lambda d: _cylinder(d, "--heights", "10,nan,70"),
        (r"--heights|height", r"nan|finite"),
    ),
    "cli triangulate camera given twice": (
        lambda d: _triangulate(
            d,
            calibration="cal.json",
            pairs=[*d.pairs("det_"), f"bottom={d.root / 'det_bottom.h5'}"],
        ),
        (r"bottom", r"twice"),
    ),
    "cli triangulate --cameras unknown": (
        lambda d: _triangulate(d, "--cameras", "bottom,nope"),
        (r"nope",),
    ),
    "cli triangulate --side-tolerance -5": (
        lambda d: _triangulate(d, "--side-tolerance", "-5", calibration="cal.json"),
        (r"--side-tolerance",),
    ),
    "cli triangulate --reject-views 0": (
        lambda d: _triangulate(d, "--reject-views", "0"),
        (r"--reject-views",),
    ),
}

CASES = [
    *(case(name, lambda d, fn=fn: returned(fn(d)), _param_words(name)) for name, fn in API.items()),
    case("LinearLifter 1-D y", _one_d_y, want=OK),
    *(
        case(name, lambda d, args=args: cli_check(*args(d)), words)
        for name, (args, words) in CLI.items()
    ),
]


@pytest.mark.parametrize("c", params(CASES))
def test_params(c, tmp_path_factory):
    check(c, inputs(tmp_path_factory))
