"""Text where numbers belong: a cell holding ``'abc'``, ``'n/a'``, ``'1,5'``, complex numbers.

Each is an error naming the column (and the file), with the text; a number written as text
(``'512.25'``) is that number (ok).
"""

import numpy as np
import pytest
from _inputs import SMALL, inputs
from _runner import OK, bounded, case, check, cli_check, compare, params, returned, values

WHERE = (r"nose|Nose|column|side1|bottom", r"abc|n/a|text|string|numer|number")


def det_with(d, cell, cam="side1"):
    """The session's detections with ``cell`` at frame 5 of ``cam``'s nose x."""
    det = d.det.copy()
    col = (cam, "nose", "x")
    det[col] = det[col].astype(object)
    det.loc[5, col] = cell
    return det


def _ortho(d, cell):
    from sklift.triangulation import OrthogonalTriangulator

    out = OrthogonalTriangulator.from_calibration(d.calib).fit_transform(
        d.keep(det_with(d, cell, "bottom"))
    )
    return compare(out, d.ortho_ref, atol=1e-3)


def _dlt(d, cell):
    from sklift.triangulation import DLTTriangulator

    out = DLTTriangulator(d.cameras).fit_transform(d.keep(det_with(d, cell)))
    return compare(out, d.dlt_ref, atol=1e-3)


def _numeric_string(d):
    from sklift.triangulation import DLTTriangulator

    out = DLTTriangulator(d.cameras).fit_transform(d.keep(det_with(d, "512.25")))
    return bounded(out[np.isfinite(out).all(axis=1)], bound=1e3)


def poses_str(d):
    poses = d.Y3d.copy()
    poses["Nose_x"] = poses["Nose_x"].astype(object)
    poses.loc[5, "Nose_x"] = "n/a"
    return d.keep(poses)


def _make_lifting_data(d):
    from sklift.lifting import make_lifting_data

    return returned(make_lifting_data(poses_str(d)))


def _scaler(d):
    from sklift.preprocessing import PoseScaler

    return returned(PoseScaler().fit_transform(poses_str(d)))


def _lin(d):
    from sklift.nn import LinearLifter

    model = LinearLifter(hidden_size=8, max_epochs=1, num_threads=1)
    return returned(model.fit(poses_str(d).iloc[:, :12], d.lift_y))


def _complex(d):
    from sklift.preprocessing import PoseScaler

    return returned(PoseScaler().fit_transform(values(d.Y3d) + 1j))


def csv_text(d, cell):
    """The bottom camera's DeepLabCut CSV with ``cell`` as frame 5's first x."""
    rows = (d.root / "det_bottom.csv").read_text().splitlines()
    row = rows[3 + 5].split(",")
    row[1] = cell
    rows[3 + 5] = ",".join(row)
    path = d.tmp("csv") / "det_bottom.csv"
    path.write_text("\n".join(rows) + "\n")
    return path


def _read_dlc(d, cell):
    from sklift.io import read_dlc

    return returned(read_dlc(csv_text(d, cell)))


def _cli_triangulate(d):
    return cli_check(
        "triangulate", *d.pairs("det_", bottom=csv_text(d, "abc")),
        "--calibration", d.root / "cal.json", "--out", d.tmp("o") / "o.h5",
    )  # fmt: skip


def _cli_fit(d):
    lines = (d.root / "truth3d.csv").read_text().splitlines()
    row = lines[3 + 5].split(",")
    row[2] = "abc"
    lines[3 + 5] = ",".join(row)
    path = d.tmp("csv") / "p3d.csv"
    path.write_text("\n".join(lines) + "\n")
    return cli_check("fit", path, "--out", d.tmp("o") / "m.skops", *SMALL)


CASES = [
    *(
        case(f"{name} string cell {cell!r}", lambda d, fn=fn, cell=cell: fn(d, cell), WHERE)
        for cell in ("abc", "n/a", "1,5")
        for name, fn in (("OrthogonalTriangulator", _ortho), ("DLTTriangulator", _dlt))
    ),
    case("DLTTriangulator numeric string cell", _numeric_string, WHERE, want=OK),
    case("make_lifting_data string cell", _make_lifting_data, WHERE),
    case("PoseScaler string cell", _scaler, WHERE),
    case("LinearLifter.fit string cell", _lin, (r"string|float|numer|number",)),
    case("PoseScaler complex numbers", _complex, (r"complex",)),
    *(
        case(
            f"read_dlc CSV text cell {cell!r}",
            lambda d, cell=cell: _read_dlc(d, cell),
            (r"det_bottom\.csv", r"nose|column|row"),
        )
        for cell in ("abc", "nan%")
    ),
    case(
        "read_dlc CSV decimal comma '\"1,5\"'",
        lambda d: _read_dlc(d, '"1,5"'),
        (r"det_bottom\.csv",),
    ),
    case("cli triangulate CSV text cell", _cli_triangulate, (r"det_bottom\.csv", r"nose|column")),
    case("cli fit 3D CSV text cell", _cli_fit, (r"p3d\.csv", r"abc|text|number|numer")),
]


@pytest.mark.parametrize("c", params(CASES))
def test_strings(c, tmp_path_factory):
    check(c, inputs(tmp_path_factory))
