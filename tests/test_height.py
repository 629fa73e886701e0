import json
import pickle

import numpy as np
import pandas as pd
import pytest
from numpy.testing import assert_allclose, assert_array_equal
from sklearn.base import clone
from sklearn.frozen import FrozenEstimator

from sklift.cameras import (
    FloorHomography,
    HeightCalibrator,
    calibrate_heights,
    fit_floor_homography,
    height_calibration_data,
)
from sklift.datasets import make_rig, simulate_calibration_session


@pytest.fixture(scope="module")
def calib():
    return simulate_calibration_session(random_state=0)


@pytest.fixture(scope="module")
def floor(calib):
    return fit_floor_homography(calib.floor_pixels, calib.floor_points)


BY_DISTANCE = HeightCalibrator(distance="camera_distance")


def _floor_samples(rng, n, radius=190.0):
    r = radius * np.sqrt(rng.uniform(size=n))
    a = rng.uniform(-np.pi, np.pi, n)
    return np.stack([r * np.cos(a), r * np.sin(a), np.zeros(n)], axis=1)


# ----------------------------------------------------------------------------------------------
# Floor homography
# ----------------------------------------------------------------------------------------------


def test_floor_homography_exact_for_pinhole_camera(rng):
    rig = make_rig(distortion=False, random_state=1)
    calib = simulate_calibration_session(rig, n_positions=2, noise_px=0.0, random_state=0)
    floor = fit_floor_homography(calib.floor_pixels, calib.floor_points)
    assert floor.rmse < 1e-4  # cv2.findHomography's own precision
    points = _floor_samples(rng, 500)
    pixels = rig["bottom"].project(points)
    assert_allclose(floor.transform(pixels), points[:, :2], atol=1e-4)
    assert_allclose(floor.inverse_transform(points[:, :2]), pixels, atol=1e-4)


@pytest.mark.parametrize("undistort", [False, True])
def test_floor_homography_distortion_error_is_small(calib, rng, undistort):
    # The simulated bottom camera has barrel distortion (k1 = -0.06): a pure homography absorbs
    # most of it; undistorting with the camera's intrinsics first removes it.
    bottom = calib.rig["bottom"]
    camera = bottom if undistort else None
    floor = fit_floor_homography(calib.floor_pixels, calib.floor_points, camera=camera)
    points = _floor_samples(rng, 2000)
    err = np.linalg.norm(floor.transform(bottom.project(points)) - points[:, :2], axis=1)
    budget = (0.12, 0.2) if undistort else (0.25, 0.45)  # (median, p95) in mm
    assert np.median(err) < budget[0]
    assert np.percentile(err, 95) < budget[1]
    # The inverse round-trips through the distortion model.
    px = bottom.project(points)
    assert_allclose(floor.inverse_transform(floor.transform(px)), px, atol=1e-6)


def test_floor_homography_undistortion_helps(calib, rng):
    bottom = calib.rig["bottom"]
    points = _floor_samples(rng, 2000)
    px = bottom.project(points)
    errs = [
        np.median(
            np.linalg.norm(
                fit_floor_homography(calib.floor_pixels, calib.floor_points, camera=cam).transform(
                    px
                )
                - points[:, :2],
                axis=1,
            )
        )
        for cam in (None, bottom)
    ]
    assert errs[1] < 0.7 * errs[0]


def test_floor_homography_nan_shapes_and_immutability(floor):
    out = floor.transform(np.array([[[np.nan, 1.0], [640.0, 512.0]]]))
    assert out.shape == (1, 2, 2)
    assert np.isnan(out[0, 0]).all() and np.isfinite(out[0, 1]).all()
    with pytest.raises(AttributeError, match="immutable"):
        floor.H = np.eye(3)
    with pytest.raises(ValueError, match="read-only"):
        floor.H[0, 0] = 1.0
    again = pickle.loads(pickle.dumps(floor))
    assert again == floor
    assert_allclose(again.transform([[10.0, 20.0]]), floor.transform([[10.0, 20.0]]))


