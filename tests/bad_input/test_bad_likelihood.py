"""Likelihoods on another scale (percent, negative, one cell above 1 or inf) and bad thresholds.

A likelihood outside [0, 1] and a threshold outside [0, 1] are errors naming them; a NaN
likelihood is a missing point, and SLEAP scores above 1 are kept (ok).
"""

import shutil

import numpy as np
import pytest
from _inputs import CAMERAS, inputs, xy_only
from _runner import OK, bounded, case, check, cli_check, compare, ok, params, returned, silent

WORDS = (r"likelihood|confidence|threshold",)
RANGE = r"\[0, ?1\]"
SCALES = {
    "percent (x100)": lambda s: s * 100,
    "negative (-0.5)": lambda s: s * 0 - 0.5,
    "one cell 1.5": lambda s: s.where(s.index != 5, 1.5),
    "one cell inf": lambda s: s.where(s.index != 5, np.inf),
}


def scaled(d, f):
    """The session's detections with every likelihood column mapped by ``f``."""
    det = d.det.copy()
    for c in CAMERAS:
        for k in d.keypoints:
            det[(c, k, "likelihood")] = f(det[(c, k, "likelihood")])
    return det


def _ortho(d, f):
    from sklift.triangulation import OrthogonalTriangulator

    out = OrthogonalTriangulator.from_calibration(d.calib).fit_transform(d.keep(scaled(d, f)))
    return compare(out, d.ortho_ref, atol=1e-3)


def _dlt(d, f):
    from sklift.triangulation import DLTTriangulator

    return compare(
        DLTTriangulator(d.cameras).fit_transform(d.keep(scaled(d, f))), d.dlt_ref, atol=1e-3
    )


def _nan_likelihood(d):
    """A NaN likelihood with finite pixels: weight 0, the point is missing (documented)."""
    from sklift.triangulation import DLTTriangulator

    det = d.det.copy()
    det.loc[5, ("side1", "nose", "likelihood")] = np.nan
    out = DLTTriangulator(d.cameras).fit_transform(d.keep(det))
    return bounded(out[np.isfinite(out).all(axis=1)])


def _confidence_filter(det):
    from sklift.preprocessing import ConfidenceFilter

    return ConfidenceFilter().set_output(transform="pandas").fit_transform(det)


def _filter_by_confidence(det):
    from sklift.preprocessing import filter_by_confidence

    return filter_by_confidence(det)


def _percent_filter(d, fn):
    out = fn(d.keep(scaled(d, lambda s: s * 100)))
    return compare(xy_only(out), xy_only(fn(d.det)))


def _threshold_filter(d, t):
    from sklift.preprocessing import ConfidenceFilter

    return returned(ConfidenceFilter(threshold=t).fit_transform(d.keep(d.det)))


def _threshold_function(d, t):
    from sklift.preprocessing import filter_by_confidence

    return returned(filter_by_confidence(d.keep(d.det), threshold=t))


def _ortho_threshold(d, param, t):
    from sklift.triangulation import OrthogonalTriangulator

    return returned(
        OrthogonalTriangulator.from_calibration(d.calib, **{param: t}).fit_transform(d.det)
    )


def _dlt_threshold(d):
    from sklift.triangulation import DLTTriangulator

    return returned(DLTTriangulator(d.cameras, likelihood_threshold=95).fit_transform(d.det))


def _percent_files(d):
    return d.det_files(scaled(d, lambda s: s * 100), d.tmp("pct"))


def _read_percent(d):
    from sklift.io import read_dlc

    return returned(read_dlc(_percent_files(d)[0].split("=", 1)[1]))


def _cli_percent(d):
    return cli_check(
        "triangulate", *_percent_files(d), "--calibration", d.root / "cal.json",
        "--out", d.tmp("o") / "o.h5",
    )  # fmt: skip


def _cli_triangulate_threshold(d, t):
    return cli_check(
        "triangulate", *d.pairs("det_"), "--calibration", d.root / "cal.json",
        "--likelihood-threshold", t, "--out", d.tmp("o") / "o.h5",
    )  # fmt: skip


