import json
import re
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal
from sklearn.base import clone
from sklearn.frozen import FrozenEstimator
from sklearn.linear_model import LinearRegression

from sklift.cameras import HeightCalibrator, calibrate_heights, fit_floor_homography
from sklift.datasets import make_rig, simulate_calibration_session, simulate_session
from sklift.triangulation import (
    OrthogonalTriangulator,
    read_orthogonal_calibration,
    write_orthogonal_calibration,
)


@pytest.fixture(scope="module")
def calib():
    return simulate_calibration_session(make_rig(random_state=0), random_state=0)


@pytest.fixture(scope="module")
def detections(calib):
    return simulate_session(n_frames=120, rig=calib.rig, random_state=1).detections


@pytest.mark.parametrize(
    "options",
    [
        {},
        {"parallax_correction": True, "bottom_camera": "camera"},
        {"parallax_correction": True, "bottom_camera": "center", "fill": None, "span": 3},
        {"distance": "camera_distance", "degree": 3, "likelihood_threshold": 0.9},
        {"undistort": True},
        {"side_tolerance": 5.0, "max_speed": None},
        {"side_tolerance": None, "max_speed": 12.5, "outlier_threshold": None},
        {"outlier_threshold": 5.0},
    ],
)
def test_calibration_file_round_trip_gives_the_same_poses(calib, detections, tmp_path, options):
    options = dict(options)
    bottom = options.pop("bottom_camera", None)
    bottom = {"camera": calib.rig["bottom"], "center": calib.rig["bottom"].center}.get(bottom)
    camera = calib.rig["bottom"] if options.pop("undistort", False) else None
    floor = fit_floor_homography(calib.floor_pixels, calib.floor_points, camera=camera)
    distance = options.pop("distance", "floor_position")
    degree = options.pop("degree", 2)
    positions = {c: calib.rig[c] for c in calib.camera_names[1:]}
    heights = calibrate_heights(
        calib.detections,
        calib.heights,
        floor,
        calibrator=HeightCalibrator(degree=degree, distance=distance),
        camera_positions=positions if distance == "camera_distance" else None,
        cv=None,
    )
    tri = OrthogonalTriangulator(floor, heights.calibrators, bottom_camera=bottom, **options)
    path = tmp_path / "calibration.json"
    write_orthogonal_calibration(tri, path, metadata={"note": "test"})
    back, metadata = read_orthogonal_calibration(path, return_metadata=True)
    assert metadata == {"note": "test"}
    keys = ("likelihood_threshold", "bottom_threshold", "fill", "span", "max_gap")
    keys += ("parallax_correction", "bottom", "side_tolerance", "max_speed", "outlier_threshold")
    for key in keys:
        assert back.get_params()[key] == tri.get_params()[key]
    assert_array_equal(back.floor_map.H, tri.floor_map.H)
    assert_array_equal(back.fit_transform(detections), tri.fit_transform(detections))
    assert_array_equal(clone(back).fit_transform(detections), tri.fit_transform(detections))
    for cam, cal in back.height_calibrators.items():
        assert isinstance(cal, FrozenEstimator)
        assert_allclose(cal.residuals_, tri.height_calibrators[cam].residuals_)


def test_calibration_file_is_plain_json(calib, tmp_path):
    tri = OrthogonalTriangulator.from_calibration(calib)
    path = write_orthogonal_calibration(tri, tmp_path / "c.json")
    data = json.loads(Path(path).read_text())
    assert data["format"] == "sklift.orthogonal_calibration" and data["version"] == 1
    assert sorted(data["height_calibrators"]) == ["side1", "side2", "side3", "side4"]
    side1 = data["height_calibrators"]["side1"]
    assert len(side1["coef"]) == len(side1["powers"]) == 10  # degree 2 in (v, x, y)
    # The documented formula gives the heights without sklift.
    X = np.array([[500.0, 10.0, -20.0]])
    Z = (X - np.array(side1["mean"])) / np.array(side1["scale"])
    z = sum(
        c * np.prod(Z[0] ** np.array(p))
        for c, p in zip(side1["coef"], side1["powers"], strict=True)
    )
    assert_allclose(z, tri.height_calibrators["side1"].predict(X)[0])


