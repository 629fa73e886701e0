"""Huge and infinite coordinates: one 1e30, 1e12, -1e30 or inf among clean values.

Each is an error naming the bound (or ``inf``) at the API and the command, never a result
that one value dominated.  ``sklift lift`` on a 2D file with ``inf`` lifts the others: an
``inf`` reads as a missing point there (ok).
"""

import numpy as np
import pytest
from _inputs import SMALL, inputs, lin, tcn, with_value
from _runner import OK, case, check, cli_check, compare, params, values

HUGE = {"1e30": 1e30, "1e12": 1e12, "-1e30": -1e30, "inf": np.inf}
WORDS = (r"1e\+?(30|12)|inf|beyond|bound|finite|large",)
ROWS = np.r_[0:5, 6:400]  # the rows without the bad value


def _make_lifting_data(d, v):
    from sklift.lifting import make_lifting_data

    X, y = make_lifting_data(d.keep(with_value(d.Y3d, v)))
    ref_X, ref_y = make_lifting_data(d.Y3d)
    return compare(np.c_[values(X), values(y)], np.c_[values(ref_X), values(ref_y)], rows=ROWS)


def _align(d, v):
    from sklift.preprocessing import align_egocentric

    out = align_egocentric(
        d.keep(with_value(d.Y3d, v)), nose="Nose", tail="Tail_0", return_transform=False
    )
    ref = align_egocentric(d.Y3d, nose="Nose", tail="Tail_0", return_transform=False)
    return compare(out, ref, rows=ROWS)


def _scaler(d, v):
    from sklift.preprocessing import PoseScaler

    out = PoseScaler().fit_transform(d.keep(values(with_value(d.Y3d, v))))
    return compare(out, PoseScaler().fit_transform(values(d.Y3d)), rows=ROWS)


def _fill(d, v):
    from sklift.preprocessing import fill_gaps

    X = values(d.Y3d).copy()
    X[6:9, 0] = np.nan
    ref = fill_gaps(X)
    X[5, 0] = v
    out = fill_gaps(d.keep(X))
    # Rows 6-8 are filled from row 5: NaN or near the clean fill is right.
    rest = np.r_[0:5, 6:400]
    return compare(values(out)[rest], values(ref)[rest], bad_rows=[5, 6, 7], bad_atol=20.0)


def _lin_clean(d):
    return d.cached("lin_clean", lambda: lin().fit(d.lift_X, d.lift_y))


def _lin_fit_y(d, v):
    model = lin().fit(d.lift_X, d.keep(with_value(d.lift_y, v)))
    return compare(model.predict(d.lift_X), _lin_clean(d).predict(d.lift_X), atol=5.0)


def _lin_fit_x(d, v):
    model = lin().fit(d.keep(with_value(d.lift_X, v)), d.lift_y)
    return compare(model.predict(d.lift_X), _lin_clean(d).predict(d.lift_X), atol=5.0)


def _lin_predict(d, v):
    model = _lin_clean(d)
    out = model.predict(d.keep(with_value(d.lift_X, v)))
    return compare(out, model.predict(d.lift_X), rows=ROWS)


def _tcn_fit(d, v):
    from _runner import bounded

    return bounded(tcn().fit(d.keep(with_value(d.lift_X, v)), d.lift_y).predict(d.lift_X))


def _view_lifter(d):
    from sklift.lifting import ViewLifter

    def make():
        model = ViewLifter("xy", lin()).fit(d.X2d, d.Y3d)
        return model, model.predict(d.X2d)

    return d.cached("view_lifter", make)


def _vl_fit(d, v):
    from sklift.lifting import ViewLifter

    model = ViewLifter("xy", lin()).fit(d.X2d, d.keep(with_value(d.Y3d, v, col=2)))
    return compare(model.predict(d.X2d), _view_lifter(d)[1], atol=5.0)


def _vl_predict(d, v):
    model, ref = _view_lifter(d)
    return compare(model.predict(d.keep(with_value(d.X2d, v))), ref, rows=ROWS)


def _ortho(d, v, cam):
    from sklift.triangulation import OrthogonalTriangulator

    det = d.det.copy()
    det[(cam, "nose", "x")] = det[(cam, "nose", "x")].astype(float)
    det.loc[5, (cam, "nose", "x")] = v
    out = OrthogonalTriangulator.from_calibration(d.calib).fit_transform(d.keep(det))
    return compare(out, d.ortho_ref, bad_rows=np.arange(2, 12), atol=1e-3)


