"""make_virtual_views and CameraLifter: one model that lifts from any calibrated camera."""

import pickle

import numpy as np
import pandas as pd
import pytest
from sklearn.base import clone
from sklearn.dummy import DummyRegressor
from sklearn.pipeline import Pipeline
from sklearn.preprocessing import FunctionTransformer

from sklift.cameras import Camera
from sklift.datasets import load_dannce_rig, load_mouse3d, look_at, make_virtual_views
from sklift.lifting import CameraLifter
from sklift.lifting._camera_features import (
    CameraGeometry,
    decode,
    encode_inputs,
    encode_targets,
)
from sklift.nn import LinearLifter

KEYPOINTS = ["Nose", "Ear_R", "Ear_L", "Head", "Trunk", "Tail_0", "Forepaw_L", "Forepaw_R"]


@pytest.fixture(scope="module")
def mouse():
    data = load_mouse3d()
    idx = [data.keypoints.index(k) for k in KEYPOINTS]
    return data.poses[:, idx]


@pytest.fixture(scope="module")
def fitted(mouse):
    views = make_virtual_views(mouse[:1200], n_views=6, random_state=0)
    lifter = LinearLifter(hidden_size=64, n_blocks=1, max_epochs=4, batch_size=128,
                          random_state=0, num_threads=1)  # fmt: skip
    model = CameraLifter(lifter, keypoints=KEYPOINTS)
    return model.fit(views.X, views.y, camera=views.cameras, camera_index=views.camera_index)


def _side_camera():
    return look_at([350.0, -120.0, 90.0], [0.0, 0.0, 20.0], size=(1280, 1024), name="side")


def _flat(P):
    return P.reshape(len(P), -1)


# ------------------------------------------------------------------ look_at
def test_look_at_puts_the_target_at_the_principal_point_and_up_up_the_image():
    cam = look_at([300.0, 200.0, 150.0], [10.0, -5.0, 20.0], size=(640, 480))
    px = cam.project(np.array([[10.0, -5.0, 20.0], [10.0, -5.0, 40.0]]))
    np.testing.assert_allclose(px[0], [320.0, 240.0], atol=1e-9)
    assert abs(px[1, 0] - 320.0) < 1e-9  # straight above the target: the same column
    assert px[1, 1] < px[0, 1]  # and higher up the image
    np.testing.assert_allclose(cam.center, [300.0, 200.0, 150.0], atol=1e-9)


