"""No frames, one frame, too few: 0 frames are an error everywhere; 1 frame works where it can.

One frame is a correct result for the transformers, the triangulators and ``predict`` (ok),
and an error for fitting a lifter.  A 0-frame DataFrame written as CSV reads back (ok); as
``.h5`` (no table to write) it is an error.
"""

import numpy as np
import pytest
from _inputs import CAMERAS, EVAL, SMALL, inputs, lin, tcn
from _runner import (
    OK,
    bounded,
    case,
    check,
    cli_check,
    compare,
    ok,
    params,
    returned,
    silent,
    values,
)

ZERO = (r"0 frames|no frames|empty|0 sample|at least|minimum",)
ONE = (r"frame|sample|at least",)


def _make_lifting_data(d, n):
    from sklift.lifting import make_lifting_data

    X, y = make_lifting_data(d.Y3d.iloc[:n])
    if n == 0:
        return returned(X, "an empty result")
    ref_X, ref_y = make_lifting_data(d.Y3d)
    return compare(np.c_[values(X), values(y)], np.c_[values(ref_X), values(ref_y)][:1])


def _align(d, n):
    from sklift.preprocessing import align_egocentric

    kw = {"nose": "Nose", "tail": "Tail_0", "return_transform": False}
    out = align_egocentric(d.Y3d.iloc[:n], **kw)
    if n == 0:
        return returned(out, "an empty result")
    return compare(out, values(align_egocentric(d.Y3d, **kw))[:1])


def _scaler(d, n):
    from sklift.preprocessing import PoseScaler

    out = PoseScaler().fit_transform(values(d.Y3d)[:n])
    return returned(out) if n == 0 else bounded(out)


def _fill(d, n):
    from sklift.preprocessing import fill_gaps

    out = fill_gaps(values(d.Y3d)[:n])
    return returned(out) if n == 0 else compare(out, values(d.Y3d)[:1])


def _gap_filler(d, n):
    from sklift.preprocessing import GapFiller

    out = GapFiller().fit_transform(values(d.Y3d)[:n])
    return returned(out) if n == 0 else compare(out, values(d.Y3d)[:1])


def _confidence(d, n):
    from sklift.preprocessing import ConfidenceFilter

    out = ConfidenceFilter().fit_transform(d.det.iloc[:n])
    return returned(out) if n == 0 else ok(f"1 frame: shape {np.shape(out)}")


def _ortho(d, n):
    from sklift.triangulation import OrthogonalTriangulator

    out = OrthogonalTriangulator.from_calibration(d.calib).fit_transform(d.det.iloc[:n])
    return returned(out) if n == 0 else bounded(out[np.isfinite(out)], bound=1e3)


def _dlt(d, n):
    from sklift.triangulation import DLTTriangulator

    out = DLTTriangulator(d.cameras).fit_transform(d.det.iloc[:n])
    return returned(out) if n == 0 else compare(out, d.dlt_ref[:1])


def _lin_fit(d, n):
    return returned(lin().fit(values(d.lift_X)[:n], values(d.lift_y)[:n]), "a model")


def _tcn_predict(d, n):
    model = d.cached("tcn", lambda: tcn().fit(values(d.lift_X), values(d.lift_y)))
    out = model.predict(values(d.lift_X)[:n])
    return returned(out) if n == 0 else bounded(out)


def _vl_fit(d, n):
    from sklift.lifting import ViewLifter

    return returned(ViewLifter("xy", lin()).fit(d.X2d.iloc[:n], d.Y3d.iloc[:n]), "a model")


def _vl_predict(d, n):
    from sklift.lifting import ViewLifter

    model = d.cached("view_lifter_frames", lambda: ViewLifter("xy", lin()).fit(d.X2d, d.Y3d))
    out = model.predict(d.X2d.iloc[:n])
    if n == 0:
        shape = np.shape(out)
        return ok(f"empty, {shape}") if shape == (0, 18) else silent(f"0 frames gave {shape}")
    return compare(out, model.predict(d.X2d)[:1], atol=1e-4)


def _vl_fit_all_nan(d):
    from sklift.lifting import ViewLifter

    return returned(ViewLifter("xy", lin()).fit(d.X2d, d.Y3d * np.nan), "a model")


def _roundtrip_empty(d, suffix):
    """write_dlc of a 0-frame DataFrame, then read_dlc of the file it wrote."""
    from sklift.io import read_dlc, write_dlc

    path = d.tmp("e") / f"empty{suffix}"
    write_dlc(d.truth.iloc[:0], path)
    try:
        back = read_dlc(path)
    except ValueError as exc:
        return silent(f"write_dlc wrote a file that read_dlc refuses: {exc}")
    return ok("round trip") if back.shape == (0, 24) else silent(f"round trip gave {back.shape}")


