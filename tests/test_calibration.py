import cv2
import numpy as np
import pytest
from numpy.testing import assert_allclose

from sklift.cameras import Camera, CharucoBoard, Checkerboard, calibrate_cameras
from sklift.cameras._calibration import _rodrigues
from sklift.triangulation import triangulate_dlt


def look_at(name, center, target, f=900.0, dist=None, size=(1280, 1024)):
    center = np.asarray(center, float)
    fwd = np.asarray(target, float) - center
    fwd /= np.linalg.norm(fwd)
    right = np.cross(fwd, [0.0, -1.0, 0.0])
    right /= np.linalg.norm(right)
    down = np.cross(fwd, right)
    R = np.stack([right, down, fwd])
    K = [[f, 0, (size[0] - 1) / 2 + 7], [0, f * 1.002, (size[1] - 1) / 2 - 5], [0, 0, 1]]
    return Camera(name, K, dist, R, -R @ center, size=size)


def random_board_poses(board, n, rng, centre=(0.0, 0.0, 700.0), spread=(200, 150, 200), tilt=0.8):
    """Board-to-world poses: board centred near ``centre``, facing -z (the cameras), tilted."""
    obj = board.object_points()
    mid = (obj.min(axis=0) + obj.max(axis=0)) / 2
    poses = []
    for _ in range(n):
        axis = rng.normal(size=3)
        axis[2] = 0
        tilt_vec = axis / np.linalg.norm(axis) * rng.uniform(0.1, tilt)
        spin = np.array([0.0, 0.0, rng.uniform(-np.pi, np.pi)])
        R = cv2.Rodrigues(tilt_vec)[0] @ cv2.Rodrigues(spin)[0]
        c = np.asarray(centre) + rng.uniform(-1, 1, 3) * spread
        poses.append((cv2.Rodrigues(R)[0].ravel(), c - R @ mid))
    return poses


def synthetic_corners(cams, board, poses, rng=None, noise=0.0):
    """(n_cameras, n_views, n_corners, 2) with NaN where a corner is outside the image or the
    camera sees the back of the board."""
    obj = board.object_points()
    out = np.full((len(cams), len(poses), board.n_corners, 2), np.nan)
    for v, (rv, tv) in enumerate(poses):
        R = cv2.Rodrigues(np.asarray(rv, float))[0]
        centre = (obj @ R.T + tv).mean(axis=0)
        for c, cam in enumerate(cams):
            if R[:, 2] @ (centre - cam.center) <= 0:
                continue
            px = board.project(cam, rv, tv)
            if noise:
                px = px + rng.normal(scale=noise, size=px.shape)
            inside = (px >= 0).all(axis=1) & (px[:, 0] < cam.size[0]) & (px[:, 1] < cam.size[1])
            out[c, v, inside] = px[inside]
    return out


def relative(a, b):
    """Pose of camera b relative to camera a: (R, t) with x_b = R x_a + t."""
    R = b.R @ a.R.T
    return R, b.t - R @ a.t


def rotation_angle_deg(R1, R2):
    return np.degrees(np.linalg.norm(cv2.Rodrigues(R1 @ R2.T)[0]))


@pytest.fixture
def rng():
    return np.random.default_rng(0)


@pytest.fixture
def rig():
    dist = [
        [-0.25, 0.08, 0.001, -0.0005, 0.0],
        [-0.18, 0.05, 0.0, 0.0008, 0.0],
        [-0.3, 0.1, -0.001, 0.0, 0.0],
    ]
    centres = [(-250, 20, 0), (0, -60, 30), (260, 10, -20)]
    return [
        look_at(f"cam{i}", c, (0, 0, 700), dist=d)
        for i, (c, d) in enumerate(zip(centres, dist, strict=True))
    ]


# ---------------------------------------------------------------- boards


def test_rodrigues_matches_cv2(rng):
    r = np.concatenate([rng.normal(size=(20, 3)), [[0, 0, 0], [1e-14, 0, 0], [np.pi, 0, 0]]])
    expected = np.stack([cv2.Rodrigues(v)[0] for v in r])
    assert_allclose(_rodrigues(r), expected, atol=1e-12)


def test_checkerboard_object_points():
    board = Checkerboard(4, 3, square_size=10.0)
    pts = board.object_points()
    assert pts.shape == (12, 3) and board.n_corners == 12
    assert_allclose(pts[[0, 1, 4, 11]], [[0, 0, 0], [10, 0, 0], [0, 10, 0], [30, 20, 0]])


