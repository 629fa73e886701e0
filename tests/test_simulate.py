import pickle

import cv2
import numpy as np
import pandas as pd
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from sklift.cameras import Camera
from sklift.datasets import (
    Rig,
    coverage_report,
    load_mouse3d,
    make_rig,
    make_rodent_motion,
    simulate_calibration_session,
    simulate_session,
)
from sklift.datasets._motion import _EARS, _NOSE, _PAW_ANCHORS, _TAILBASE, MOTION_KEYPOINTS
from sklift.utils import check_multiview

CAMERAS = ["bottom", "side1", "side2", "side3", "side4"]


@pytest.fixture(scope="module")
def session():
    return simulate_session(n_frames=3000, random_state=0)


def _lik(session):
    values, _, _ = check_multiview(session.detections)
    return values[..., 2]


def _in_image(session):
    values, _, _ = check_multiview(session.detections)
    return np.isfinite(values[..., 0])


def _standing_pose(heading=np.pi / 2):
    """The synthetic mouse standing at the origin, facing ``heading`` (default +y)."""
    body = np.concatenate(
        [_NOSE[None], _EARS, np.c_[_PAW_ANCHORS, np.zeros(4)], _TAILBASE[None]], axis=0
    )
    c, s = np.cos(heading), np.sin(heading)
    world = body.copy()
    world[:, 0] = c * body[:, 0] - s * body[:, 1]
    world[:, 1] = s * body[:, 0] + c * body[:, 1]
    return world


def _arena_points(radius, n, rng, z_max=100.0):
    r = radius * np.sqrt(rng.uniform(0, 1, n))
    a = rng.uniform(-np.pi, np.pi, n)
    return np.stack([r * np.cos(a), r * np.sin(a), rng.uniform(0, z_max, n)], axis=1)


# --- the rig -----------------------------------------------------------------------------


def test_make_rig_nominal_geometry():
    rig = make_rig()
    assert rig.camera_names == tuple(CAMERAS)
    assert rig.fps == 50.0 and rig.arena_radius == 200.0
    assert make_rig() == make_rig()  # deterministic without random_state
    bottom = rig["bottom"]
    assert bottom.center[2] < 0
    assert_allclose(bottom.R[2], [0, 0, 1], atol=1e-12)  # optical axis +z
    axes = []
    for cam in rig:
        assert cam.size == (1280, 1024)
        assert cam.K[0, 1] == 0  # no skew: cv2.projectPoints agrees
        assert 1000 <= cam.K[0, 0] <= 1500 and cam.K[0, 0] == cam.K[1, 1]
        assert -0.1 <= cam.dist[0] <= 0.1
        if cam.name == "bottom":
            continue
        axis = cam.R[2]
        axes.append(axis)
        assert abs(axis[2]) < 1e-12  # horizontal, orthogonal to the bottom camera
        assert 0 < cam.center[2] < 80  # about mouse height
        assert np.hypot(*cam.center[:2]) > rig.arena_radius  # outside the arena
        # Aimed at the arena centre.
        to_center = np.array([0.0, 0.0, cam.center[2]]) - cam.center
        assert_allclose(axis, to_center / np.linalg.norm(to_center), atol=1e-12)
    angles = np.degrees(np.arctan2([a[1] for a in axes], [a[0] for a in axes]))
    assert_allclose(np.diff(np.sort(angles)), 90.0, atol=1e-9)


def test_make_rig_sees_the_whole_arena():
    rig = make_rig()
    rng = np.random.default_rng(0)
    points = _arena_points(rig.arena_radius, 5000, rng)
    rim = np.linspace(-np.pi, np.pi, 360)
    rim = np.concatenate(
        [np.stack([200 * np.cos(rim), 200 * np.sin(rim), np.full(360, z)], 1) for z in (0, 100)]
    )
    for cam in rig:
        px = cam.project(np.concatenate([points, rim]))
        w, h = cam.size
        assert (px[:, 0] >= 0).all() and (px[:, 0] <= w - 1).all(), cam.name
        assert (px[:, 1] >= 0).all() and (px[:, 1] <= h - 1).all(), cam.name


