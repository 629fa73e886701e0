"""Calibration files and cameras that used to read silently wrong (issue 24).

A key given twice in the orthogonal JSON, a camera entry copied from another, an image size
that is no image size, and a likelihood threshold that leaves no calibration detection: each
is now a clear error or warning that names the file, the cameras or the option.
"""

import copy
import json
import re
import warnings

import numpy as np
import pandas as pd
import pytest

from sklift.cameras import Camera, HeightCalibrator, calibrate_heights, fit_floor_homography
from sklift.cli import main
from sklift.datasets import simulate_calibration_session
from sklift.io import read_anipose_calibration, write_anipose_calibration, write_dlc
from sklift.io._copies import warn_copied_cameras
from sklift.triangulation import (
    OrthogonalTriangulator,
    read_orthogonal_calibration,
    write_orthogonal_calibration,
)

SIDES = ("side1", "side2", "side3", "side4")


@pytest.fixture(scope="module")
def calib():
    return simulate_calibration_session(n_positions=20, random_state=0)


@pytest.fixture(scope="module")
def floor(calib):
    return fit_floor_homography(calib.floor_pixels, calib.floor_points)


@pytest.fixture(scope="module")
def calibration_dict(calib, tmp_path_factory):
    """The orthogonal calibration file's content, with camera positions (camera_distance)."""
    floor = fit_floor_homography(calib.floor_pixels, calib.floor_points)
    heights = calibrate_heights(
        calib.detections,
        calib.heights,
        floor,
        calibrator=HeightCalibrator(distance="camera_distance"),
        camera_positions={c: calib.rig[c] for c in SIDES},
        cv=None,
    )
    path = tmp_path_factory.mktemp("cal") / "calibration.json"
    write_orthogonal_calibration(OrthogonalTriangulator(floor, heights.calibrators), path)
    return json.loads(path.read_text())


def _dumps_with_repeat(data, where, key, value):
    """``data`` as JSON text whose object at ``where`` (keys from the top) ends with ``key`` again."""
    data = copy.deepcopy(data)
    obj = data
    for k in where:
        obj = obj[k]
    pairs = [*obj.items(), (key, value)]
    text = "{" + ", ".join(f"{json.dumps(k)}: {json.dumps(v)}" for k, v in pairs) + "}"
    if not where:
        return text
    parent = data
    for k in where[:-1]:
        parent = parent[k]
    parent[where[-1]] = "@@repeat@@"
    return json.dumps(data).replace('"@@repeat@@"', text)


# ----------------------------------------------------------------------------------------------
# 1. A key twice in the orthogonal JSON
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("where", "key", "value_of"),
    [
        pytest.param(("height_calibrators",), "side1", "side2", id="camera"),
        pytest.param((), "bottom", None, id="top-level"),
        pytest.param(("triangulator",), "span", None, id="setting"),
        pytest.param(("height_calibrators", "side3"), "coef", None, id="inside-a-camera"),
    ],
)
def test_orthogonal_calibration_refuses_a_key_given_twice(
    calibration_dict, tmp_path, where, key, value_of
):
    # "side1" then "side2"'s table again under "side1": json keeps the last, so side1 went
    # through side2's polynomial (32.5 mm off in the issue) without a word.
    obj = calibration_dict
    for k in where:
        obj = obj[k]
    value = obj[value_of] if value_of else obj[key]
    path = tmp_path / "calibration.json"
    path.write_text(_dumps_with_repeat(calibration_dict, where, key, value))
    message = rf"{re.escape(repr(str(path)))} has the key {key!r} twice in one JSON object"
    with pytest.raises(ValueError, match=message) as info:
        read_orthogonal_calibration(path)
    assert "Remove or rename" in str(info.value)


def test_orthogonal_calibration_without_repeats_still_reads(calibration_dict, tmp_path):
    path = tmp_path / "calibration.json"
    path.write_text(json.dumps(calibration_dict))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        tri = read_orthogonal_calibration(path)
    assert sorted(tri.height_calibrators) == list(SIDES)


def test_anipose_calibration_refuses_a_key_given_twice(tmp_path):
    # TOML forbids it, and tomllib says so: the reader names the file (this held before).
    cam = Camera("a", np.diag([900.0, 900.0, 1.0]), None, np.eye(3), [0, 0, 500])
    path = tmp_path / "calibration.toml"
    write_anipose_calibration([cam], path)
    path.write_text(path.read_text().replace('name = "a"\n', 'name = "a"\nname = "b"\n'))
    with pytest.raises(ValueError, match=rf"{re.escape(str(path))} is not a valid TOML file"):
        read_anipose_calibration(path)


