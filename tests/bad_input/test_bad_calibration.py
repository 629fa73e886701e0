"""Broken calibrations: anipose TOML entries, Camera arguments, orthogonal calibration JSON keys.

Each is an error naming the file and the camera or key.  A TOML whose camera is a copy of
another is read with a warning naming both (ok).
"""

import json
import warnings

import numpy as np
import pytest
from _inputs import SMALL, inputs
from _runner import OK, case, check, cli_check, compare, ok, params, returned, silent

TOML_EDITS = {
    "fx = 0": [(r"^matrix = \[\[1200\.0", "matrix = [[0.0")],
    "fx < 0": [(r"^matrix = \[\[1200\.0", "matrix = [[-1200.0")],
    "fx = nan": [(r"^matrix = \[\[1200\.0", "matrix = [[nan")],
    "fy = inf": [
        (
            r"^matrix = \[\[1200\.0, 0\.0, 639\.5\], \[0\.0, 1200\.0",
            "matrix = [[1200.0, 0.0, 639.5], [0.0, inf",
        )
    ],
    "matrix 2x2": [(r"^matrix = .*$", "matrix = [[1200.0, 0.0], [0.0, 1200.0]]")],
    "matrix a string": [(r"^matrix = .*$", 'matrix = "1200"')],
    "distortion nan": [(r"^distortions = \[-0\.06", "distortions = [nan")],
    "distortion a string": [(r"^distortions = .*$", 'distortions = "none"')],
    "rotation nan": [(r"^rotation = \[0\.0", "rotation = [nan")],
    "rotation 2 values": [(r"^rotation = .*$", "rotation = [0.0, 0.0]")],
    "translation missing": [(r"^translation = .*$", "")],
    "size negative": [(r"^size = \[1280", "size = [-1280")],
    "name an int": [(r'^name = "bottom"', "name = 7")],
}
TOML_WORDS = (r"cal\.toml", r"bottom|cam_0")

CAMERA_ARGS = {
    "K fx=0": lambda d: {
        "K": np.asarray(d.cameras[0].K, float) * [[0, 1, 1], [1, 1, 1], [1, 1, 1]]
    },
    "K NaN": lambda d: {"K": np.full((3, 3), np.nan)},
    "R = 2 I": lambda d: {"R": 2 * np.eye(3)},
    "R a reflection": lambda d: {"R": np.diag([1.0, 1.0, -1.0])},
    "t NaN": lambda d: {"t": np.array([np.nan, 0, 0])},
    "dist 3 values": lambda d: {"dist": np.array([-0.06, 0.02, 0.001])},
    "K 2x2": lambda d: {"K": np.eye(2)},
}

HC = "height_calibrators"


def _set(*keys):
    """An edit that sets the calibration JSON's ``keys[:-1]`` entry to ``keys[-1]``."""

    def edit(d, cal):
        *path, last, value = keys
        for key in path:
            cal = cal[key]
        cal[last] = value

    return edit


def _bottom_camera_fx0(d, cal):
    """A calibration with a bottom camera (parallax correction), whose fx is 0."""
    from sklift.triangulation import OrthogonalTriangulator, write_orthogonal_calibration

    tri = OrthogonalTriangulator.from_calibration(
        d.calib, parallax_correction=True, bottom_camera=d.calib.rig["bottom"]
    )
    path = d.tmp("bc") / "c.json"
    write_orthogonal_calibration(tri, path)
    cal.clear()
    cal.update(json.loads(path.read_text()))
    cal["bottom_camera"]["camera"]["K"][0][0] = 0.0


