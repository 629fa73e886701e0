import pickle

import cv2
import numpy as np
import pytest
from numpy.testing import assert_allclose

from sklift.cameras import Camera


def _camera(rng, skew=0.0, dist=(-0.12, 0.05, 0.001, -0.002, 0.01)):
    K = [[1200.0, skew, 640.0], [0, 1180.0, 512.0], [0, 0, 1]]
    rvec = rng.normal(scale=0.3, size=3)
    return Camera("cam", K, dist, rvec, [10.0, -20.0, 600.0], size=(1280, 1024))


def test_project_matches_opencv(rng):
    cam = _camera(rng)
    X = rng.uniform(-100, 100, size=(200, 3))
    expected = cv2.projectPoints(X, cam.rvec, cam.t, cam.K, cam.dist)[0].reshape(-1, 2)
    assert_allclose(cam.project(X), expected, atol=1e-9)
    # any leading shape
    assert cam.project(X.reshape(10, 20, 3)).shape == (10, 20, 2)


def test_undistort_inverts_distortion(rng):
    cam = _camera(rng, skew=2.0)
    X = rng.uniform(-100, 100, size=(500, 3))
    ideal = cam.replace(dist=None).project(X)
    assert_allclose(cam.undistort(cam.project(X)), ideal, atol=1e-8)


def test_real_rig_reprojects_labels(shared_data):
    d = np.load(shared_data / "dannce_mouse2_calibration_labels.npz")
    for i in range(6):
        cam = Camera(f"cam{i}", d["K"][i], d["dist"][i], d["R"][i], d["t"][i])
        assert_allclose(cam.project(d["labels3d"]), d["labels2d"][:, i], atol=1e-6)


def test_rays_pass_through_points(rng):
    cam = _camera(rng)
    X = rng.uniform(-100, 100, size=(50, 3))
    d = cam.rays(cam.project(X))
    v = X - cam.center
    cos = np.sum(d * v, axis=1) / np.linalg.norm(v, axis=1)
    assert_allclose(cos, 1.0, atol=1e-10)


def test_projection_matrix_round_trip(rng):
    cam = _camera(rng, skew=1.5, dist=None)
    back = Camera.from_projection_matrix("cam", -2.5 * cam.P)
    assert_allclose(back.K, cam.K, atol=1e-8)
    assert_allclose(back.R, cam.R, atol=1e-10)
    assert_allclose(back.t, cam.t, atol=1e-8)


def test_camera_is_immutable_and_pickles(rng):
    cam = _camera(rng)
    with pytest.raises(AttributeError, match="immutable"):
        cam.K = np.eye(3)
    with pytest.raises(ValueError, match="read-only"):
        cam.K[0, 0] = 1.0
    assert pickle.loads(pickle.dumps(cam)) == cam
    assert Camera.from_dict(cam.to_dict()) == cam


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"K": np.eye(2)}, "K must have shape"),
        ({"R": np.diag([1.0, 1.0, -1.0])}, "rotation matrix"),
        ({"t": [0.0, np.nan, 1.0]}, "NaN or inf"),
        ({"dist": [0.1] * 8}, "5-coefficient"),
    ],
)
def test_camera_rejects_bad_parameters(kwargs, match):
    args = {"name": "c", "K": np.eye(3), "dist": None, "R": np.eye(3), "t": np.zeros(3)}
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        Camera(**args)


@pytest.mark.parametrize(
    ("K", "dist", "match"),
    [
        ([[0, 0, 320], [0, 900, 240], [0, 0, 1]], None, "fx=0, fy=900"),
        ([[900, 0, 320], [0, -900, 240], [0, 0, 1]], None, "fx=900, fy=-900"),
        ([[900, 0, 320], [0, 900, 240], [0, 0, 1]], [-0.1, 0.01, 0.001], "got 3"),
    ],
)
def test_camera_refuses_intrinsics_that_project_nowhere(K, dist, match):
    # fx = 0 would make every pixel of the camera the principal point, and every
    # triangulated point NaN; 3 coefficients are no OpenCV model (k1, k2, p1 then what?).
    with pytest.raises(ValueError, match=match):
        Camera("side", K, dist, np.eye(3), [0, 0, 500])