@pytest.mark.parametrize(
    "spin", [0.0, 1.2, np.pi, -2.0], ids=["upright", "turned", "half-turn", "other"]
)
def test_checkerboard_render_detect_in_object_order(spin):
    board = Checkerboard(9, 6, square_size=20.0)
    cam = Camera(
        "c",
        [[800, 0, 319.5], [0, 800, 239.5], [0, 0, 1]],
        None,
        np.eye(3),
        np.zeros(3),
        size=(640, 480),
    )
    R = cv2.Rodrigues(np.array([0.25, -0.3, 0.0]))[0] @ cv2.Rodrigues(np.array([0.0, 0.0, spin]))[0]
    mid = board.object_points().mean(axis=0)
    rvec, tvec = cv2.Rodrigues(R)[0].ravel(), np.array([0.0, 0.0, 520.0]) - R @ mid
    image = board.render(cam, rvec, tvec)
    assert image.shape == (480, 640) and image.dtype == np.uint8
    corners, ids = board.detect(image)
    assert_allclose(ids, np.arange(54))
    assert np.abs(corners - board.project(cam, rvec, tvec)).max() < 0.35
    # BGR images and float images in [0, 1] are accepted too.
    bgr = np.repeat(image[:, :, None], 3, axis=2)
    assert_allclose(board.detect(bgr)[0], corners)
    assert_allclose(board.detect(image / 255.0)[0], corners, atol=1e-3)


def test_checkerboard_symmetric_board_warns_and_bad_args():
    with pytest.warns(UserWarning, match="half turn"):
        Checkerboard(6, 4, 20.0)
    with pytest.raises(ValueError, match="n_cols must be an integer >= 2"):
        Checkerboard(1, 4, 20.0)
    with pytest.raises(ValueError, match="square_size must be a positive number"):
        Checkerboard(5, 4, -1)


def test_detect_many_marks_missing_boards_nan():
    board = Checkerboard(5, 4, square_size=20.0)
    blank = np.full((240, 320), 128, np.uint8)
    corners = board.detect_many([blank, blank])
    assert corners.shape == (2, 20, 2) and np.isnan(corners).all()
    with pytest.raises(ValueError, match="Expected a grayscale"):
        board.detect(np.zeros((4, 4, 2)))


def test_charuco_render_detect_ids_and_partial_view():
    board = CharucoBoard(7, 5, square_size=30.0, marker_size=22.0)
    assert board.n_corners == 24
    cam = Camera(
        "c",
        [[800, 0, 319.5], [0, 800, 239.5], [0, 0, 1]],
        None,
        np.eye(3),
        np.zeros(3),
        size=(640, 480),
    )
    for rvec, tvec in [([0.1, 0.2, 0.0], [-100, -70, 500]), ([0.3, -0.4, 2.5], [80, 60, 520])]:
        corners, ids = board.detect(board.render(cam, rvec, tvec))
        assert len(ids) == 24
        assert np.abs(corners - board.project(cam, rvec, tvec)[ids]).max() < 0.5
    # Half the board out of the image: the corners that are found keep their ids.
    rvec, tvec = [0.1, 0.2, 0.0], [60, -70, 500]
    corners, ids = board.detect(board.render(cam, rvec, tvec))
    assert 0 < len(ids) < 24
    assert np.abs(corners - board.project(cam, rvec, tvec)[ids]).max() < 0.5
    with pytest.raises(ValueError, match="Unknown ArUco dictionary"):
        CharucoBoard(5, 4, 30.0, 20.0, dictionary="DICT_9X9")
    with pytest.raises(ValueError, match="marker_size"):
        CharucoBoard(5, 4, 30.0, 30.0)


# ---------------------------------------------------------------- calibration


def test_calibrate_cameras_from_rendered_images(rng):
    board = Checkerboard(7, 6, square_size=25.0)
    K = [[700, 0, 319.5], [0, 700, 239.5], [0, 0, 1]]
    size = (640, 480)
    cams = [
        look_at("left", (-90, 0, 0), (0, 0, 600), f=700, size=size),
        look_at("right", (90, 10, 0), (0, 0, 600), f=700, size=size),
    ]
    cams = [c.replace(K=K) for c in cams]
    poses = random_board_poses(board, 12, rng, centre=(0, 0, 600), spread=(60, 40, 60), tilt=0.5)
    images = [[board.render(c, rv, tv) for rv, tv in poses] for c in cams]
    est, report = calibrate_cameras({"left": images[0], "right": images[1]}, board)
    assert [c.name for c in est] == ["left", "right"] and est[0].size == size
    for e in est:
        assert_allclose(e.K, K, rtol=0.01, atol=1.5)
    R_true, t_true = relative(*cams)
    R_est, t_est = relative(*est)
    assert rotation_angle_deg(R_est, R_true) < 0.2
    assert np.linalg.norm(t_est - t_true) < 1.5  # mm, of a 180 mm baseline
    assert (report["n_views"] >= 8).all()
    assert (report["reprojection_error_px"] < 0.3).all()