# label: (edit, the words the error must hold)
JSON_EDITS = {
    "fx = 0 (bottom_camera)": (_bottom_camera_fx0, (r"bottom_camera", r"K|fx|focal")),
    "floor H all zeros": (_set("floor_map", "H", [[0] * 3] * 3), (r"\bH\b|floor", r"cal\.json")),
    "floor H NaN": (_set("floor_map", "H", 0, 0, np.nan), (r"\bH\b|floor", r"cal\.json")),
    "floor H 2x2": (_set("floor_map", "H", [[1, 0], [0, 1]]), (r"\bH\b|floor", r"cal\.json")),
    "height scale all 0": (_set(HC, "side1", "scale", [0.0, 0.0, 0.0]), (r"side1", r"scale")),
    "height scale negative": (_set(HC, "side1", "scale", [-1.0, 1.0, 1.0]), (r"side1", r"scale")),
    "height coef NaN": (_set(HC, "side1", "coef", 1, np.nan), (r"side1", r"coef")),
    "height coef too short": (_set(HC, "side1", "coef", [1.0, 2.0]), (r"side1", r"coef")),
    "height mean a string": (_set(HC, "side1", "mean", "zero"), (r"side1", r"mean")),
    "powers negative": (_set(HC, "side1", "powers", 1, 0, -1), (r"side1", r"powers")),
    'degree "two"': (_set(HC, "side1", "degree", "two"), (r"degree", r"side1")),
    "degree 2.5": (_set(HC, "side1", "degree", 2.5), (r"degree", r"side1")),
    "triangulator [1, 2]": (_set("triangulator", [1, 2]), (r"triangulator",)),
    "triangulator likelihood_threshold 5": (
        _set("triangulator", "likelihood_threshold", 5),
        (r"triangulator",),
    ),
    "triangulator span -3": (_set("triangulator", "span", -3), (r"triangulator",)),
    "triangulator unknown key": (_set("triangulator", "colour", "red"), (r"triangulator",)),
    'version "1"': (_set("version", "1"), (r"version",)),
    "version 99": (_set("version", 99), (r"version",)),
    'format "foo"': (_set("format", "foo"), (r"cal\.json",)),
    "height_calibrators missing": (lambda d, cal: cal.pop(HC), (HC,)),
    "height_calibrators empty": (_set(HC, {}), (HC,)),
    "height_calibrators a list": (_set(HC, [1, 2]), (HC,)),
    "bottom names no camera": (_set("bottom", "side9"), (r"side9",)),
    "rmse_mm a string": (_set("floor_map", "rmse_mm", "small"), (r"cal\.json",)),
}


def _read_toml(d, edit):
    from sklift.io import read_anipose_calibration

    return returned(read_anipose_calibration(d.toml_cal(edit)), "cameras")


def _cli_toml(d, edit):
    return cli_check(
        "triangulate", *d.pairs("det_"), "--calibration", d.toml_cal(edit),
        "--out", d.tmp("o") / "o.h5",
    )  # fmt: skip


def _duplicated_camera(d):
    """cam_1 a copy of cam_0 (documented: a warning naming both)."""
    from sklift.io import read_anipose_calibration

    text = d.cal_toml
    first = text.split("[cam_1]")[0].split("[cam_0]")[1]
    block1 = "[cam_1]" + text.split("[cam_1]")[1].split("[cam_2]")[0]
    text = text.replace(block1, "[cam_1]" + first.replace('"bottom"', '"side1"'))
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        read_anipose_calibration(d.toml_cal(text=text))
    named = [x for x in w if "bottom" in str(x.message) and "side1" in str(x.message)]
    return ok("warned, naming both") if named else silent("no warning for a copied camera")


