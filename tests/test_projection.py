"""The stacked camera group (sklift.cameras._projection): the package's one camera model."""

import cv2
import numpy as np
import pytest
from numpy.testing import assert_allclose

from conftest import SHARED_DATA
from sklift.cameras import Camera, fit_floor_homography
from sklift.cameras._projection import (
    CameraStack,
    Scratch,
    normalization_slots,
    pixels,
    projection_slots,
    undistort_normalized,
)
from sklift.datasets import look_at

DANNCE = SHARED_DATA / "dannce_mouse2_calibration_labels.npz"


@pytest.fixture
def rng():
    return np.random.default_rng(0)


def ring(n=4, skew=0.0):
    cams = []
    for i, a in enumerate(np.linspace(0, 2 * np.pi, n, endpoint=False)):
        K = [[1000.0, skew, 640.0], [0.0, 1010.0, 512.0], [0.0, 0.0, 1.0]]
        dist = [-0.2 + 0.02 * i, 0.1, 0.001, -0.001, 0.01 * i]
        centre = [400 * np.cos(a), 400 * np.sin(a), 150.0]
        cams.append(look_at(centre, (0.0, 0.0, 0.0), name=f"c{i}", K=K, dist=dist))
    return cams


@pytest.fixture(scope="module")
def dannce_cameras():
    if not DANNCE.is_file():
        pytest.skip(f"real data file {DANNCE} is not present")
    d = np.load(DANNCE)
    return [
        Camera(f"Camera{i + 1}", d["K"][i], d["dist"][i], d["R"][i], d["t"][i]) for i in range(6)
    ]


def test_stack_projects_every_camera_as_opencv_does(rng):
    """All cameras at once give cv2.projectPoints of each camera, distortion included."""
    cams = ring()
    X = rng.uniform(-40, 40, size=(3, 50))
    u, v = CameraStack(cams).project(X)
    for c, cam in enumerate(cams):
        expected = cv2.projectPoints(X.T, cam.rvec, cam.t, cam.K, cam.dist)[0].reshape(-1, 2)
        assert_allclose(np.stack([u[c], v[c]], axis=-1), expected, atol=1e-9)


def test_camera_is_the_one_camera_stack(rng):
    """Camera.project is the stack's projection, with skew, for any leading shape."""
    cams = ring(skew=2.0)
    X = rng.uniform(-40, 40, size=(5, 7, 3))
    u, v = CameraStack(cams).project(X.reshape(-1, 3).T)
    for c, cam in enumerate(cams):
        px = cam.project(X)
        assert px.shape == (5, 7, 2)
        assert_allclose(px.reshape(-1, 2), np.stack([u[c], v[c]], axis=-1), atol=1e-9)


def test_normalize_inverts_the_projection_with_the_given_scratch(rng):
    """Pixels -> normalized rays -> pixels round-trips to 1e-7 px with the fast tolerance,
    in a scratch laid out once for the largest block and reused for a smaller one."""
    cams = ring(skew=1.5)
    stack = CameraStack(cams)
    n = 200
    scratch = Scratch({**projection_slots(4 * n), **normalization_slots(4 * n)})
    for m in (n, 37):
        X = rng.uniform(-40, 40, size=(3, m))
        u, v = (a.copy() for a in stack.project(X, scratch))
        x, y = stack.normalize(u, v, scratch, np.empty((4, m)), np.empty((4, m)))
        pu, pv = stack.pixels(x, y, scratch)
        assert_allclose(pu, u, atol=1e-7)
        assert_allclose(pv, v, atol=1e-7)


def test_normalize_masks_missing_views(rng):
    """A missing view (masked NaN pixel) comes back as the principal point, the others exact."""
    cams = ring()
    stack = CameraStack(cams)
    X = rng.uniform(-40, 40, size=(3, 10))
    u, v = (a.copy() for a in stack.project(X))
    missing = np.zeros(u.shape, dtype=bool)
    missing[1, 3] = True
    u[missing] = v[missing] = np.nan
    x, y = stack.normalize(u, v, missing=missing, precise=True)
    assert x[1, 3] == 0.0 and y[1, 3] == 0.0
    assert np.isfinite(x).all() and np.isfinite(y).all()
    xn = cams[0].normalize(np.stack([u[0], v[0]], axis=-1))
    assert_allclose(np.stack([x[0], y[0]], axis=-1), xn, atol=1e-12)


def test_camera_normalize_matches_opencv_undistort_points(rng):
    cam = ring()[2]
    px = rng.uniform([100, 100], [1180, 924], size=(300, 2))
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-14)
    expected = cv2.undistortPoints(px[:, None], cam.K, cam.dist, criteria=criteria)
    assert_allclose(cam.normalize(px), expected[:, 0], atol=1e-6)


def test_camera_distort_inverts_undistort_and_keeps_nan(rng):
    cam = ring()[1]
    px = rng.uniform([100, 100], [1180, 924], size=(40, 2))
    px[5] = np.nan
    back = cam.distort(cam.undistort(px))
    assert np.isnan(back[5]).all()
    assert_allclose(np.delete(back, 5, axis=0), np.delete(px, 5, axis=0), atol=1e-7)