def _cli_lift_threshold(d):
    return cli_check(
        "lift", d.model, d.root / "truth_xy.csv", "--likelihood-threshold", "-1",
        "--out", d.tmp("o") / "o.h5",
    )  # fmt: skip


def _cli_cylinder_threshold(d):
    return cli_check(
        "calibrate", "cylinder", *d.pairs("cal_"), "--heights", "10,40,70",
        "--floor-marks", d.root / "marks.csv", "--likelihood-threshold", "2",
        "--out", d.tmp("o") / "c.json",
    )  # fmt: skip


def _sleap_scores(d):
    """SLEAP point scores up to 1.4 are scores, not probabilities: kept as they are."""
    import h5py

    from sklift.io import read_sleap

    path = d.tmp("slp") / "scores.analysis.h5"
    shutil.copy(d.root / "bottom.analysis.h5", path)
    with h5py.File(path, "r+") as f:
        f["point_scores"][...] = f["point_scores"][...] * 1.4
    top = float(np.nanmax(read_sleap(path).xs("likelihood", axis=1, level=-1).to_numpy()))
    return ok(f"scores kept (max {top:.2f})") if top > 1 else silent(f"scores clipped to {top}")


THRESHOLD_WORDS = (r"threshold", r"1\.5|-1|95|nan|range|\[0, ?1\]|0 and 1")
CASES = [
    *(
        case(f"{est} likelihood {label}", lambda d, fn=fn, f=f: fn(d, f), WORDS)
        for label, f in SCALES.items()
        for est, fn in (("OrthogonalTriangulator", _ortho), ("DLTTriangulator", _dlt))
    ),
    case("DLTTriangulator NaN likelihood", _nan_likelihood, WORDS, want=OK),
    case(
        "ConfidenceFilter percent likelihoods",
        lambda d: _percent_filter(d, _confidence_filter),
        WORDS,
    ),
    case(
        "filter_by_confidence percent likelihoods",
        lambda d: _percent_filter(d, _filter_by_confidence),
        WORDS,
    ),
    *(
        case(f"{name}(threshold={t})", lambda d, fn=fn, t=t: fn(d, t), THRESHOLD_WORDS)
        for t in (1.5, -1, 95, float("nan"))
        for name, fn in (
            ("ConfidenceFilter", _threshold_filter),
            ("filter_by_confidence", _threshold_function),
        )
    ),
    case(
        "ConfidenceFilter(threshold='0.5')",
        lambda d: _threshold_filter(d, "0.5"),
        (r"threshold", r"str|float|real|number"),
    ),
    *(
        case(
            f"OrthogonalTriangulator({param}={t})",
            lambda d, param=param, t=t: _ortho_threshold(d, param, t),
            (param, r"1\.5|-1|range|\[0, ?1\]|0 and 1"),
        )
        for param in ("likelihood_threshold", "bottom_threshold")
        for t in (1.5, -1)
    ),
    case(
        "DLTTriangulator(likelihood_threshold=95)",
        _dlt_threshold,
        ("likelihood_threshold", r"95|range|\[0, ?1\]|0 and 1"),
    ),
    case("read_dlc percent likelihoods", _read_percent, (r"det_bottom", r"100|percent")),
    case(
        "cli triangulate percent likelihood files",
        _cli_percent,
        (r"det_bottom|bottom", r"100|percent"),
    ),
    *(
        case(
            f"cli triangulate --likelihood-threshold {t}",
            lambda d, t=t: _cli_triangulate_threshold(d, t),
            (r"--likelihood-threshold", RANGE),
        )
        for t in ("-1", "1.5", "95", "nan")
    ),
    case(
        "cli lift --likelihood-threshold -1",
        _cli_lift_threshold,
        (r"--likelihood-threshold", RANGE),
    ),
    case(
        "cli calibrate cylinder --likelihood-threshold 2",
        _cli_cylinder_threshold,
        (r"--likelihood-threshold", RANGE),
    ),
    case("read_sleap scores above 1", _sleap_scores, want=OK),
]


@pytest.mark.parametrize("c", params(CASES))
def test_likelihood(c, tmp_path_factory):
    check(c, inputs(tmp_path_factory))