def test_make_rig_jitter_is_small_and_seeded():
    nominal = make_rig()
    a, b, c = make_rig(random_state=0), make_rig(random_state=0), make_rig(random_state=1)
    assert a == b and a != c and a != nominal
    for cam, ref in zip(a, nominal, strict=True):
        assert np.linalg.norm(cam.center - ref.center) < 20
        angle = np.degrees(np.arccos(np.clip((np.trace(cam.R @ ref.R.T) - 1) / 2, -1, 1)))
        assert angle < 4
        assert cam.K[0, 1] == 0
    make_rig(random_state=np.random.default_rng(0))
    make_rig(random_state=np.random.RandomState(0))


def test_make_rig_options():
    rig = make_rig(arena_radius=300.0, image_size=(640, 512), distortion=False)
    assert rig.arena_radius == 300.0
    for cam in rig:
        assert cam.size == (640, 512)
        assert not cam.has_distortion
    assert rig["side1"].K[0, 0] == pytest.approx(make_rig()["side1"].K[0, 0] / 2)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"arena_radius": 0}, "arena_radius must be a positive number"),
        ({"image_size": (1280,)}, "image_size must be"),
        ({"image_size": (10, 10)}, "image_size must be"),
        ({"image_size": (640.5, 480)}, "whole pixels"),
    ],
)
def test_make_rig_rejects_bad_input(kwargs, match):
    with pytest.raises(ValueError, match=match):
        make_rig(**kwargs)


def test_rig_container_behaviour():
    rig = make_rig()
    assert len(rig) == 5
    assert [c.name for c in rig] == CAMERAS
    assert rig["side2"] is rig.cameras[2] and rig[2] is rig.cameras[2]
    assert "side3" in rig and "top" not in rig
    with pytest.raises(KeyError, match="No camera named 'top'"):
        rig["top"]
    with pytest.raises(AttributeError, match="immutable"):
        rig.fps = 30
    text = repr(rig)
    assert text.startswith("Rig(arena_radius=200, fps=50") and all(n in text for n in CAMERAS)
    assert pickle.loads(pickle.dumps(rig)) == rig
    assert hash(rig) == hash(make_rig())


def test_rig_rejects_bad_cameras():
    cam = make_rig()["bottom"]
    with pytest.raises(ValueError, match="unique"):
        Rig([cam, cam], arena_radius=200)
    with pytest.raises(ValueError, match="sklift.cameras.Camera"):
        Rig([cam, "side1"], arena_radius=200)
    with pytest.raises(ValueError, match="non-empty"):
        Rig([], arena_radius=200)


# --- projection ----------------------------------------------------------------------------


def test_simulate_session_projections_match_cv2():
    rig = make_rig(random_state=0)  # distortion and imperfect mounts
    rng = np.random.default_rng(0)
    points = _arena_points(rig.arena_radius, 400, rng).reshape(50, 8, 3)
    sim = simulate_session(points, rig, noise_px=0.0, random_state=0)
    for i, cam in enumerate(rig):
        expected, _ = cv2.projectPoints(points.reshape(-1, 3), cam.rvec, cam.t, cam.K, cam.dist)
        assert_allclose(sim.pixels[:, i].reshape(-1, 2), expected.reshape(-1, 2), atol=1e-6)


def test_simulate_session_noise_free_visible_detections_are_exact():
    pose = _standing_pose()[None].repeat(3, axis=0)
    sim = simulate_session(pose, keypoints=MOTION_KEYPOINTS, noise_px=0.0, outlier_fraction=0.0)
    values, _, _ = check_multiview(sim.detections)
    good = sim.visible & (values[..., 2] > 0.95)
    assert good.any()
    assert_allclose(values[..., :2][good], sim.pixels[good], atol=1e-9)