def test_look_at_straight_up_has_a_valid_rotation():
    cam = look_at([0.0, 0.0, -400.0], [0.0, 0.0, 0.0])
    np.testing.assert_allclose(cam.R @ cam.R.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(cam.project([[0.0, 0.0, 0.0]]), [[0.0, 0.0]], atol=1e-9)


def test_look_at_needs_a_target_apart_from_the_centre():
    with pytest.raises(ValueError, match="apart from the centre"):
        look_at([1.0, 2.0, 3.0], [1.0, 2.0, 3.0])


# -------------------------------------------------------- make_virtual_views
def test_make_virtual_views_shapes_and_groups(mouse):
    v = make_virtual_views(mouse[:50], n_views=3, random_state=0)
    assert v.X.shape == (150, 16) and v.y.shape == (150, 24)
    assert len(v.cameras) == 3
    np.testing.assert_array_equal(v.camera_index, np.repeat([0, 1, 2], 50))
    np.testing.assert_array_equal(v.groups, np.repeat([0, 1, 2], 50))
    np.testing.assert_array_equal(v.y[100:], _flat(mouse[:50]))
    # Each row is the pose seen through its own camera.
    np.testing.assert_allclose(v.X[50:100], _flat(v.cameras[1].project(mouse[:50])))


def test_make_virtual_views_respects_the_ranges_and_repeats_when_seeded(mouse):
    kw = dict(n_views=20, elevation=(-90, -30), distance=(400, 500), random_state=3)
    v = make_virtual_views(mouse[:20], **kw)
    assert np.all((v.elevation >= -90) & (v.elevation <= -30))
    assert np.all((v.distance >= 400) & (v.distance <= 500))
    target = np.mean(mouse[:20], axis=(0, 1))
    heights = np.array([c.center[2] for c in v.cameras])
    assert np.all(heights < target[2])  # every camera below the floor's target
    again = make_virtual_views(mouse[:20], **kw)
    np.testing.assert_array_equal(v.X, again.X)
    assert v.cameras == again.cameras


def test_make_virtual_views_aims_every_camera_at_the_centre_of_the_poses(mouse):
    v = make_virtual_views(mouse[:20], n_views=5, random_state=0)
    np.testing.assert_allclose(v.target, np.mean(mouse[:20], axis=(0, 1)))
    for cam in v.cameras:  # the target falls on each camera's principal point
        px = cam.project(v.target[None, None])[0, 0]
        np.testing.assert_allclose(px, cam.K[:2, 2], atol=1e-6)
    with pytest.raises(TypeError, match="target"):  # the point is no longer a setting
        make_virtual_views(mouse[:20], target=np.zeros(3))


def test_make_virtual_views_draws_around_a_rig():
    rig = load_dannce_rig()
    poses = rig.labels3d[:10]
    v = make_virtual_views(poses, n_views=30, cameras=rig.cameras, random_state=0)
    target = np.nanmean(poses, axis=(0, 1))
    d = np.linalg.norm(np.stack([c.center for c in rig.cameras]) - target, axis=1)
    assert v.distance.min() >= 0.8 * d.min() - 1e-9
    assert v.distance.max() <= 1.2 * d.max() + 1e-9
    assert np.isnan(v.X).any()  # the rig's unlabelled keypoints stay missing


def test_make_virtual_views_keeps_sequences_apart(mouse):
    groups = np.repeat([7, 9], 10)
    v = make_virtual_views(mouse[:20], n_views=2, groups=groups, random_state=0)
    np.testing.assert_array_equal(v.groups, np.repeat([0, 1, 2, 3], 10))


def test_make_virtual_views_noise_is_seeded(mouse):
    a = make_virtual_views(mouse[:5], n_views=2, noise=1.0, random_state=0)
    b = make_virtual_views(mouse[:5], n_views=2, random_state=0)
    diff = a.X - b.X
    assert 0.3 < np.std(diff) < 3


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(poses=np.zeros((4, 5))), "poses must have shape"),
        (dict(poses=np.full((2, 3, 3), np.inf)), "finite or NaN"),
        (dict(poses=np.full((2, 3, 3), 1e30)), "1e"),
        (dict(poses=np.zeros((2, 3, 3)), elevation=(-95, 0)), "elevation"),
        (dict(poses=np.zeros((2, 3, 3)), distance=(500, 100)), "distance"),
        (dict(poses=np.full((2, 3, 3), np.nan)), "all NaN"),
    ],
)
def test_make_virtual_views_rejects_bad_input(kwargs, match):
    with pytest.raises(ValueError, match=match):
        make_virtual_views(**kwargs)


# ------------------------------------------------------------ the encoding
def test_encoding_round_trips_exactly(mouse):
    cam = load_dannce_rig().cameras[2]  # real lens distortion
    geometry = CameraGeometry(cam)
    pixels = cam.project(mouse[:40])
    seen = np.isfinite(pixels).all(axis=2)
    _, rays, center, spread = encode_inputs(pixels, geometry, seen)
    targets = encode_targets(mouse[:40], geometry, center, spread)
    np.testing.assert_allclose(decode(targets, geometry, rays, center, spread), mouse[:40],
                               atol=1e-6)  # fmt: skip
    hidden = np.full_like(rays, np.nan)  # from the predicted rays alone
    np.testing.assert_allclose(decode(targets, geometry, hidden, center, spread), mouse[:40],
                               atol=1e-6)  # fmt: skip