# ----------------------------------------------------------------------------------------------
# 2. A camera entry copied from another: one rule, one message, in every reader
# ----------------------------------------------------------------------------------------------

_COPY = (
    r"{path}: cameras 'side1' and 'side2' have the same {what}: one entry is probably a copy "
    r"of the other, and that camera is then triangulated with the other's calibration\. "
    r"Leave one out \(sklift triangulate --cameras \.\.\.\) or calibrate again\."
)


def _copied_orthogonal(calibration_dict, path):
    data = copy.deepcopy(calibration_dict)
    data["height_calibrators"]["side2"] = data["height_calibrators"]["side1"]
    path.write_text(json.dumps(data))
    return read_orthogonal_calibration, "height polynomial"


def _copied_anipose(calibration_dict, path):
    rig = simulate_calibration_session(n_positions=3, random_state=0).rig
    cams = [rig["bottom"], rig["side1"], rig["side1"].replace(name="side2"), rig["side3"]]
    write_anipose_calibration(cams, path)
    return read_anipose_calibration, "intrinsics and extrinsics"


@pytest.mark.parametrize(
    ("copied", "suffix"),
    [
        pytest.param(_copied_orthogonal, ".json", id="orthogonal-json"),
        pytest.param(_copied_anipose, ".toml", id="anipose-toml"),
    ],
)
def test_every_calibration_reader_warns_about_a_copied_camera(
    calibration_dict, tmp_path, copied, suffix
):
    path = tmp_path / f"calibration{suffix}"
    reader, what = copied(calibration_dict, path)
    message = _COPY.format(path=re.escape(str(path)), what=re.escape(what) + r"[^:]*")
    with pytest.warns(UserWarning, match=message) as record:
        reader(path)
    assert len(record) == 1  # one pair, one warning
    assert record[0].filename == __file__  # at the caller's line


def test_orthogonal_calibration_warns_about_a_copied_camera_position(calibration_dict, tmp_path):
    # The polynomial differs but the camera it measures distances from was pasted over.
    data = copy.deepcopy(calibration_dict)
    cals = data["height_calibrators"]
    cals["side3"]["camera_position"] = cals["side1"]["camera_position"]
    path = tmp_path / "calibration.json"
    path.write_text(json.dumps(data))
    with pytest.warns(UserWarning, match=r"cameras 'side1' and 'side3' have the same camera_pos"):
        read_orthogonal_calibration(path)


def test_copied_camera_rule():
    a = [1.0, 2.0, np.nan, 1e6]
    values = {
        "a": a,
        "b": [1.0, 2.0, np.nan, 1e6 * (1 + 1e-12)],  # the same to rounding, NaN included
        "c": [1.0, 2.0, np.nan, 1e6 + 1.0],  # 1 in 1e6 apart: a camera of its own
        "d": a[:3],  # another length: never the same
    }
    with pytest.warns(UserWarning, match="f.json: cameras 'a' and 'b' have the same x") as record:
        pairs = warn_copied_cameras(values, "f.json", "x")
    assert pairs == [("a", "b")] and len(record) == 1
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert warn_copied_cameras({"a": a}, "f.json", "x") == []


# ----------------------------------------------------------------------------------------------
# 3. The image size: one rule for Camera and the TOML reader
# ----------------------------------------------------------------------------------------------

_BAD_SIZES = [
    pytest.param((0, 0), "(0, 0)", id="zero"),
    pytest.param((-640, 480), "(-640, 480)", id="negative"),
    pytest.param((640, 480, 3), "3 value(s): (640, 480, 3) (an image array's shape", id="shape"),
    pytest.param((np.nan, 480), "(nan, 480)", id="nan"),
    pytest.param((640.5, 480), "(640.5, 480)", id="fraction"),
    pytest.param(("640", 480), "('640', 480)", id="text"),
    pytest.param(640, "int 640", id="one-number"),
]
_EXPECTED = "size must be the image size (width, height) in px, two positive integers, got "


@pytest.mark.parametrize(("size", "got"), _BAD_SIZES)
def test_camera_refuses_a_size_that_is_no_image_size(size, got):
    with pytest.raises(ValueError) as info:
        Camera("side1", np.diag([900.0, 900.0, 1.0]), None, np.eye(3), [0, 0, 500], size=size)
    assert str(info.value).startswith(f"Camera 'side1' {_EXPECTED}{got}")