# --- occlusion and likelihoods ---------------------------------------------------------------


def test_simulate_session_far_paws_are_hidden_behind_the_body():
    # Facing +y: the left flank faces -x (side3), the right flank +x (side1).
    pose = _standing_pose(np.pi / 2)[None]
    sim = simulate_session(pose, keypoints=MOTION_KEYPOINTS, random_state=0)
    kp = {k: i for i, k in enumerate(MOTION_KEYPOINTS)}
    side1, side3 = CAMERAS.index("side1"), CAMERAS.index("side3")
    left = [kp["forepaw_left"], kp["hindpaw_left"]]
    right = [kp["forepaw_right"], kp["hindpaw_right"]]
    assert not sim.visible[0, side1, left].any()
    assert sim.visible[0, side1, right].all()
    assert not sim.visible[0, side3, right].any()
    assert sim.visible[0, side3, left].all()
    # Behind the mouse (side4 at -y) the nose is hidden; the front camera sees it.
    assert not sim.visible[0, CAMERAS.index("side4"), kp["nose"]]
    assert sim.visible[0, CAMERAS.index("side2"), kp["nose"]]
    # The bottom camera sees every paw through the floor.
    assert sim.visible[0, 0, left + right].all()
    # A hidden paw is still in the image: the detector guesses, with a low likelihood.
    assert np.isfinite(sim.detections[("side1", "forepaw_left", "x")]).all()


def test_simulate_session_likelihood_statistics(session):
    lik = _lik(session)
    in_image = _in_image(session)
    visible = session.visible & ~session.outliers
    occluded = in_image & ~session.visible & ~session.outliers
    assert np.median(lik[visible]) > 0.95
    assert np.mean(lik[visible] > 0.95) > 0.75  # visible: mostly reliable
    assert np.mean(lik[occluded] < 0.5) > 0.7  # occluded: mostly low
    between = (lik[occluded] > 0.5) & (lik[occluded] < 0.95)
    assert 0.05 < np.mean(between) < 0.3  # some in between
    assert occluded.mean() > 0.05  # occlusion happens
    # Errors: a visible detection is off by about noise_px, an occluded guess by tens of px.
    values, _, _ = check_multiview(session.detections)
    err = np.linalg.norm(values[..., :2] - session.pixels, axis=-1)
    reliable = visible & (lik > 0.95)
    assert 1.0 < np.median(err[reliable]) < 1.4  # Rayleigh median of sigma = 1 px is 1.18
    assert np.median(err[occluded]) > 10
    # The bottom camera, under the glass floor, sees most keypoints reliably.
    assert np.mean(lik[:, 0] > 0.95) > 0.7
    assert np.median(np.mean(lik[:, 0] > 0.95, axis=0)) > 0.75


def test_simulate_session_outside_image_is_nan():
    pose = _standing_pose()[None].repeat(2, axis=0)
    pose[1, :, :2] += 3000.0  # far outside every image
    sim = simulate_session(pose, keypoints=MOTION_KEYPOINTS, random_state=0)
    values, _, _ = check_multiview(sim.detections)
    assert np.isnan(values[1, ..., :2]).all() and (values[1, ..., 2] == 0).all()
    assert not sim.visible[1].any()
    assert np.isfinite(values[0, ..., :2]).all()


def test_simulate_session_missing_keypoints():
    pose = _standing_pose()[None].repeat(4, axis=0)
    pose[:, 2] = np.nan
    sim = simulate_session(pose, keypoints=MOTION_KEYPOINTS, random_state=0)
    values, _, _ = check_multiview(sim.detections)
    assert np.isnan(values[:, :, 2, :2]).all() and (values[:, :, 2, 2] == 0).all()
    assert np.isfinite(values[:, :, [0, 1, 3, 4, 5, 6, 7], :2]).all()
    assert not sim.visible[:, :, 2].any()