def test_fit_floor_homography_errors(calib):
    px, pts = calib.floor_pixels, calib.floor_points
    with pytest.raises(ValueError, match="at least 4 marks"):
        fit_floor_homography(px[:3], pts[:3])
    with pytest.raises(ValueError, match="one row per floor point"):
        fit_floor_homography(px[:5], pts[:6])
    with pytest.raises(ValueError, match="z = 0"):
        fit_floor_homography(px, pts + [0.0, 0.0, 5.0])
    line = np.stack([np.arange(6.0), 2 * np.arange(6.0)], axis=1)
    with pytest.raises(ValueError, match="collinear"):
        fit_floor_homography(line * 10 + 100, line)
    with pytest.raises(ValueError, match="Camera"):
        fit_floor_homography(px, pts, camera="bottom")
    with pytest.raises(ValueError, match="singular"):
        FloorHomography(np.zeros((3, 3)))


# ----------------------------------------------------------------------------------------------
# HeightCalibrator
# ----------------------------------------------------------------------------------------------


def _pinhole_data(camera, rng, n_positions=40, heights=(10.0, 40.0, 70.0)):
    pos = _floor_samples(rng, n_positions, radius=175.0)
    pts = np.repeat(pos, len(heights), axis=0)
    pts[:, 2] = np.tile(heights, n_positions)
    v = camera.project(pts)[:, 1]
    return np.column_stack([v, pts[:, :2]]), pts[:, 2]


def test_height_calibrator_exact_for_level_pinhole_camera(rng):
    # z = z_c + (v_c - v) ((p - c) . a) / f is a degree-2 polynomial in (v, x, y).
    camera = make_rig(distortion=False)["side2"]
    X, y = _pinhole_data(camera, rng)
    model = HeightCalibrator().fit(X, y)
    assert model.rmse_ < 1e-8
    X_new, y_new = _pinhole_data(camera, rng, heights=(0.0, 25.0, 55.0, 100.0))
    assert_allclose(model.predict(X_new), y_new, atol=1e-6)
    # The pure-pinhole polynomial has no v^2, x^2, xy or y^2 terms, only the v x and v y ones.
    assert model.powers_.shape == (10, 3)


@pytest.mark.parametrize("position", ["camera", "xy", None])
def test_height_calibrator_dict_round_trip_predicts_the_same(rng, position):
    camera = make_rig(distortion=False)["side1"]
    X, y = _pinhole_data(camera, rng)
    where = {"camera": camera, "xy": camera.center[:2], None: None}[position]
    kind = "floor_position" if where is None else "camera_distance"
    model = HeightCalibrator(distance=kind, camera_position=where).fit(X, y)
    d = model.to_dict()
    assert json.loads(json.dumps(d)) == d  # plain Python types
    back = HeightCalibrator.from_dict(d)
    assert_array_equal(back.predict(X), model.predict(X))
    assert back.get_params().keys() == model.get_params().keys()
    assert back.rmse_ == model.rmse_ and back.n_features_in_ == model.n_features_in_
    with pytest.raises(ValueError, match=r"^scale must be positive"):
        HeightCalibrator.from_dict({**d, "scale": [0.0] * len(d["scale"])})
    with pytest.raises(ValueError, match=r"^coef must be finite numbers"):
        HeightCalibrator.from_dict({**d, "coef": [None] * len(d["coef"])})
    with pytest.raises(ValueError, match=r"^lacks \['powers'\]"):
        HeightCalibrator.from_dict({k: v for k, v in d.items() if k != "powers"})