def test_encoding_does_not_depend_on_the_roll_or_the_intrinsics(mouse):
    cam = look_at([300.0, 100.0, 120.0], [0.0, 0.0, 10.0])
    a = 0.7
    roll = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    K = [[1500.0, 0.0, 700.0], [0.0, 1500.0, 500.0], [0.0, 0.0, 1.0]]
    rolled = Camera("rolled", K=K, dist=None, R=roll @ cam.R, t=roll @ cam.t)
    out = []
    for c in (cam, rolled):
        pixels = c.project(mouse[:30])
        out.append(encode_inputs(pixels, CameraGeometry(c), np.ones((30, 8), bool))[0])
    np.testing.assert_allclose(out[0], out[1], atol=1e-9)


# ------------------------------------------------------------- CameraLifter
def test_predictions_lie_on_the_lines_of_sight(fitted, mouse):
    cam = _side_camera()
    X = _flat(cam.project(mouse[1500:1600]))
    P = fitted.predict(X, camera=cam).reshape(100, 8, 3)
    np.testing.assert_allclose(_flat(cam.project(P)), X, atol=1e-6)
    assert P.shape == (100, 8, 3) and np.isfinite(P).all()


def test_it_beats_the_mean_pose_on_a_camera_it_never_saw(fitted, mouse):
    cam = _side_camera()
    test = mouse[2500:2800]
    X, y = _flat(cam.project(test)), _flat(test)
    views = make_virtual_views(mouse[:1200], n_views=6, random_state=0)
    mean = CameraLifter(DummyRegressor()).fit(
        views.X, views.y, camera=views.cameras, camera_index=views.camera_index
    )
    ours, baseline = -fitted.score(X, y, camera=cam), -mean.score(X, y, camera=cam)
    # The mean pose is placed along the lines of sight by the same height prior, a strong
    # baseline; a 4-epoch model still beats it.
    assert ours < 0.95 * baseline, (ours, baseline)


def test_a_missing_keypoint_is_lifted_from_the_others(mouse):
    views = make_virtual_views(mouse[:800], n_views=4, random_state=0)
    lifter = LinearLifter(hidden_size=32, n_blocks=1, max_epochs=2, random_state=0)
    model = CameraLifter(lifter, keypoint_dropout=0.2, random_state=0)
    model.fit(views.X, views.y, camera=views.cameras, camera_index=views.camera_index)
    cam = _side_camera()
    X = _flat(cam.project(mouse[900:950]))
    X[:, 0:2] = np.nan  # the nose is hidden in every frame
    P = model.predict(X, camera=cam)
    assert np.isfinite(P).all()


def test_a_frame_with_one_keypoint_seen_is_nan_with_a_warning(fitted, mouse):
    cam = _side_camera()
    X = _flat(cam.project(mouse[:5]))
    X[2, 2:] = np.nan
    with pytest.warns(UserWarning, match="1 of 5 frames"):
        P = fitted.predict(X, camera=cam)
    assert np.isnan(P[2]).all() and np.isfinite(np.delete(P, 2, axis=0)).all()


def test_seeded_fits_repeat_and_clones_and_pickles_predict_the_same(fitted, mouse):
    cam = _side_camera()
    X = _flat(cam.project(mouse[2000:2100]))
    again = clone(fitted)
    views = make_virtual_views(mouse[:1200], n_views=6, random_state=0)
    again.fit(views.X, views.y, camera=views.cameras, camera_index=views.camera_index)
    np.testing.assert_array_equal(again.predict(X, camera=cam), fitted.predict(X, camera=cam))
    loaded = pickle.loads(pickle.dumps(fitted))
    np.testing.assert_array_equal(loaded.predict(X, camera=cam), fitted.predict(X, camera=cam))