def _truncated_toml(d):
    from sklift.io import read_anipose_calibration

    return returned(read_anipose_calibration(d.toml_cal(text=d.cal_toml[: len(d.cal_toml) // 3])))


def _camera(d, kw):
    from sklift.cameras import Camera

    base = d.cameras[0]
    args = {"name": "c", "K": base.K, "dist": base.dist, "R": base.R, "t": base.t, **kw(d)}
    return returned(Camera(**args), "a Camera")


def _dlt_toml_fx0(d):
    from sklift.triangulation import DLTTriangulator

    path = d.toml_cal(TOML_EDITS["fx = 0"])
    return returned(DLTTriangulator(str(path)).fit_transform(d.det))


def _floor_zeros(d):
    from sklift.cameras import FloorHomography

    return returned(FloorHomography(np.zeros((3, 3))).transform(np.ones((2, 2))), "points")


def _heights_nan(d):
    from sklift.cameras import calibrate_heights, fit_floor_homography

    fm = fit_floor_homography(d.calib.floor_pixels, d.calib.floor_points[:, :2])
    return returned(calibrate_heights(d.calib.detections, (10.0, np.nan, 70.0), fm))


def _heights_mapping(d, heights):
    from sklift.cameras import calibrate_heights, fit_floor_homography

    fm = fit_floor_homography(d.calib.floor_pixels, d.calib.floor_points[:, :2])
    return returned(calibrate_heights(d.calib.detections, heights, fm))


def _read_json(d, edit):
    from sklift.triangulation import read_orthogonal_calibration

    out = read_orthogonal_calibration(d.json_cal(edit)).fit_transform(d.det)
    return compare(out, d.ortho_ref, atol=1e-3)


def _cli_json(d, edit):
    from sklift.io import read_dlc

    out = d.tmp("o") / "o.h5"
    return cli_check(
        "triangulate", *d.pairs("det_"), "--calibration", d.json_cal(edit), "--out", out,
        check=lambda res: compare(read_dlc(out), d.ref_tri, atol=1e-3),
    )  # fmt: skip


def _json_text(d, which):
    text = json.dumps(d.cal_json)
    return {
        "truncated JSON": text[: len(text) // 2],
        "JSON list": "[1, 2]",
        "JSON null": "null",
        "JSON with a trailing comma": text[:-1] + ",}",
    }[which]


def _read_json_text(d, which):
    from sklift.triangulation import read_orthogonal_calibration

    return returned(read_orthogonal_calibration(d.json_cal(None, text=_json_text(d, which))))


def _cli_fit_json_text(d, which):
    path = d.json_cal(None, text=_json_text(d, which))
    return cli_check(
        "fit", d.root / "truth3d.h5", "--calibration", path, "--out", d.tmp("o") / "m.skops",
        *SMALL,
    )  # fmt: skip


CASES = [
    *(
        case(f"read_anipose_calibration {label}", lambda d, e=edit: _read_toml(d, e), TOML_WORDS)
        for label, edit in TOML_EDITS.items()
    ),
    *(
        case(
            f"cli triangulate --calibration TOML {label}",
            lambda d, e=TOML_EDITS[label]: _cli_toml(d, e),
            TOML_WORDS,
        )
        for label in ("fx = 0", "fx < 0", "distortion nan")
    ),
    case("read_anipose_calibration duplicated camera", _duplicated_camera, want=OK),
    case("read_anipose_calibration truncated TOML", _truncated_toml, (r"cal\.toml",)),
    *(
        case(
            f"Camera({label})", lambda d, kw=kw: _camera(d, kw), (r"K|R|t|dist|focal|rotation|fx",)
        )
        for label, kw in CAMERA_ARGS.items()
    ),
    case(
        "DLTTriangulator(cameras=TOML fx=0).fit",
        _dlt_toml_fx0,
        (r"cal\.toml|bottom", r"fx|focal|matrix"),
    ),
    case(
        "FloorHomography(H=zeros)",
        _floor_zeros,
        (r"H|homography", r"singular|invertible|zero|finite"),
    ),
    case("calibrate_heights heights with NaN", _heights_nan, (r"height",)),
    case(
        "calibrate_heights heights {marker: NaN}",
        lambda d: _heights_mapping(d, {"marker_0": 10.0, "marker_1": np.nan, "marker_2": 70.0}),
        (r"height",),
    ),
    case(
        "calibrate_heights heights {unknown marker: h}",
        lambda d: _heights_mapping(d, {"marker_0": 10.0, "marker_7": 40.0, "marker_2": 70.0}),
        (r"marker_7", r"keypoints"),
    ),
    *(
        case(f"read_orthogonal_calibration {label}", lambda d, e=edit: _read_json(d, e), words)
        for label, (edit, words) in JSON_EDITS.items()
    ),
    *(
        case(
            f"cli triangulate --calibration JSON {label}",
            lambda d, e=JSON_EDITS[label][0]: _cli_json(d, e),
            JSON_EDITS[label][1],
        )
        for label in (
            "height scale all 0",
            "height coef NaN",
            "triangulator [1, 2]",
            'degree "two"',
        )
    ),
    *(
        case(f"{prefix} {which}", lambda d, fn=fn, w=which: fn(d, w), (r"cal\.json",))
        for which in ("truncated JSON", "JSON list", "JSON null", "JSON with a trailing comma")
        for prefix, fn in (
            ("read_orthogonal_calibration", _read_json_text),
            ("cli fit --calibration", _cli_fit_json_text),
        )
    ),
]


@pytest.mark.parametrize("c", params(CASES))
def test_calibration(c, tmp_path_factory):
    check(c, inputs(tmp_path_factory))