@pytest.mark.parametrize("fraction", [0.0, 0.02])
def test_simulate_session_confident_outliers(fraction):
    sim = simulate_session(n_frames=2000, outlier_fraction=fraction, random_state=1)
    in_image = _in_image(sim)
    rate = sim.outliers[in_image].mean()
    assert rate == pytest.approx(fraction, abs=0.003)
    assert not sim.outliers[~in_image].any()
    if fraction:
        lik = _lik(sim)
        assert (lik[sim.outliers] > 0.95).all()
        values, _, _ = check_multiview(sim.detections)
        err = np.linalg.norm(values[..., :2] - sim.pixels, axis=-1)[sim.outliers]
        assert np.mean(err > 15) > 0.9  # wrong by tens of px


def test_simulate_session_left_right_swaps():
    pose = _standing_pose(0.0)[None].repeat(400, axis=0)  # facing the side1 camera
    sim = simulate_session(pose, keypoints=MOTION_KEYPOINTS, outlier_fraction=0.5, random_state=0)
    values, _, _ = check_multiview(sim.detections)
    ear_left, ear_right = MOTION_KEYPOINTS.index("ear_left"), MOTION_KEYPOINTS.index("ear_right")
    out = sim.outliers[:, 1, ear_left]
    at_partner = (
        np.linalg.norm(values[:, 1, ear_left, :2] - sim.pixels[:, 1, ear_right], axis=-1) < 6
    )
    assert at_partner[out].mean() > 0.3  # about half the outliers are swaps


# --- coverage --------------------------------------------------------------------------------


def test_simulate_session_coverage_in_paper_range(session):
    report = coverage_report(session)
    uncovered = 1 - report.loc["(all)", "any_side"]
    assert 0.10 <= uncovered <= 0.20  # the paper: 14 %
    assert (report.loc[session.keypoints, "any_side"] > 0.9).all()


def test_coverage_report_counts_reliable_views():
    values = np.zeros((4, 3, 2, 3))
    values[..., :2] = 10.0
    # frame, camera, keypoint: likelihoods
    values[:, 0, :, 2] = 1.0  # bottom sees everything
    values[:2, 1, 0, 2] = 0.99  # side1 sees kp a in frames 0, 1
    values[2, 2, 0, 2] = 0.96  # side2 sees kp a in frame 2
    values[:, 2, 1, 2] = 0.97  # side2 sees kp b always
    values[3, 1, 1, 2] = 0.95  # not above the threshold
    frame = pd.DataFrame(
        values.reshape(4, -1),
        columns=pd.MultiIndex.from_product(
            [["bottom", "side1", "side2"], ["a", "b"], ["x", "y", "likelihood"]]
        ),
    )
    report = coverage_report(frame)
    assert report.index.tolist() == ["a", "b", "(all)"]
    assert report.columns.tolist() == ["bottom", "side1", "side2", "any_side"]
    assert_allclose(report["any_side"], [0.75, 1.0, 0.75])
    assert_allclose(report["side1"], [0.5, 0.0, 0.0])
    assert_allclose(report["bottom"], [1.0, 1.0, 1.0])
    only_side1 = coverage_report(frame, side_cameras=["side1"])
    assert_allclose(only_side1["any_side"], [0.5, 0.0, 0.0])
    assert_allclose(coverage_report(frame, threshold=0.9)["any_side"], [0.75, 1.0, 0.75])
    with pytest.raises(ValueError, match="Unknown side camera"):
        coverage_report(frame, side_cameras=["side9"])
    with pytest.raises(ValueError, match="threshold"):
        coverage_report(frame, threshold=1.5)


def test_coverage_report_accepts_a_session(session):
    assert coverage_report(session).equals(coverage_report(session.detections))


# --- real poses, reproducibility, input handling ---------------------------------------------