def test_height_calibrator_camera_distance_needs_position_and_is_close(rng):
    camera = make_rig(distortion=False)["side1"]
    X, y = _pinhole_data(camera, rng)
    with pytest.raises(ValueError, match="needs camera_position"):
        HeightCalibrator(distance="camera_distance").fit(X, y)
    with pytest.raises(ValueError, match="3 columns"):
        HeightCalibrator(distance="camera_distance", camera_position=camera).fit(X[:, :2], y)
    model = HeightCalibrator(distance="camera_distance", camera_position=camera).fit(X, y)
    same = HeightCalibrator(distance="camera_distance", camera_position=camera.center).fit(X, y)
    assert_allclose(model.predict(X), same.predict(X))
    # Distance is not depth off the optical axis: an error, but below a millimetre.
    assert 1e-3 < model.rmse_ < 1.0


def test_height_calibrator_errors_for_undeterminable_data(rng):
    camera = make_rig()["side1"]
    X, y = _pinhole_data(camera, rng)
    two = np.isin(y, [10.0, 40.0])
    with pytest.raises(ValueError, match="3 or more distinct heights"):
        HeightCalibrator().fit(X[two], y[two])
    HeightCalibrator(degree=1).fit(X[two], y[two])  # a plane needs only two heights
    one_place = X.copy()
    one_place[:, 1:] = X[0, 1:]
    with pytest.raises(ValueError, match="one floor position"):
        HeightCalibrator().fit(one_place, y)
    # All points on a circle around the camera: one distance.
    angle = rng.uniform(-0.3, 0.3, X.shape[0])
    ring = X.copy()
    ring[:, 1:] = camera.center[:2] - 400.0 * np.stack([np.cos(angle), np.sin(angle)], 1)
    with pytest.raises(ValueError, match="one distance to the camera"):
        HeightCalibrator(distance="camera_distance", camera_position=camera).fit(ring, y)
    flat = X.copy()
    flat[:, 0] = 500.0
    with pytest.raises(ValueError, match="pixel rows v"):
        HeightCalibrator().fit(flat, y)
    with pytest.raises(ValueError, match="1 sample"):
        HeightCalibrator().fit(X[:1], y[:1])
    with pytest.warns(UserWarning, match="underdetermined"):
        HeightCalibrator(degree=4).fit(X[:9], y[:9])


def test_height_calibrator_sample_weight_zero_is_dropping(rng):
    camera = make_rig()["side3"]
    X, y = _pinhole_data(camera, rng)
    w = np.ones(y.size)
    w[::4] = 0.0
    a = HeightCalibrator().fit(X, y, sample_weight=w)
    b = HeightCalibrator().fit(X[w > 0], y[w > 0])
    assert_allclose(a.predict(X), b.predict(X), atol=1e-8)


def test_height_calibrator_clone_pickle_and_dataframe(rng):
    camera = make_rig()["side4"]
    X, y = _pinhole_data(camera, rng)
    frame = pd.DataFrame(X, columns=["v", "x", "y"])
    model = HeightCalibrator(degree=3).fit(frame, y)
    assert model.feature_names_in_.tolist() == ["v", "x", "y"]
    again = pickle.loads(pickle.dumps(model))
    assert_allclose(again.predict(frame), model.predict(frame))
    assert clone(model).get_params() == model.get_params()


# ----------------------------------------------------------------------------------------------
# Calibration data and calibrate_heights
# ----------------------------------------------------------------------------------------------


def test_height_calibration_data_rows(calib, floor):
    X, y, groups = height_calibration_data(
        calib.detections, "side1", floor, calib.heights, return_groups=True
    )
    assert X.shape == (y.size, 3) and groups.shape == y.shape
    assert set(y.tolist()) == {10.0, 40.0, 70.0}
    # Each row's floor position is within a millimetre of the cylinder's true position.
    assert np.abs(X[:, 1:] - calib.positions[groups]).max() < 1.5
    # Only reliable detections: hard ones (likelihood <= 0.95) are left out.
    lik = calib.detections.xs("likelihood", axis=1, level=2)
    n_ok = (
        (lik[("bottom", "base")] > 0.95).to_numpy()[:, None]
        & (lik["side1"][["marker_0", "marker_1", "marker_2"]] > 0.95).to_numpy()
    ).sum()
    assert y.size == n_ok