@pytest.mark.parametrize(("size", "got"), _BAD_SIZES)
def test_anipose_reader_refuses_the_same_sizes(tmp_path, size, got):
    cam = Camera("a", np.diag([900.0, 900.0, 1.0]), None, np.eye(3), [0, 0, 500])
    path = tmp_path / "calibration.toml"
    write_anipose_calibration([cam], path)
    toml_size = (
        json.dumps(list(size)).replace("NaN", "nan") if np.iterable(size) else json.dumps(size)
    )
    path.write_text(path.read_text().replace('name = "a"\n', f'name = "a"\nsize = {toml_size}\n'))
    with pytest.raises(ValueError) as info:
        read_anipose_calibration(path)
    assert str(info.value).startswith(f"{path} [cam_0] {_EXPECTED}")  # Camera's rule and words


@pytest.mark.parametrize(
    "size", [(640, 480), (640.0, 480.0), np.array([640, 480]), (np.int64(640), np.float32(480))]
)
def test_camera_takes_two_whole_numbers_as_its_size(size):
    cam = Camera("c", np.diag([900.0, 900.0, 1.0]), None, np.eye(3), [0, 0, 500], size=size)
    assert cam.size == (640, 480)
    assert all(type(s) is int for s in cam.size)


# ----------------------------------------------------------------------------------------------
# 4. A likelihood threshold that leaves too few calibration detections
# ----------------------------------------------------------------------------------------------


def test_calibrate_heights_names_the_threshold_that_left_nothing(calib, floor):
    # Before: scikit-learn's "Found array with 0 sample(s) (shape=(0, 3))".
    message = (
        r"Height calibration of camera 'side1': 0 of its \d+ marker detections pass "
        r"likelihood_threshold=1, at 0 distinct height\(s\), and the polynomial needs markers "
        r"at 3 or more heights .* The likelihoods reach 0\.9\d+ for the markers and 0\.9\d+ for "
        r"the base: lower likelihood_threshold\."
    )
    with pytest.raises(ValueError, match=message):
        calibrate_heights(calib.detections, calib.heights, floor, likelihood_threshold=1.0)


def test_from_calibration_names_its_own_threshold_parameter(calib):
    from sklift.triangulation import OrthogonalTriangulator

    with pytest.raises(ValueError, match=r"pass calibration_threshold=1,") as info:
        OrthogonalTriangulator.from_calibration(calib, calibration_threshold=1.0)
    assert "likelihood_threshold" not in str(info.value)


def test_calibrate_heights_counts_the_detections_that_passed(calib, floor):
    # side2's top two markers are unsure: one height is left, the polynomial needs three.
    detections = calib.detections.copy()
    for marker in ("marker_1", "marker_2"):
        detections[("side2", marker, "likelihood")] = 0.5
    n_frames = len(detections)
    message = rf"'side2': \d+ of its {3 * n_frames} marker detections pass likelihood_threshold=0.95, at 1 "
    with pytest.raises(ValueError, match=message):
        calibrate_heights(detections, calib.heights, floor)
    # With a lower threshold, they count again.
    result = calibrate_heights(detections, calib.heights, floor, likelihood_threshold=0.4, cv=None)
    assert sorted(result.calibrators) == list(SIDES)


def test_calibrate_heights_blames_no_threshold_for_missing_markers(calib, floor):
    # Too few markers whatever their likelihood: the calibrator's own message, not the threshold.
    detections = calib.detections.copy()
    for marker in ("marker_1", "marker_2"):
        detections[("side2", marker, "y")] = np.nan
    with pytest.raises(ValueError, match="needs markers at 3 or more distinct heights") as info:
        calibrate_heights(detections, calib.heights, floor)
    assert "likelihood_threshold" not in str(info.value)


def test_cli_calibrate_cylinder_names_likelihood_threshold(calib, tmp_path, capsys):
    cameras = calib.camera_names
    write_dlc(calib.detections, {c: tmp_path / f"cal_{c}.csv" for c in cameras})
    pd.DataFrame(
        np.column_stack([calib.floor_pixels, calib.floor_points[:, :2]]),
        columns=["u", "v", "x", "y"],
    ).to_csv(tmp_path / "marks.csv", index=False)
    out = tmp_path / "calibration.json"
    args = ["calibrate", "cylinder", *[f"{c}={tmp_path / f'cal_{c}.csv'}" for c in cameras]]
    args += ["--heights", ",".join(str(h) for h in calib.heights)]
    args += ["--floor-marks", str(tmp_path / "marks.csv"), "--out", str(out)]
    assert main([*args, "--likelihood-threshold", "1.0"]) == 1
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith("sklift calibrate cylinder: error: Height calibration of camera 'side1'")
    assert re.search(r"0 of its \d+ marker detections pass --likelihood-threshold=1,", err)
    assert err.endswith("lower --likelihood-threshold.")
    assert not out.exists()