def test_bundle_adjustment_recovers_distorted_rig(rig, rng):
    board = Checkerboard(9, 6, square_size=40.0)
    poses = random_board_poses(board, 25, rng)
    corners = synthetic_corners(rig, board, poses, rng, noise=0.2)
    est, report = calibrate_cameras(corners, board, image_sizes=(1280, 1024))
    for e, t in zip(est, rig, strict=True):
        assert_allclose(e.K[[0, 1], [0, 1]], t.K[[0, 1], [0, 1]], rtol=0.002)
        assert_allclose(e.K[:2, 2], t.K[:2, 2], atol=2.0)
        assert_allclose(e.dist[:4], t.dist[:4], atol=0.01)
    for c in (1, 2):
        R_true, t_true = relative(rig[0], rig[c])
        R_est, t_est = relative(est[0], est[c])
        assert rotation_angle_deg(R_est, R_true) < 0.1
        assert np.linalg.norm(t_est - t_true) < 1.0  # mm, of 250 and 510 mm baselines
    assert_allclose(est[0].R, np.eye(3), atol=1e-12)
    assert_allclose(est[0].t, 0, atol=1e-12)
    # The residuals are the corner noise (0.2 px per coordinate -> 0.25 px mean distance).
    assert (report["reprojection_error_px"].between(0.15, 0.35)).all()
    assert report.attrs["success"] and report.attrs["reference_camera"] == "cam0"
    # The calibration triangulates: points in front of the rig come back in cam0's frame.
    pts = rng.uniform(-50, 50, size=(20, 4, 3)) + [0, 0, 700]
    det = np.stack([c.project(pts) for c in rig], axis=1)
    got = triangulate_dlt(det, est).points
    truth_in_cam0 = rig[0].to_camera_frame(pts)
    assert np.abs(got - truth_in_cam0).mean() < 0.5


def test_bundle_adjustment_robust_loss_resists_bad_corners(rig, rng):
    board = Checkerboard(9, 6, square_size=40.0)
    pair = [rig[0], rig[2]]
    poses = random_board_poses(board, 12, rng)
    corners = synthetic_corners(pair, board, poses, rng, noise=0.2)
    found = np.isfinite(corners[..., 0])
    bad = found & (rng.random(found.shape) < 0.03)
    corners[bad] += rng.choice([-1, 1], size=(bad.sum(), 2)) * 8.0
    errors = {}
    for loss in ("linear", "soft_l1"):
        est, _ = calibrate_cameras(
            corners,
            board,
            image_sizes=(1280, 1024),
            solver_options={"loss": loss, "f_scale": 0.5},
        )
        errors[loss] = np.linalg.norm(relative(*est)[1] - relative(*pair)[1])
    assert errors["soft_l1"] < 0.5 * errors["linear"]
    assert errors["soft_l1"] < 1.0


def test_calibrate_cameras_board_origin_and_reference(rig, rng):
    board = Checkerboard(9, 6, square_size=25.0)
    poses = random_board_poses(board, 15, rng)
    corners = synthetic_corners(rig, board, poses)
    est, report = calibrate_cameras(
        corners, board, image_sizes=(1280, 1024), origin="board", reference_camera="cam1"
    )
    v0 = int(
        np.flatnonzero(
            np.isfinite(corners[1, :, 0, 0]) | np.isfinite(corners[1, :, :, 0]).any(axis=1)
        )[0]
    )
    # In the board frame of view v0 the corners are the object points.
    for c, cam in enumerate(est):
        seen = np.isfinite(corners[c, v0, :, 0])
        assert_allclose(cam.project(board.object_points())[seen], corners[c, v0, seen], atol=1e-3)
    assert report.attrs["origin"] == "board" and report.attrs["reference_camera"] == "cam1"