def test_from_calibration_and_cli_name_markers_in_any_order(calib, tmp_path):
    from sklift._cli._calibrate import calibrate_cylinder

    tri = OrthogonalTriangulator.from_calibration(calib, degree=3)
    markers, heights = ["marker_2", "marker_0", "marker_1"], [70.0, 10.0, 40.0]
    named = OrthogonalTriangulator.from_calibration(
        calib, heights=heights, markers=markers, degree=3
    )
    cli, _, _ = calibrate_cylinder(
        calib.detections,
        heights,
        calib.floor_pixels,
        calib.floor_points,
        markers=markers,
        degree=3,
    )
    for other in (named, cli):
        assert sorted(other.height_calibrators) == sorted(tri.height_calibrators)
        for cam, cal in tri.height_calibrators.items():
            assert other.height_calibrators[cam].degree == 3
            assert_allclose(other.height_calibrators[cam].coef_, cal.coef_, rtol=1e-7, atol=1e-7)
    with pytest.raises(ValueError, match="Got 2 heights for the 3 marker keypoints"):
        OrthogonalTriangulator.from_calibration(calib, heights=heights[:2], markers=markers)
    with pytest.raises(ValueError, match="must be unique"):
        OrthogonalTriangulator.from_calibration(
            calib, heights=heights, markers=[*markers[:2], "marker_2"]
        )


def test_write_calibration_refuses_what_it_cannot_hold(calib, tmp_path):
    tri = OrthogonalTriangulator.from_calibration(calib)
    other = {"side1": FrozenEstimator(LinearRegression().fit(np.eye(3), [1.0, 2.0, 3.0]))}
    with pytest.raises(ValueError, match="HeightCalibrator polynomials only"):
        write_orthogonal_calibration(tri.set_params(height_calibrators=other), tmp_path / "a.json")
    with pytest.raises(ValueError, match="expects an OrthogonalTriangulator"):
        write_orthogonal_calibration({"floor": None}, tmp_path / "a.json")
    tri = OrthogonalTriangulator.from_calibration(calib)
    with pytest.raises(ValueError, match="not JSON-serialisable"):
        write_orthogonal_calibration(tri, tmp_path / "a.json", metadata={"x": object()})
    (tmp_path / "b.json").write_text("old")
    with pytest.raises(FileExistsError, match="pass force=True"):
        write_orthogonal_calibration(tri, tmp_path / "b.json", force=False)
    assert (tmp_path / "b.json").read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b.json"]


@pytest.mark.parametrize(
    ("text", "error", "message"),
    [
        (None, FileNotFoundError, "Calibration file not found"),
        ("{oops", ValueError, "is not an sklift calibration file"),
        ('{"format": "other"}', ValueError, "is not an sklift orthogonal calibration"),
        ('{"format": "sklift.orthogonal_calibration", "version": 9}', ValueError, "Upgrade"),
        ('{"format": "sklift.orthogonal_calibration", "version": 1}', ValueError, "lacks"),
    ],
)
def test_read_calibration_bad_files(tmp_path, text, error, message):
    path = tmp_path / "c.json"
    if text is not None:
        path.write_text(text)
    with pytest.raises(error, match=message):
        read_orthogonal_calibration(path)


def test_read_calibration_overrides_parameters(calib, tmp_path):
    tri = OrthogonalTriangulator.from_calibration(calib)
    path = write_orthogonal_calibration(tri, tmp_path / "c.json")
    back = read_orthogonal_calibration(path, likelihood_threshold=0.5, fill=None)
    assert back.likelihood_threshold == 0.5 and back.fill is None


# ----------------------------------------------------------------------------------------------
# Invalid values: one clear line naming the key
# ----------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def valid_json(calib, tmp_path_factory):
    """A calibration with every optional part: floor-map camera, bottom camera, positions."""
    floor = fit_floor_homography(calib.floor_pixels, calib.floor_points, camera=calib.rig["bottom"])
    positions = {c: calib.rig[c] for c in calib.camera_names[1:]}
    heights = calibrate_heights(
        calib.detections,
        calib.heights,
        floor,
        calibrator=HeightCalibrator(distance="camera_distance"),
        camera_positions=positions,
        cv=None,
    )
    tri = OrthogonalTriangulator(floor, heights.calibrators, bottom_camera=calib.rig["bottom"])
    path = tmp_path_factory.mktemp("cal") / "calibration.json"
    write_orthogonal_calibration(tri, path)
    return json.loads(path.read_text())