def test_simulate_session_real_mouse3d():
    mouse = load_mouse3d()
    rig = make_rig()
    radius = np.linalg.norm(mouse.poses[..., :2], axis=-1)
    # The recording's arena is not quite centred at the origin: 0.1 % of its keypoints lie up to
    # 214 mm from it; the default rig sees well beyond its 200 mm arena.
    assert np.mean(radius <= rig.arena_radius) > 0.998
    assert radius.max() < 1.1 * rig.arena_radius
    sim = simulate_session(mouse.poses, keypoints=mouse.keypoints, random_state=0)
    assert sim.keypoints == mouse.keypoints
    assert sim.pixels.shape == (3600, 5, 34, 2)
    values, cameras, keypoints = check_multiview(sim.detections)
    assert cameras == CAMERAS and keypoints == mouse.keypoints
    assert np.isfinite(values[..., :2]).all()  # every keypoint in every image
    report = coverage_report(sim)
    assert 0 < 1 - report.loc["(all)", "any_side"] < 0.8
    assert (report.loc[keypoints, "any_side"] > 0.9).all()


def test_simulate_session_seeded_runs_repeat():
    a = simulate_session(n_frames=200, random_state=5)
    b = simulate_session(n_frames=200, random_state=5)
    c = simulate_session(n_frames=200, random_state=6)
    pd.testing.assert_frame_equal(a.detections, b.detections)
    assert_array_equal(a.poses, b.poses)
    assert_array_equal(a.outliers, b.outliers)
    assert not np.array_equal(a.poses, c.poses)
    poses = make_rodent_motion(100, random_state=0).poses
    d = simulate_session(poses, random_state=5)
    e = simulate_session(poses, random_state=np.random.RandomState(5))
    pd.testing.assert_frame_equal(d.detections, e.detections)
    f = simulate_session(poses, random_state=6)
    assert not d.detections.equals(f.detections)


def test_simulate_session_output_layout(session):
    assert session.detections.shape == (3000, 5 * 8 * 3)
    assert session.detections.columns.names == ["camera", "keypoint", "coord"]
    assert session.poses.shape == (3000, 8, 3)
    assert session.pixels.shape == (3000, 5, 8, 2)
    assert session.visible.shape == session.outliers.shape == (3000, 5, 8)
    assert session.visible.dtype == bool and session.outliers.dtype == bool
    assert session.keypoints == list(MOTION_KEYPOINTS)
    assert session.camera_names == CAMERAS
    assert session.fps == 50.0 and isinstance(session.rig, Rig)
    assert session.behaviour.shape == (3000,)


def test_simulate_session_does_not_modify_input_and_takes_flat_poses():
    poses = make_rodent_motion(20, random_state=0).poses
    original = poses.copy()
    sim = simulate_session(poses, random_state=0)
    assert_array_equal(poses, original)
    flat = simulate_session(poses.reshape(20, -1), random_state=0)
    pd.testing.assert_frame_equal(sim.detections, flat.detections)
    assert sim.keypoints == [f"kp{i}" for i in range(8)]


def test_simulate_session_keypoint_subset():
    sim = simulate_session(n_frames=50, keypoints=["nose", "tailbase"], random_state=0)
    assert sim.keypoints == ["nose", "tailbase"]
    assert sim.poses.shape == (50, 2, 3)
    with pytest.raises(ValueError, match="subset of the simulated keypoints"):
        simulate_session(n_frames=50, keypoints=["tail_tip"])


def test_simulate_session_custom_rig():
    cams = [make_rig()["bottom"], make_rig()["side2"].replace(name="front")]
    rig = Rig(cams, arena_radius=200.0, fps=30.0)
    sim = simulate_session(n_frames=40, rig=rig, random_state=0)
    assert sim.camera_names == ["bottom", "front"] and sim.fps == 30.0
    assert coverage_report(sim).columns.tolist() == ["bottom", "front", "any_side"]