def test_calibrate_cameras_charuco_partial_corners(rig, rng):
    board = CharucoBoard(8, 6, square_size=45.0, marker_size=33.0)
    poses = random_board_poses(board, 20, rng)
    corners = synthetic_corners(rig, board, poses, rng, noise=0.1)
    drop = rng.random(corners.shape[:3]) < 0.3  # ChArUco views are often partial
    corners[drop] = np.nan
    est, report = calibrate_cameras(corners, board, image_sizes=(1280, 1024))
    R_true, t_true = relative(rig[0], rig[1])
    R_est, t_est = relative(est[0], est[1])
    assert rotation_angle_deg(R_est, R_true) < 0.1
    assert np.linalg.norm(t_est - t_true) < 1.0
    assert (report["n_points"] > 100).all()


def test_calibrate_cameras_errors(rig, rng):
    board = Checkerboard(9, 6, square_size=25.0)
    poses = random_board_poses(board, 10, rng)
    corners = synthetic_corners(rig, board, poses)
    with pytest.raises(ValueError, match="same number of synchronised views"):
        calibrate_cameras([corners[0], corners[1, :5]], board, image_sizes=(1280, 1024))
    with pytest.raises(ValueError, match="Image sizes of camera"):
        calibrate_cameras(list(corners), board)
    with pytest.raises(ValueError, match=r"must have shape \(n_views, 54, 2\)"):
        calibrate_cameras([corners[0][:, :10]], board, image_sizes=(1280, 1024))
    few = corners.copy()
    few[2, 2:] = np.nan
    with pytest.raises(ValueError, match="'cam2' sees the board fully enough .* in 2 view"):
        calibrate_cameras(few, board, image_sizes=(1280, 1024))
    apart = np.concatenate([corners, corners], axis=1)
    apart[2, :10] = np.nan  # cam2 sees only the second half of the views ...
    apart[:2, 10:] = np.nan  # ... which nobody else sees
    with pytest.raises(ValueError, match=r"\['cam2'\] share no board view"):
        calibrate_cameras(apart, board, image_sizes=(1280, 1024))
    with pytest.raises(ValueError, match="board must be"):
        calibrate_cameras(corners, "checkerboard", image_sizes=(1280, 1024))
    with pytest.raises(ValueError, match="origin must be one of"):
        calibrate_cameras(corners, board, image_sizes=(1280, 1024), origin="floor")


# ---------------------------------------------------------------- flags and solver options


@pytest.fixture
def k3_rig():
    """Two cameras whose lenses have a 6th-order radial term (k3 != 0)."""
    dist = [[-0.25, 0.08, 0.001, -0.0005, 0.4], [-0.18, 0.05, 0.0, 0.0008, 0.3]]
    centres = [(-250, 20, 0), (0, -60, 30)]
    return [
        look_at(f"cam{i}", c, (0, 0, 700), dist=d)
        for i, (c, d) in enumerate(zip(centres, dist, strict=True))
    ]


@pytest.fixture
def k3_corners(k3_rig, rng):
    board = Checkerboard(9, 6, square_size=40.0)
    poses = random_board_poses(board, 16, rng)
    return board, synthetic_corners(k3_rig, board, poses, rng, noise=0.1)