def _set(data, keys, value):
    node = data
    for k in keys[:-1]:
        node = node[k]
    node[keys[-1]] = value


@pytest.mark.parametrize(
    ("keys", "value", "message"),
    [
        (("floor_map", "camera", "K"), [[0, 0, 640], [0, 900, 512], [0, 0, 1]], "focal lengths"),
        (("floor_map", "camera", "K"), [[-900, 0, 640], [0, 900, 512], [0, 0, 1]], "fx=-900"),
        (("bottom_camera", "camera", "K"), [[900, 0, 640], [0, 0, 512], [0, 0, 1]], "fy=0"),
        (
            ("height_calibrators", "side1", "camera_position", "camera", "K"),
            [[900, 0, 640], [0, -1, 512], [0, 0, 1]],
            "side1.camera_position is not a camera (name, K, dist, R, t, size): Camera 'side1': "
            "the focal lengths",
        ),
        (("height_calibrators", "side2", "scale"), [0.0, 0.0], "side2.scale must be positive"),
        (("height_calibrators", "side2", "scale"), [1.0, -2.0], "side2.scale must be positive"),
        (("height_calibrators", "side3", "coef", 2), None, "side3.coef must be finite numbers"),
        (("height_calibrators", "side3", "mean", 0), None, "side3.mean must be finite"),
        (
            ("height_calibrators", "side3", "coef", 0),
            "1.5",
            "side3.coef must be an array of numbers",
        ),
        (("height_calibrators", "side1", "degree"), "two", "side1.degree must be an integer >= 1"),
        (("height_calibrators", "side1", "degree"), 0, "got int 0"),
        (("height_calibrators", "side1", "degree"), 1, "term of degree 2 above degree 1"),
        (("height_calibrators", "side1", "distance"), "far", "side1.distance must be one of"),
        (("height_calibrators", "side1"), [1, 2], "side1 must be a JSON object"),
        (("height_calibrators", "side1", "powers", 0, 0), -1, "powers must be integers >= 0"),
        (("height_calibrators", "side1", "rmse_mm"), "small", "rmse_mm must be a number"),
        (("triangulator",), [1, 2], "triangulator must be a JSON object ({...}), got list"),
        (
            ("triangulator", "likelihood_treshold"),
            0.9,
            "unknown setting(s) ['likelihood_treshold']",
        ),
        (("triangulator", "likelihood_threshold"), 1.5, "'likelihood_threshold' parameter of"),
        (("triangulator", "fill"), "spline", "'fill' parameter of"),
        (("triangulator", "side_tolerance"), -1, "'side_tolerance' parameter of"),
        (("triangulator", "side_tolerance"), 0, "must be a float in the range (0.0, inf) or None"),
        (("triangulator", "side_tolerance"), "7.5", "Got '7.5' instead"),
        (
            ("triangulator", "side_tolerance"),
            True,
            "triangulator.side_tolerance must be a number or null, got bool true",
        ),
        (("triangulator", "max_speed"), float("inf"), "'max_speed' parameter of"),
        (("triangulator", "max_speed"), [25], "'max_speed' parameter of"),
        (("triangulator", "span"), False, "triangulator.span must be a number, got bool false"),
        (("version",), "1", "must be an integer >= 1 (e.g. 1, not \"1\"), got str '1'"),
        (("version",), True, "got bool True"),
        (("floor_map", "H", 1, 1), None, "floor_map.H must be finite numbers"),
        (("floor_map", "H"), [[1, 0, 0], [0, 1, 0], [0, 0, 0]], "floor_map.H: H is singular"),
        (("floor_map",), "H", "floor_map must be a JSON object"),
        (("bottom",), 3, "bottom must be the bottom camera's name"),
        (("metadata",), [1], "metadata must be a JSON object"),
    ],
)
def test_read_calibration_invalid_values_name_the_key(valid_json, tmp_path, keys, value, message):
    data = json.loads(json.dumps(valid_json))
    _set(data, keys, value)
    path = tmp_path / "c.json"
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError) as info:
        read_orthogonal_calibration(path)
    assert type(info.value) is ValueError
    assert message in str(info.value) and str(path) in str(info.value)
    assert "\n" not in str(info.value)