def _dlt(d, v):
    from sklift.triangulation import DLTTriangulator

    det = d.det.copy()
    det.loc[5, ("side1", "nose", "x")] = v
    out = DLTTriangulator(d.cameras).fit_transform(d.keep(det))
    return compare(out, d.dlt_ref, bad_rows=[5], atol=1e-3)


def _dlt_function(d, v):
    from sklift.triangulation import triangulate_dlt

    pixels = np.asarray(d.session.pixels, dtype=float).copy()
    ref = triangulate_dlt(pixels, d.cameras).points
    pixels[5, 1, 0, 0] = v
    out = triangulate_dlt(d.keep(pixels), d.cameras).points
    return compare(out, ref, bad_rows=[5], atol=1e-3)


def _cli_fit(d, v):
    folder = d.tmp("fit")
    path = d.write_dlc(with_value(d.truth, v), folder / "poses.h5")
    return cli_check("fit", path, "--out", folder / "m.skops", *SMALL)


def _cli_lift(d, v):
    from sklift.io import read_dlc

    folder = d.tmp("lift")
    path, out = d.write_dlc(with_value(d.truth_xy, v), folder / "xy.csv"), folder / "o.h5"
    return cli_check(
        "lift", d.model, path, "--out", out,
        check=lambda res: compare(read_dlc(out), d.ref_lift, bad_rows=np.arange(40), bad_atol=20.0),
    )  # fmt: skip


def _cli_triangulate(d, v):
    from sklift.io import read_dlc

    folder = d.tmp("tri")
    det = d.det.copy()
    det.loc[5, ("bottom", "nose", "x")] = v
    pairs, out = d.det_files(det, folder), folder / "o.h5"
    return cli_check(
        "triangulate", *pairs, "--calibration", d.root / "cal.json", "--out", out,
        check=lambda res: compare(read_dlc(out), d.ref_tri, bad_rows=np.arange(2, 12), atol=1e-3),
    )  # fmt: skip


def _floor_map(d):
    from sklift.cameras import fit_floor_homography

    px = np.asarray(d.calib.floor_pixels, float).copy()
    px[0, 0] = 1e30
    fm = fit_floor_homography(d.keep(px), d.calib.floor_points[:, :2])
    ref = fit_floor_homography(d.calib.floor_pixels, d.calib.floor_points[:, :2])
    pixels = d.calib.floor_pixels
    return compare(fm.transform(pixels), ref.transform(pixels), atol=1.0)


API = {
    "make_lifting_data {} in a pose": _make_lifting_data,
    "align_egocentric {} in a pose": _align,
    "PoseScaler {} in X": _scaler,
    "fill_gaps {} beside a gap": _fill,
    "LinearLifter.fit {} in y": _lin_fit_y,
    "LinearLifter.fit {} in X": _lin_fit_x,
    "LinearLifter.predict {} in X": _lin_predict,
    "TemporalConvLifter.fit {} in X": _tcn_fit,
    "ViewLifter.fit {} in Y3d": _vl_fit,
    "ViewLifter.predict {} in X2d": _vl_predict,
    "OrthogonalTriangulator {} pixel (bottom)": lambda d, v: _ortho(d, v, "bottom"),
    "OrthogonalTriangulator {} pixel (side1)": lambda d, v: _ortho(d, v, "side1"),
    "DLTTriangulator {} pixel": _dlt,
    "triangulate_dlt {} pixel": _dlt_function,
}
CLI = {
    "cli fit {} in a 3D file": _cli_fit,
    "cli lift {} in a 2D file": _cli_lift,
    "cli triangulate {} pixel": _cli_triangulate,
}

CASES = [
    *(
        case(name.format(label), lambda d, fn=fn, v=v: fn(d, v), WORDS)
        for label, v in HUGE.items()
        for name, fn in API.items()
    ),
    *(
        case(
            name.format(label),
            lambda d, fn=fn, v=HUGE[label]: fn(d, v),
            WORDS,
            # An inf in a 2D file is a missing point: the other frames are lifted.
            want=OK if name.startswith("cli lift") and label == "inf" else "clear error",
        )
        for label in ("1e30", "1e12", "inf")
        for name, fn in CLI.items()
    ),
    case("fit_floor_homography 1e30 pixel", _floor_map, WORDS),
]


@pytest.mark.parametrize("c", params(CASES))
def test_huge(c, tmp_path_factory):
    check(c, inputs(tmp_path_factory))