def _lens_error(est, truth):
    """Mean pixel distance of a grid of camera-frame rays over the image, by est and truth."""
    grid = np.stack(np.meshgrid(np.linspace(-0.6, 0.6, 13), np.linspace(-0.5, 0.5, 11)), -1)
    rays = np.column_stack([grid.reshape(-1, 2), np.ones(grid.size // 2)])
    errors = []
    for e, t in zip(est, truth, strict=True):
        e, t = (c.replace(R=np.eye(3), t=np.zeros(3)) for c in (e, t))
        errors.append(np.linalg.norm(e.project(rays) - t.project(rays), axis=-1).mean())
    return float(np.mean(errors))


def test_calibrate_cameras_flags_zero_fits_k3(k3_rig, k3_corners):
    board, corners = k3_corners
    default, fixed = calibrate_cameras(corners, board, image_sizes=(1280, 1024))
    free, report = calibrate_cameras(corners, board, image_sizes=(1280, 1024), flags=0)
    assert all(c.dist[4] == 0 for c in default)  # CALIB_FIX_K3 by default
    assert all(c.dist[4] > 0.1 for c in free)
    assert _lens_error(free, k3_rig) < 0.5 * _lens_error(default, k3_rig)
    # With k3 the residuals are the corner noise (0.1 px per coordinate -> 0.14 px rms).
    assert (report["rms_px"] < 0.15).all() and (fixed["rms_px"] > report["rms_px"]).all()
    assert report.attrs["success"]


def test_calibrate_cameras_zero_tangent_and_fixed_terms(k3_corners):
    board, corners = k3_corners
    flags = cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST
    est, _ = calibrate_cameras(corners, board, image_sizes=(1280, 1024), flags=flags)
    for cam in est:
        assert_allclose(cam.dist[2:], 0.0, atol=0)  # p1 = p2 = k3 = 0 after the adjustment too
        assert abs(cam.dist[0]) > 0.05
    flags = cv2.CALIB_FIX_K1 | cv2.CALIB_FIX_PRINCIPAL_POINT
    est, _ = calibrate_cameras(corners, board, image_sizes=(1280, 1024), flags=flags)
    for cam in est:
        assert cam.dist[0] == 0
        assert_allclose(cam.K[:2, 2], [639.5, 511.5], atol=0.51)  # the image centre


def test_calibrate_cameras_fix_intrinsic_keeps_cv2_intrinsics(k3_corners):
    board, corners = k3_corners
    flags = cv2.CALIB_FIX_INTRINSIC | cv2.CALIB_FIX_K3
    est, report = calibrate_cameras(corners, board, image_sizes=(1280, 1024), flags=flags)
    adjusted, _ = calibrate_cameras(corners, board, image_sizes=(1280, 1024))
    obj = board.object_points().astype(np.float32)
    for c, cam in enumerate(est):
        full = np.isfinite(corners[c]).all(axis=(1, 2))  # a checkerboard view counts if complete
        img = [corners[c, v].astype(np.float32) for v in np.flatnonzero(full)]
        _, K, dist, _, _ = cv2.calibrateCamera(
            [obj] * len(img), img, (1280, 1024), None, None, flags=cv2.CALIB_FIX_K3
        )
        assert_allclose(cam.K, K, rtol=1e-9)
        assert_allclose(cam.dist, np.ravel(dist)[:5], rtol=1e-9, atol=1e-12)
        assert not np.allclose(adjusted[c].K, K, rtol=1e-9)  # without the flag they move
    assert report.attrs["success"]


def test_calibrate_cameras_solver_options_reach_least_squares(k3_corners):
    board, corners = k3_corners
    _, report = calibrate_cameras(
        corners, board, image_sizes=(1280, 1024), solver_options={"max_nfev": 1}
    )
    assert report.attrs["nfev"] == 1
    _, report = calibrate_cameras(
        corners,
        board,
        image_sizes=(1280, 1024),
        flags=0,
        solver_options={"loss": "huber", "f_scale": 2.0, "ftol": 1e-10, "x_scale": 1.0},
    )
    assert report.attrs["success"] and (report["rms_px"] < 0.15).all()


@pytest.mark.parametrize(
    ("kwargs", "error", "message"),
    [
        (
            {"flags": cv2.CALIB_RATIONAL_MODEL},
            ValueError,
            r"bit\(s\) 0x4000 .* supported flags are",
        ),
        ({"flags": cv2.CALIB_USE_INTRINSIC_GUESS}, ValueError, "cv2.CALIB_FIX_K3"),
        ({"flags": "k3"}, ValueError, "flags must be a non-negative int"),
        ({"solver_options": {"tol": 1e-3}}, ValueError, r"Unknown .*\['tol'\].* loss, f_scale"),
        ({"solver_options": {"method": "lm"}}, ValueError, r"cannot set \['method'\]"),
        ({"solver_options": {"jac": "3-point"}}, ValueError, r"cannot set \['jac'\]"),
        ({"solver_options": {"loss": "l2"}}, ValueError, "'loss' parameter of calibrate_cameras"),
        (
            {"solver_options": {"f_scale": 0}},
            ValueError,
            "'f_scale' parameter of calibrate_cameras",
        ),
        (
            {"solver_options": {"max_nfev": 0}},
            ValueError,
            "'max_nfev' parameter of calibrate_cameras",
        ),
        ({"solver_options": "soft_l1"}, ValueError, "solver_options must be a dict"),
        ({"fix_k3": False}, TypeError, "unexpected keyword argument 'fix_k3'"),
        ({"zero_tangent_dist": True}, TypeError, "unexpected keyword argument"),
        ({"fix_intrinsics": True}, TypeError, "unexpected keyword argument"),
        ({"loss": "soft_l1"}, TypeError, "unexpected keyword argument 'loss'"),
        ({"f_scale": 0.5}, TypeError, "unexpected keyword argument"),
        ({"max_nfev": 5}, TypeError, "unexpected keyword argument"),
    ],
)
def test_calibrate_cameras_bad_flags_and_solver_options(k3_corners, kwargs, error, message):
    board, corners = k3_corners
    with pytest.raises(error, match=message):
        calibrate_cameras(corners, board, image_sizes=(1280, 1024), **kwargs)