def _files(d, n):
    """Files of n frames, as CSV (an empty DataFrame written to .h5 holds no table)."""
    from sklift.io import write_dlc

    folder = d.tmp(f"f{n}")
    write_dlc(d.det.iloc[:n], {c: folder / f"det_{c}.csv" for c in CAMERAS})
    write_dlc(d.truth.iloc[:n], folder / "p3d.csv")
    write_dlc(d.truth_xy.iloc[:n], folder / "xy.csv")
    return folder


def _cli_triangulate(d, n):
    from sklift.io import read_dlc

    folder = _files(d, n)
    out = folder / "o.h5"

    def judge(res):
        got = read_dlc(out)
        return silent(f"exit 0 on 0 frames: {got.shape}") if n == 0 else ok(f"{got.shape}")

    pairs = [f"{c}={folder / f'det_{c}.csv'}" for c in CAMERAS]
    return cli_check(
        "triangulate", *pairs, "--calibration", d.root / "cal.json", "--out", out, check=judge
    )


def _cli_fit(d, n):
    folder = _files(d, n)
    return cli_check("fit", folder / "p3d.csv", "--out", folder / "m.skops", *SMALL)


def _cli_lift(d, n):
    from sklift.io import read_dlc

    folder = _files(d, n)
    out = folder / "o.h5"

    def judge(res):
        got = read_dlc(out)
        return silent(f"exit 0 on 0 frames: {got.shape}") if n == 0 else bounded(got, bound=1e3)

    return cli_check("lift", d.model, folder / "xy.csv", "--out", out, check=judge)


def _cli_evaluate(d, n):
    folder = _files(d, n)
    return cli_check(
        "evaluate", folder / "p3d.csv", *EVAL, "--models", "linear", "--scenarios", "xy"
    )


def _cli_evaluate_short(d):
    """12 frames: fewer than a split needs."""
    from sklift.io import write_dlc

    folder = d.tmp("short")
    write_dlc(d.truth.iloc[:12], folder / "p3d.h5")
    return cli_check("evaluate", folder / "p3d.h5", *EVAL, "--scenarios", "xy")


# name: (case, whether one frame is a correct result)
API = {
    "make_lifting_data": (_make_lifting_data, True),
    "align_egocentric": (_align, True),
    "PoseScaler": (_scaler, True),
    "fill_gaps": (_fill, True),
    "GapFiller": (_gap_filler, True),
    "ConfidenceFilter": (_confidence, True),
    "OrthogonalTriangulator": (_ortho, True),
    "DLTTriangulator": (_dlt, True),
    "LinearLifter.fit": (_lin_fit, False),
    "TemporalConvLifter.predict": (_tcn_predict, True),
    "ViewLifter.fit": (_vl_fit, False),
    "ViewLifter.predict": (_vl_predict, True),
}
CLI = {
    "cli triangulate": (_cli_triangulate, True),
    "cli fit": (_cli_fit, False),
    "cli lift": (_cli_lift, True),
    "cli evaluate": (_cli_evaluate, False),
}
CLI_WORDS = (r"no frames|0 frames|empty|frame",)

CASES = [
    *(
        case(
            f"{name} {n} frames",
            lambda d, fn=fn, n=n: fn(d, n),
            ZERO if n == 0 else ONE,
            want=OK if n == 1 and one_ok else "clear error",
        )
        for n in (0, 1)
        for name, (fn, one_ok) in API.items()
    ),
    case(
        "ViewLifter.fit all-NaN poses",
        _vl_fit_all_nan,
        (r"NaN|missing|complete|finite|without any value",),
    ),
    case(
        "write_dlc 0 frames then read_dlc (.h5)",
        lambda d: _roundtrip_empty(d, ".h5"),
        (r"empty", r"frame"),
    ),
    case(
        "write_dlc 0 frames then read_dlc (.csv)",
        lambda d: _roundtrip_empty(d, ".csv"),
        want=OK,
    ),
    *(
        case(
            f"{name} {n} frames",
            lambda d, fn=fn, n=n: fn(d, n),
            CLI_WORDS,
            want=OK if n == 1 and one_ok else "clear error",
        )
        for n in (0, 1)
        for name, (fn, one_ok) in CLI.items()
    ),
    case("cli evaluate 12 frames", _cli_evaluate_short, (r"frame",)),
]


@pytest.mark.parametrize("c", params(CASES))
def test_frames(c, tmp_path_factory):
    check(c, inputs(tmp_path_factory))