def test_input_is_not_modified_and_pandas_output(fitted, mouse):
    cam = _side_camera()
    X = _flat(cam.project(mouse[:20]))
    X[3, :2] = np.nan
    before = X.copy()
    fitted.predict(X, camera=cam)
    np.testing.assert_array_equal(X, before)
    names = [f"{k}_{c}" for k in KEYPOINTS for c in "xy"]
    df = pd.DataFrame(X, columns=names, index=pd.RangeIndex(100, 120, name="frame"))
    model = clone(fitted).set_params(keypoints=None)
    views = make_virtual_views(mouse[:300], n_views=2, random_state=0)
    model.fit(pd.DataFrame(views.X, columns=names), views.y, camera=views.cameras,
              camera_index=views.camera_index)  # fmt: skip
    out = model.set_output(transform="pandas").predict(df, camera=cam)
    assert list(out.columns[:3]) == ["Nose_x", "Nose_y", "Nose_z"]
    assert out.index.equals(df.index)


def test_one_camera_model_and_a_pipeline(mouse):
    cam = _side_camera()
    X, y = _flat(cam.project(mouse[:600])), _flat(mouse[:600])
    lifter = LinearLifter(hidden_size=16, n_blocks=1, max_epochs=1, random_state=0)
    model = CameraLifter(lifter, camera=cam).fit(X, y)
    other = look_at([-300.0, 200.0, 60.0], [0.0, 0.0, 20.0])
    # The camera given at predict replaces the parameter.
    assert not np.allclose(model.predict(X), model.predict(X, camera=other))
    pipe = Pipeline([("copy", FunctionTransformer()), ("lift", CameraLifter(lifter))])
    pipe.fit(X, y, lift__camera=cam)
    np.testing.assert_allclose(pipe.predict(X, camera=cam), model.predict(X))


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda m, X, y: m.fit(X, y), "needs the camera of X"),
        (lambda m, X, y: m.fit(X, y, camera="cam"), "must be a sklift.cameras.Camera"),
        (lambda m, X, y: m.fit(X, y, camera=[_side_camera()] * 2), "camera_index"),
        (
            lambda m, X, y: m.fit(X, y, camera=[_side_camera()] * 2, camera_index=[0] * 3),
            "camera_index must be integers of shape",
        ),
        (
            lambda m, X, y: m.fit(X, y, camera=[_side_camera()], camera_index=np.ones(20, int)),
            r"camera_index must lie in \[0, 0\]",
        ),
        (lambda m, X, y: m.fit(X, y[:, :-3], camera=_side_camera()), "y must have 3 columns"),
        (lambda m, X, y: m.fit(X, None, camera=_side_camera()), "requires y"),
        (lambda m, X, y: m.fit(X[:, :-1], y, camera=_side_camera()), "2 columns"),
    ],
)
def test_clear_errors(call, match, mouse):
    cam = _side_camera()
    X, y = _flat(cam.project(mouse[:20])), _flat(mouse[:20])
    model = CameraLifter(LinearLifter(hidden_size=8, max_epochs=1))
    with pytest.raises((ValueError, TypeError), match=match):
        call(model, X, y)


# ------------------------------------------------------------------ return_std
def test_return_std_from_the_later_frames_of_each_camera(fitted, mouse):
    model = fitted
    assert model.n_calibration_frames_ == 6 * 240  # the last fifth of each camera's frames
    cam = _side_camera()
    pixels = cam.project(mouse[1200:1400]).reshape(200, -1)
    poses, std = model.predict(pixels, camera=cam, return_std=True)
    assert std.shape == poses.shape
    assert np.isfinite(std).all() and (std > 0).all()
    np.testing.assert_allclose(poses, model.predict(pixels, camera=cam))


def test_return_std_needs_a_held_out_stretch(mouse):
    views = make_virtual_views(mouse[:300], n_views=2, random_state=0)
    lifter = LinearLifter(hidden_size=8, n_blocks=1, max_epochs=1, num_threads=1)
    model = CameraLifter(lifter, keypoints=KEYPOINTS, calibration_fraction=0.0)
    model.fit(views.X, views.y, camera=views.cameras, camera_index=views.camera_index)
    cam = _side_camera()
    with pytest.raises(ValueError, match="calibration_fraction"):
        model.predict(cam.project(mouse[:10]).reshape(10, -1), camera=cam, return_std=True)