def test_height_calibration_data_errors(calib, floor):
    det = calib.detections
    with pytest.raises(ValueError, match="side camera 'side9' is not in"):
        height_calibration_data(det, "side9", floor, calib.heights)
    with pytest.raises(ValueError, match="not the bottom camera"):
        height_calibration_data(det, "bottom", floor, calib.heights)
    with pytest.raises(ValueError, match="2 heights for the 3 marker"):
        height_calibration_data(det, "side1", floor, calib.heights[:2])
    with pytest.raises(ValueError, match="no keypoint 'foot'"):
        height_calibration_data(det, "side1", floor, calib.heights, base="foot")
    with pytest.raises(ValueError, match="transform method"):
        height_calibration_data(det, "side1", np.eye(3), calib.heights)


def test_calibrate_heights_residuals_and_held_out_positions(calib, floor):
    result = calibrate_heights(calib.detections, calib.heights, floor)
    report = result.report
    assert report.index.tolist() == ["side1", "side2", "side3", "side4"]
    # 0.5 px detection noise at about 500 mm / 1250 px: 0.2 mm; the polynomial adds little.
    assert (report["rmse_mm"] < 0.3).all()
    assert (report["cv_rmse_mm"] < 0.3).all()
    assert (report["cv_p95_abs_mm"] < 0.6).all()
    for cam, cal in result.calibrators.items():
        assert isinstance(cal, FrozenEstimator)
        assert cal.residuals_.shape == (report.loc[cam, "n_samples"],)
        # A clone of a frozen calibrator is the fitted calibrator itself.
        assert clone(cal) is cal


def test_calibrate_heights_camera_distance(calib, floor):
    with pytest.raises(ValueError, match="needs camera_positions"):
        calibrate_heights(calib.detections, calib.heights, floor, calibrator=BY_DISTANCE)
    positions = {c.name: c for c in calib.rig if c.name != "bottom"}
    result = calibrate_heights(
        calib.detections,
        calib.heights,
        floor,
        calibrator=BY_DISTANCE,
        camera_positions=positions,
        cv=None,
    )
    assert (result.report["rmse_mm"] < 0.6).all()
    assert result.report["cv_rmse_mm"].isna().all()


def test_calibrate_heights_refuses_two_heights(calib, floor):
    det = calib.detections.drop(columns="marker_2", level=1)
    with pytest.raises(ValueError, match="side1.*3 or more distinct heights"):
        calibrate_heights(det, calib.heights[:2], floor)
    with pytest.raises(ValueError, match=r"Camera\(s\) \['side7'\]"):
        calibrate_heights(calib.detections, calib.heights, floor, cameras=["side7"])


@pytest.mark.parametrize("where", ["pixels", "points"])
def test_fit_floor_homography_refuses_a_corrupt_value_by_name(calib, where):
    """One 1e30 among the marks is named, not reported as a singular homography."""
    pixels, points = calib.floor_pixels.copy(), np.array(calib.floor_points, dtype=float)
    (pixels if where == "pixels" else points)[3, 0] = 1e30
    with pytest.raises(ValueError, match=rf"fit_floor_homography: {where} .*beyond.*row 3"):
        fit_floor_homography(pixels, points)


def _coefs(result):
    return {cam: np.concatenate([cal.coef_, cal.mean_, cal.scale_]) for cam, cal in result.items()}