def test_read_calibration_valid_json_still_reads(valid_json, tmp_path, calib, detections):
    path = tmp_path / "c.json"
    path.write_text(json.dumps(valid_json))
    tri = read_orthogonal_calibration(path)
    assert np.isfinite(tri.fit_transform(detections)).any()


@pytest.mark.parametrize("kind", ["empty", "truncated", "random"])
def test_read_calibration_corrupt_file_is_one_line(calib, tmp_path, rng, kind):
    tri = OrthogonalTriangulator.from_calibration(calib)
    path = Path(write_orthogonal_calibration(tri, tmp_path / "c.json"))
    text = path.read_bytes()
    data = {"empty": b"", "truncated": text[: len(text) // 2], "random": rng.bytes(2000)}[kind]
    path.write_bytes(data)
    with pytest.raises(ValueError, match="is not an sklift calibration file") as info:
        read_orthogonal_calibration(path)
    assert "\n" not in str(info.value)


def test_write_calibration_is_atomic(calib, tmp_path):
    tri = OrthogonalTriangulator.from_calibration(calib)
    write_orthogonal_calibration(tri, tmp_path / "c.json")
    write_orthogonal_calibration(tri, tmp_path / "c.json")  # overwritten in place
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.json"]


# ----------------------------------------------------------------------------------------------
# The bottom-view outlier tests in the file
# ----------------------------------------------------------------------------------------------


def test_calibration_file_keeps_the_bottom_outlier_tests(calib, detections, tmp_path):
    tri = OrthogonalTriangulator.from_calibration(calib, side_tolerance=4.0, max_speed=None)
    path = write_orthogonal_calibration(tri, tmp_path / "c.json")
    stored = json.loads(Path(path).read_text())["triangulator"]
    assert stored["side_tolerance"] == 4.0 and stored["max_speed"] is None
    back = read_orthogonal_calibration(path)
    assert (back.side_tolerance, back.max_speed) == (4.0, None)
    assert_array_equal(back.fit_transform(detections), tri.fit_transform(detections))
    # the read parameters override the file's
    back = read_orthogonal_calibration(path, side_tolerance=None, max_speed=30.0)
    assert (back.side_tolerance, back.max_speed) == (None, 30.0)


def test_calibration_file_without_the_outlier_tests_takes_the_defaults(
    valid_json, tmp_path, detections
):
    """A file from an older sklift has no side_tolerance nor max_speed: the defaults apply."""
    import inspect

    data = json.loads(json.dumps(valid_json))
    del data["triangulator"]["side_tolerance"], data["triangulator"]["max_speed"]
    path = tmp_path / "old.json"
    path.write_text(json.dumps(data))
    back = read_orthogonal_calibration(path)
    defaults = inspect.signature(OrthogonalTriangulator).parameters
    assert back.side_tolerance == defaults["side_tolerance"].default
    assert back.max_speed == defaults["max_speed"].default
    explicit = OrthogonalTriangulator(
        back.floor_map,
        back.height_calibrators,
        bottom_camera=back.bottom_camera,
        **data["triangulator"],
    )
    assert_array_equal(back.fit_transform(detections), explicit.fit_transform(detections))


def test_write_calibration_refuses_settings_it_could_not_read(calib, tmp_path):
    tri = OrthogonalTriangulator.from_calibration(calib)
    for params, message in [
        ({"side_tolerance": -1.0}, "'side_tolerance' parameter of OrthogonalTriangulator"),
        ({"max_speed": True}, "max_speed must be a number or None, got bool True"),
    ]:
        with pytest.raises(ValueError, match=re.escape(message)):
            write_orthogonal_calibration(clone(tri).set_params(**params), tmp_path / "c.json")
    assert list(tmp_path.iterdir()) == []
    # numpy numbers are written as JSON numbers
    tri.set_params(side_tolerance=np.float32(6.5), max_speed=np.int64(20))
    back = read_orthogonal_calibration(write_orthogonal_calibration(tri, tmp_path / "c.json"))
    assert (back.side_tolerance, back.max_speed) == (6.5, 20)