@pytest.mark.parametrize(
    "poses, kwargs, match",
    [
        (np.zeros((10, 8)), {}, "n_keypoints"),
        (np.zeros((10, 8, 2)), {}, "shape"),
        (np.zeros((10, 2, 8, 3)), {}, "shape"),
        (np.zeros(5), {}, "shape"),
        (np.zeros((0, 8, 3)), {}, "at least one frame"),
        (np.full((3, 8, 3), np.inf), {}, "inf"),
        (np.zeros((3, 8, 3)), {"keypoints": ["a", "b"]}, "2 keypoint names for poses3d with 8"),
        (np.zeros((3, 2, 3)), {"keypoints": ["a", "a"]}, "unique"),
        (np.array([["a"]]), {}, "numeric"),
        (None, {"n_frames": 0}, "n_frames must be an integer >= 1"),
        (None, {"noise_px": -1.0}, "noise_px"),
        (None, {"outlier_fraction": 1.5}, "outlier_fraction"),
        (None, {"rig": "bottom"}, "rig must be a sklift.datasets.Rig"),
    ],
)
def test_simulate_session_rejects_bad_input(poses, kwargs, match):
    with pytest.raises(ValueError, match=match):
        simulate_session(poses, **kwargs)


# --- calibration -------------------------------------------------------------------------------


def test_simulate_calibration_session():
    calib = simulate_calibration_session(n_positions=40, random_state=0)
    assert calib.keypoints == ["base", "marker_0", "marker_1", "marker_2"]
    assert calib.camera_names == CAMERAS
    assert calib.detections.shape == (40, 5 * 4 * 3)
    assert_allclose(calib.heights, [10, 40, 70])
    assert calib.positions.shape == (40, 2)
    assert np.linalg.norm(calib.positions, axis=1).max() < calib.rig.arena_radius
    assert_allclose(calib.points3d[:, 0, 2], 0)
    assert_allclose(calib.points3d[:, 1:, 2], np.broadcast_to([10, 40, 70], (40, 3)))
    assert_allclose(calib.points3d[..., :2], np.broadcast_to(calib.positions[:, None], (40, 4, 2)))
    values, _, _ = check_multiview(calib.detections)
    assert np.isfinite(values[..., :2]).all()
    # The bottom camera sees the base, the side cameras the markers.
    assert calib.visible[:, 0, 0].all() and not calib.visible[:, 0, 1:].any()
    assert calib.visible[:, 1:, 1:].all() and not calib.visible[:, 1:, 0].any()
    lik = values[..., 2]
    assert np.mean(lik[:, 1:, 1:] > 0.95) > 0.9
    assert np.mean(lik[:, 0, 1:] < 0.95) == 1.0
    err = np.linalg.norm(values[..., :2] - calib.pixels, axis=-1)[calib.visible]
    assert np.median(err) < 1.0  # noise_px = 0.5
    # Floor marks for a homography.
    assert_allclose(calib.floor_points[:, 2], 0)
    assert len(calib.floor_points) >= 20
    expected = calib.rig["bottom"].project(calib.floor_points)
    assert np.abs(calib.floor_pixels - expected).max() < 3


def test_simulate_calibration_session_options_and_repeat():
    a = simulate_calibration_session(n_positions=10, heights=[20.0, 60.0], random_state=1)
    b = simulate_calibration_session(n_positions=10, heights=[20.0, 60.0], random_state=1)
    assert a.keypoints == ["base", "marker_0", "marker_1"]
    pd.testing.assert_frame_equal(a.detections, b.detections)
    assert_array_equal(a.floor_pixels, b.floor_pixels)
    with pytest.raises(ValueError, match="heights"):
        simulate_calibration_session(heights=[10.0, -5.0])
    with pytest.raises(ValueError, match="distinct"):
        simulate_calibration_session(heights=[10.0, 10.0])
    with pytest.raises(ValueError, match="n_positions must be an integer >= 1"):
        simulate_calibration_session(n_positions=0)


def test_simulated_cameras_are_sklift_cameras():
    assert all(isinstance(c, Camera) for c in make_rig())