def test_calibrate_heights_mapping_in_any_order_is_the_array(calib, floor):
    by_array = calibrate_heights(calib.detections, calib.heights, floor, cv=None).calibrators
    markers = ["marker_0", "marker_1", "marker_2"]
    shuffled = {m: float(h) for m, h in reversed(list(zip(markers, calib.heights, strict=True)))}
    assert list(shuffled) == markers[::-1]
    by_name = calibrate_heights(calib.detections, shuffled, floor, cv=None).calibrators
    assert list(by_name) == list(by_array)
    for cam, coef in _coefs(by_array).items():
        assert_allclose(_coefs(by_name)[cam], coef, rtol=1e-9, atol=1e-9)
    # Two markers named: only they are used.
    two = {"marker_2": 70.0, "marker_0": 10.0}
    fewer = calibrate_heights(
        calib.detections, two, floor, calibrator=HeightCalibrator(degree=1), cv=None
    )
    _, y = height_calibration_data(calib.detections, "side1", floor, two)
    assert set(y.tolist()) == {10.0, 70.0}
    assert fewer.report.loc["side1", "n_samples"] == y.size < by_array["side1"].residuals_.size


def test_calibrate_heights_mapping_errors(calib, floor):
    det = calib.detections
    with pytest.raises(ValueError, match=r"\['marker_9'\] that are not markers"):
        calibrate_heights(det, {"marker_0": 10.0, "marker_9": 40.0, "marker_2": 70.0}, floor)
    with pytest.raises(ValueError, match=r"\['base'\] that are not markers"):
        calibrate_heights(det, {"base": 0.0, "marker_1": 40.0, "marker_2": 70.0}, floor)
    with pytest.raises(ValueError, match="empty dict"):
        calibrate_heights(det, {}, floor)
    with pytest.raises(ValueError, match="heights must be a 1D sequence"):
        calibrate_heights(det, {"marker_0": "low", "marker_1": 40.0, "marker_2": 70.0}, floor)
    with pytest.raises(ValueError, match="pass markers=None"):
        height_calibration_data(det, "side1", floor, {"marker_0": 10.0}, markers=["marker_0"])


def test_calibrate_heights_template_reaches_every_camera_unfitted(calib, floor):
    template = HeightCalibrator(degree=3)
    before = template.get_params()
    result = calibrate_heights(calib.detections, calib.heights, floor, calibrator=template)
    assert {cal.degree for cal in result.calibrators.values()} == {3}
    assert {cal.powers_.sum(axis=1).max() for cal in result.calibrators.values()} == {3}
    assert all(cal.estimator is not template for cal in result.calibrators.values())
    assert not hasattr(template, "coef_") and template.get_params() == before
    # With camera_distance each clone gets its own camera's position; the template keeps none.
    positions = {c.name: c for c in calib.rig if c.name != "bottom"}
    template = HeightCalibrator(distance="camera_distance")
    result = calibrate_heights(
        calib.detections,
        calib.heights,
        floor,
        calibrator=template,
        camera_positions=positions,
        cv=None,
    )
    for cam, cal in result.calibrators.items():
        assert cal.camera_position is positions[cam]
    assert template.camera_position is None and not hasattr(template, "coef_")
    # One side camera: the template's own position serves it.
    one = calibrate_heights(
        calib.detections,
        calib.heights,
        floor,
        cameras="side2",
        calibrator=HeightCalibrator(distance="camera_distance", camera_position=positions["side2"]),
        cv=None,
    )
    assert_allclose(one.calibrators["side2"].coef_, result.calibrators["side2"].coef_, atol=1e-9)


def test_calibrate_heights_refuses_other_calibrators_and_old_keywords(calib, floor):
    det = calib.detections
    fitted = calibrate_heights(det, calib.heights, floor, cv=None).calibrators["side1"]
    for wrong in (fitted, "degree=3", 3):  # a FrozenEstimator is not a template either
        with pytest.raises(TypeError, match="calibrator must be a HeightCalibrator"):
            calibrate_heights(det, calib.heights, floor, calibrator=wrong)
    for old in ({"degree": 3}, {"distance": "camera_distance"}, {"markers": ["marker_0"]}):
        with pytest.raises(TypeError, match="unexpected keyword argument"):
            calibrate_heights(det, calib.heights, floor, **old)