def test_y_columns_by_name_and_predict_in_their_order(mouse):
    views = make_virtual_views(mouse[:300], n_views=2, random_state=0)
    lifter = LinearLifter(hidden_size=8, n_blocks=1, max_epochs=1, num_threads=1, random_state=0)
    names = [f"{k}_{c}" for k in KEYPOINTS for c in "xyz"]
    y = pd.DataFrame(views.y, columns=names)
    shuffled = y[names[::-1]]
    kw = dict(camera=views.cameras, camera_index=views.camera_index)
    plain = CameraLifter(lifter, keypoints=KEYPOINTS, calibration_fraction=0.0).fit(
        views.X, y, **kw
    )
    model = CameraLifter(lifter, keypoints=KEYPOINTS, calibration_fraction=0.0).fit(
        views.X, shuffled, **kw
    )
    cam = _side_camera()
    X = cam.project(mouse[:20]).reshape(20, -1)
    got = model.predict(X, camera=cam)
    assert list(got.columns) == names[::-1]
    pd.testing.assert_frame_equal(got[names], plain.predict(X, camera=cam), rtol=1e-6)


def test_height_prior_keeps_every_pixel_and_moves_along_the_lines_of_sight(fitted, mouse):
    cam = _side_camera()
    X = _flat(cam.project(mouse[2500:2600]))
    with_prior = fitted.predict(X, camera=cam).reshape(100, -1, 3)
    without = clone(fitted).set_params(height_prior=False)
    without.__dict__.update({k: v for k, v in fitted.__dict__.items() if k.endswith("_")})
    plain = without.predict(X, camera=cam).reshape(100, -1, 3)
    # The same pixels: only the distance along each line of sight changed.
    np.testing.assert_allclose(cam.project(with_prior), cam.project(plain), atol=1e-6)
    assert not np.allclose(with_prior, plain)
    assert np.isfinite(fitted.distance_prior_) and fitted.distance_prior_ > 0


def test_distance_scale_recovers_a_known_shift_along_the_rays():
    from sklift.lifting._trust import distance_scale, height_profile, on_the_floor

    rng = np.random.default_rng(0)
    truth = rng.normal(size=(50, 6, 3)) * [20.0, 20.0, 0.3] + [0.0, 0.0, 5.0]  # flat, z ~ 5
    center = np.array([300.0, -200.0, 150.0])
    median, weight = height_profile(truth)
    far = center + 1.1 * (truth - center)  # 10 % too far along every line of sight
    assert_allclose = np.testing.assert_allclose
    assert_allclose(distance_scale(far, center, median, weight, 0.0), 1 / 1.1, rtol=5e-3)
    assert_allclose(
        on_the_floor(far, center, median, weight, 0.0), truth, atol=1.5
    )  # 0.2 % of 400 mm


def test_distance_scale_is_not_pulled_by_one_keypoint_off_its_typical_height():
    from sklift.lifting._trust import distance_scale, height_profile

    rng = np.random.default_rng(1)
    truth = rng.normal(size=(50, 6, 3)) * [20.0, 20.0, 0.3] + [0.0, 0.0, 5.0]
    center = np.array([300.0, -200.0, 150.0])
    median, weight = height_profile(truth)
    raised = truth.copy()
    raised[:, 0, 2] += 15.0  # one paw lifted 15 mm in every frame: the pose is where it was
    s = distance_scale(raised, center, median, weight, 0.0)
    np.testing.assert_allclose(s, 1.0, atol=0.005)  # 2 mm of the camera's 400 mm
    # The least-squares scale that the Huber steps start from is off by more than 1 %.
    a, b = raised[..., 2] - center[2], median - center[2]
    plain = (weight * a * b).sum(axis=1) / (weight * a * a).sum(axis=1)
    assert np.all(np.abs(plain - 1.0) > 0.01)