def test_undistort_fast_tolerance_matches_exact_newton(dannce_cameras, rng):
    """The tolerance ``normalize`` uses (a last step below 1e-5) agrees with Newton run to
    1e-12 within 1e-10 on the real rig's lenses, over the whole image; distorting the result
    gives the pixels back."""
    cams = dannce_cameras
    stack = CameraStack(cams)
    u = rng.uniform(0, 1152, size=(6, 4000))
    v = rng.uniform(0, 1024, size=(6, 4000))
    xd, yd = stack.ideal_normalized(u, v, np.empty(u.shape), np.empty(u.shape))
    exact = undistort_normalized(xd, yd, stack.dist, tol=1e-12)
    fast = undistort_normalized(xd, yd, stack.dist, tol=1e-5)
    assert_allclose(fast[0], exact[0], atol=1e-10)
    assert_allclose(fast[1], exact[1], atol=1e-10)
    pu, pv = stack.pixels(exact[0], exact[1])
    assert_allclose(pu, u, atol=1e-8)
    assert_allclose(pv, v, atol=1e-8)


def test_floor_homography_inverse_goes_through_the_camera_model(rng):
    """The floor map's inverse distorts with the camera: transform then inverse is identity."""
    cam = look_at(
        (0.0, 0.0, -400.0),
        (0.0, 0.0, 0.0),
        name="bottom",
        dist=[-0.06, 0.01, 0.0, 0.0, 0.0],
        size=(1280, 1024),
    )
    marks = np.stack(np.meshgrid(np.linspace(-80, 80, 5), np.linspace(-80, 80, 5)), -1)
    marks = marks.reshape(-1, 2)
    px = cam.project(np.column_stack([marks, np.zeros(len(marks))]))
    floor = fit_floor_homography(px, marks, camera=cam)
    assert floor.rmse < 1e-6
    assert_allclose(floor.inverse_transform(floor.transform(px)), px, atol=1e-6)


def test_camera_methods_keep_the_leading_shape(rng):
    cam = ring(skew=1.0)[0]
    px = cam.project(rng.uniform(-40, 40, size=(3, 4, 3)))
    for method in (cam.normalize, cam.undistort, cam.distort):
        assert method(px).shape == (3, 4, 2)
    assert cam.project([1.0, 2.0, 3.0]).shape == (2,)
    assert_allclose(cam.undistort(px[0, 0]), cam.undistort(px)[0, 0])


def test_reprojection_error_is_the_mean_px_distance_over_the_used_views(rng):
    """Each point's mean distance over the views it uses; NaN where it uses none."""
    cams = ring()
    stack = CameraStack(cams)
    X = rng.uniform(-40, 40, size=(3, 5))
    u, v = (a.copy() for a in stack.project(X))
    u[0] += 3.0  # camera 0 off by (3, 4) px: 5 px
    v[0] += 4.0
    used = np.ones(u.shape, dtype=bool)
    used[:, 3] = [True, False, False, True]  # point 3: cameras 0 and 3
    used[:, 4] = False  # point 4: no view
    out = np.empty(5)
    stack.reprojection_error(X, u, v, used, None, out)
    assert_allclose(out[:3], 5.0 / 4, atol=1e-9)
    assert_allclose(out[3], 5.0 / 2, atol=1e-9)
    assert np.isnan(out[4])


def test_undistort_normalized_takes_any_shape_and_inverts_the_polynomial(dannce_cameras, rng):
    """Scalar coefficients on points of any shape (a scalar included), one set per row on
    (n_cameras, n): each result distorts back to its input, and a NaN stays NaN."""
    stack = CameraStack(dannce_cameras)
    one = np.asarray(dannce_cameras[2].dist)
    for shape in [(), (7,), (3, 4, 5)]:
        xd, yd = rng.uniform(-0.3, 0.3, size=(2, *shape))
        x, y = undistort_normalized(xd, yd, one)
        assert np.shape(x) == shape
        u, v = pixels(
            np.reshape(x, (1, -1)),
            np.reshape(y, (1, -1)),
            one[None],
            np.array([[1.0, 1.0, 0.0, 0.0, 0.0]]),
        )
        assert_allclose(u.reshape(shape), xd, atol=1e-12)
        assert_allclose(v.reshape(shape), yd, atol=1e-12)
    xd, yd = rng.uniform(-0.3, 0.3, size=(2, 6, 50))
    xd[2, 7] = np.nan
    x, y = undistort_normalized(xd, yd, stack.dist)
    assert np.isnan(x[2, 7]) and np.isnan(y[2, 7])
    u, v = pixels(x, y, stack.dist_rows, np.tile([1.0, 1.0, 0.0, 0.0, 0.0], (6, 1)))
    ok = ~np.isnan(xd)
    assert_allclose(u[ok], xd[ok], atol=1e-12)
    assert_allclose(v[ok], yd[ok], atol=1e-12)


def test_compiled_loops_fall_back_to_no_cache_where_none_can_be_written(monkeypatch):
    """Where numba finds no folder for its cache (a read-only installation, no writable home),
    a compiled loop is compiled in each process instead of failing on import."""
    import numba

    import sklift.utils._compiled as compiled_module

    real = numba.njit
    calls = []

    def njit(**options):
        calls.append(options)
        if options.get("cache"):
            raise RuntimeError("cannot cache function 'double': no locator available")
        return real(**options)

    monkeypatch.setattr(compiled_module.numba, "njit", njit)

    def double(a):
        return 2.0 * a

    loop = compiled_module.compiled(double)
    assert loop(np.arange(3.0)).tolist() == [0.0, 2.0, 4.0]
    assert [c.get("cache", False) for c in calls] == [True, False]
    assert all(c["nogil"] and c["error_model"] == "numpy" for c in calls)
