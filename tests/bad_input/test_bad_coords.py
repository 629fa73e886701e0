"""Wrong coord names: ``prob``, ``score`` or ``Likelihood`` for ``likelihood``; ``X``, ``Y``;
``height`` for ``z``.

Each is an error naming the coord that came and the one expected, never a weight of 1 or a
silently dropped column.
"""

import re

import pandas as pd
import pytest
from _inputs import CAMERAS, SMALL, inputs
from _runner import case, check, cli_check, compare, params, returned, values


def renamed(d, new):
    """The session's detections with the coord ``likelihood`` named ``new``."""
    det = d.det.copy()
    det.columns = pd.MultiIndex.from_tuples(
        [
            (c, k, new if (coord == "likelihood" and c in CAMERAS) else coord)
            for c, k, coord in det.columns
        ],
        names=det.columns.names,
    )
    return det


def _ortho(d, new):
    from sklift.triangulation import OrthogonalTriangulator

    out = OrthogonalTriangulator.from_calibration(d.calib).fit_transform(d.keep(renamed(d, new)))
    return compare(out, d.ortho_ref, atol=1e-3)


def _dlt(d, new):
    from sklift.triangulation import DLTTriangulator

    return compare(
        DLTTriangulator(d.cameras).fit_transform(d.keep(renamed(d, new))), d.dlt_ref, atol=1e-3
    )


def _upper_xy(d):
    from sklift.triangulation import DLTTriangulator

    det = d.det.copy()
    det.columns = pd.MultiIndex.from_tuples(
        [(c, k, coord.upper() if coord in "xy" else coord) for c, k, coord in det.columns]
    )
    return compare(DLTTriangulator(d.cameras).fit_transform(d.keep(det)), d.dlt_ref, atol=1e-3)


def _read_prob(d):
    from sklift.io import read_dlc

    path = d.tmp("csv") / "prob.csv"
    path.write_text((d.root / "det_bottom.csv").read_text().replace("likelihood", "prob"))
    return returned(read_dlc(path))


def _cli_triangulate_prob(d):
    from sklift.io import read_dlc

    folder = d.tmp("prob")
    pairs, out = d.det_files(renamed(d, "prob"), folder), folder / "o.h5"
    return cli_check(
        "triangulate", *pairs, "--calibration", d.root / "cal.json", "--out", out,
        check=lambda res: compare(values(read_dlc(out)), values(d.ref_tri), atol=1e-3),
    )  # fmt: skip


def _cli_fit_height(d):
    t = d.truth.copy()
    t.columns = pd.MultiIndex.from_tuples([(k, "height" if c == "z" else c) for k, c in t.columns])
    folder = d.tmp("h")
    path = d.write_dlc(t, folder / "p.h5")
    return cli_check("fit", path, "--out", folder / "m.skops", *SMALL)


def _cli_lift_score(d):
    from sklift.io import read_dlc

    keypoints = d.truth_xy.columns.get_level_values(0).unique()
    t = d.truth_xy.copy()
    for k in keypoints:
        t[(k, "score")] = 0.99
    t = t[[(k, c) for k in keypoints for c in ("x", "y", "score")]]
    folder = d.tmp("s")
    path, out = d.write_dlc(t, folder / "xy.csv"), folder / "o.h5"
    return cli_check(
        "lift", d.model, path, "--out", out,
        check=lambda res: compare(values(read_dlc(out)), values(d.ref_lift)),
    )  # fmt: skip


CASES = [
    *(
        case(
            f"{name} coord {new!r} for likelihood",
            lambda d, fn=fn, new=new: fn(d, new),
            (re.escape(new), r"likelihood"),
        )
        for new in ("prob", "score", "confidence", "Likelihood", "lik", "pcutoff")
        for name, fn in (("OrthogonalTriangulator", _ortho), ("DLTTriangulator", _dlt))
    ),
    case("DLTTriangulator coords 'X', 'Y'", _upper_xy, (r"'x'|x, y|coord",)),
    case("read_dlc CSV coord 'prob'", _read_prob, (r"prob\.csv", r"prob", r"likelihood")),
    case("cli triangulate coord 'prob'", _cli_triangulate_prob, (r"prob", r"likelihood")),
    case("cli fit coords x, y, height", _cli_fit_height, (r"p\.h5", r"z")),
    case("cli lift 2D file coord 'score'", _cli_lift_score, (r"score", r"likelihood")),
]


@pytest.mark.parametrize("c", params(CASES))
def test_coords(c, tmp_path_factory):
    check(c, inputs(tmp_path_factory))
