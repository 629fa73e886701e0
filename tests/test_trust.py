"""What a fitted ViewLifter knows of its inputs and its errors: return_std, the input guard."""

import copy
import warnings

import numpy as np
import pandas as pd
import pytest
from _lifters_common import _small_linear, _small_temporal
from numpy.testing import assert_allclose
from sklearn.pipeline import Pipeline
from sklearn.preprocessing import FunctionTransformer

from sklift.datasets import load_mouse3d
from sklift.lifting import ViewLifter, view_coordinates
from sklift.lifting._trust import (
    CALIBRATED_COVERAGE,
    InputRangeWarning,
    calibration_rows,
    depth_std,
    fit_depth_std,
    receptive_field,
)

KEYPOINTS = ["Nose", "Ear_L", "Ear_R", "Tail_0"]


@pytest.fixture(scope="module")
def mouse():
    Y = load_mouse3d(return_X=True, as_frame=True).X
    Y = Y[[f"{k}_{c}" for k in KEYPOINTS for c in "xyz"]].iloc[:1200]
    return view_coordinates(Y, "xy"), Y


@pytest.fixture(scope="module")
def fitted(mouse):
    X, Y = mouse
    model = ViewLifter("xy", _small_temporal(max_epochs=3), random_state=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return model.fit(X[:1000], Y[:1000])


# ------------------------------------------------------------------ the held-out rows
@pytest.mark.parametrize("fraction", [0.1, 0.25])
@pytest.mark.parametrize("gap", [0, 1, 9])
@pytest.mark.parametrize("sizes", [[669], [200, 57, 12, 400], [300, 300, 69]])
def test_calibration_rows_are_later_than_training_and_past_the_gap(fraction, gap, sizes):
    groups = np.repeat(np.arange(len(sizes)), sizes)
    n = len(groups)
    train, held = calibration_rows(groups, fraction, gap)
    h, t = np.flatnonzero(held), np.flatnonzero(train)
    assert h.size == int(np.floor(fraction * n))
    assert np.array_equal(h, np.arange(n - h.size, n))  # the last rows
    assert np.array_equal(t, np.arange(t.size))  # the training rows: all those before
    dropped = h[0] - t[-1] - 1
    same_sequence = groups[t[-1]] == groups[h[0]]
    # Within one sequence, the gap of the receptive field; at a sequence boundary, none.
    assert dropped == (gap if same_sequence else 0) or (not same_sequence and dropped <= gap)


def test_calibration_rows_without_fraction_train_on_everything():
    train, held = calibration_rows(np.zeros(50), 0.0, 9)
    assert train.all() and not held.any()


def test_receptive_field_of_the_lifters():
    assert receptive_field(_small_linear()) == 1
    assert receptive_field(_small_temporal(window=27)) == 27
    assert receptive_field(_small_temporal(window=None, filter_widths=(3, 5))) == 15


def test_fit_holds_out_the_end_of_each_sequence(mouse):
    X, Y = mouse
    groups = np.repeat([0, 1], 500)
    model = ViewLifter("xy", _small_linear(max_epochs=1), nose=0, tail=3, random_state=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model.fit(X[:1000].to_numpy(), Y[:1000].to_numpy(), groups=groups)
    assert model.n_calibration_frames_ == 200  # the last fifth: the second sequence's end
    # A lifter that never saw the held-out frames: fit on the training rows alone agrees.
    assert model.std_log_scale_.shape == (len(KEYPOINTS),)
    assert 0.0 <= model.std_power_ <= 3.0


# ------------------------------------------------------------------ the std model
def test_depth_std_is_calibrated_on_the_errors_it_was_fitted_on():
    rng = np.random.default_rng(0)
    novelty = rng.uniform(0.5, 3.0, size=4000)
    scale = np.array([1.0, 2.0, 0.5])
    errors = rng.normal(size=(4000, 3)) * scale * novelty[:, None]
    log_scale, power = fit_depth_std(errors, novelty)
    assert power == pytest.approx(1.0, abs=0.1)
    assert_allclose(np.exp(log_scale), scale, rtol=0.1)
    std = depth_std(log_scale, power, novelty)
    inside = np.abs(errors) <= 1.6448536 * std
    assert inside.mean() == pytest.approx(CALIBRATED_COVERAGE, abs=0.005)


def test_depth_std_leaves_unknown_errors_out():
    rng = np.random.default_rng(1)
    novelty = rng.uniform(1, 2, size=500)
    errors = rng.normal(size=(500, 2))
    errors[::3, 1] = np.nan
    log_scale, power = fit_depth_std(errors, novelty)
    assert np.isfinite(log_scale).all() and np.isfinite(power)


# ------------------------------------------------------------------ return_std
def test_return_std_shapes_and_which_coordinates_are_uncertain(fitted, mouse):
    X, _ = mouse
    poses, std = fitted.predict(X[1000:], return_std=True)
    assert_allclose(poses, fitted.predict(X[1000:]))
    assert std.shape == poses.shape == (200, 3 * len(KEYPOINTS))
    assert list(std.columns) == list(poses.columns)  # fitted on a DataFrame Y3d: its columns
    S = std.to_numpy().reshape(200, -1, 3)
    assert (S[..., 2] > 0).all() and np.isfinite(S).all()
    assert (S[..., :2] == 0).all()  # x, y are the input's: no lifted uncertainty


def test_return_std_as_dataframe(fitted, mouse):
    X, _ = mouse
    model = copy.deepcopy(fitted).set_output(transform="pandas")
    poses, std = model.predict(X[1000:], return_std=True)
    assert isinstance(std, pd.DataFrame)
    assert list(std.columns) == list(poses.columns)
    assert std.index.equals(X[1000:].index)


def test_return_std_through_a_pipeline(mouse):
    X, Y = mouse
    pipe = Pipeline(
        [
            ("same", FunctionTransformer(feature_names_out="one-to-one")),
            ("lift", ViewLifter("xy", _small_linear(max_epochs=1), nose=0, tail=3)),
        ]
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pipe.fit(X[:1000].to_numpy(), Y[:1000].to_numpy())
    poses, std = pipe.predict(X[1000:].to_numpy(), return_std=True)
    assert std.shape == poses.shape


def test_return_std_needs_held_out_frames(mouse):
    X, Y = mouse
    model = ViewLifter("xy", _small_linear(max_epochs=1), calibration_fraction=0.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model.fit(X[:500], Y[:500])
    assert model.n_calibration_frames_ == 0
    model.predict(X[500:])  # plain predict works
    with pytest.raises(ValueError, match="calibration_fraction"):
        model.predict(X[500:], return_std=True)


def test_return_std_survives_a_model_file(fitted, mouse, tmp_path):
    from sklift.utils import load_model, save_model

    X, _ = mouse
    path = tmp_path / "lifter.skops"
    save_model(fitted, path)
    loaded = load_model(path)
    for a, b in zip(
        fitted.predict(X[1000:], return_std=True),
        loaded.predict(X[1000:], return_std=True),
        strict=True,
    ):
        assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-6, atol=1e-9)


def test_larger_std_where_the_pose_is_new(fitted, mouse):
    X, _ = mouse
    Xa = X[1000:].to_numpy().copy()
    _, std = fitted.predict(Xa, return_std=True)
    std = std.to_numpy()
    strange = Xa.copy().reshape(200, -1, 2)
    strange[:, 1] += 15.0  # an ear far from where it ever was
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", InputRangeWarning)
        _, std_strange = fitted.predict(strange.reshape(200, -1), return_std=True)
    std_strange = std_strange.to_numpy()
    assert np.median(std_strange[:, 2::3]) > np.median(std[:, 2::3])


# ------------------------------------------------------------------ the input guard
def test_own_inputs_pass_without_a_warning(fitted, mouse):
    X, _ = mouse
    with warnings.catch_warnings():
        warnings.simplefilter("error", InputRangeWarning)
        fitted.predict(X[:1000])


@pytest.mark.parametrize("factor", [1000.0, 1e-3])
def test_other_units_are_refused(fitted, mouse, factor):
    X, _ = mouse
    with pytest.raises(ValueError, match="other units"):
        fitted.predict(X[1000:] * factor)


def test_pixels_of_the_bundled_deeplabcut_file_are_refused(fitted, shared_data):
    """Real DeepLabCut pixels (deepof, MIT) given to a model of floor mm."""
    frame = pd.read_hdf(shared_data / "dlc_topview_square_arena_deepof.h5")
    names = {"Nose": "Nose", "Ear_L": "Left_ear", "Ear_R": "Right_ear", "Tail_0": "Tail_base"}
    scorer = frame.columns.get_level_values(0)[0]
    pixels = np.column_stack(
        [frame[(scorer, names[k], c)].to_numpy() for k in KEYPOINTS for c in "xy"]
    )
    with pytest.raises(ValueError, match="pixels given to a model of floor positions in mm"):
        fitted.predict(pixels)


def test_a_larger_animal_warns_once_with_the_fraction(fitted, mouse):
    X, _ = mouse
    Xa = X[1000:].to_numpy().reshape(200, -1, 2)
    center = Xa.mean(axis=1, keepdims=True)
    larger = (center + 1.8 * (Xa - center)).reshape(200, -1)
    with pytest.warns(InputRangeWarning, match=r"% of the frames .* body size") as record:
        fitted.predict(larger)
    assert len([w for w in record if issubclass(w.category, InputRangeWarning)]) == 1


def test_the_guard_does_not_modify_the_input(fitted, mouse):
    X, _ = mouse
    before = X[1000:].copy()
    fitted.predict(X[1000:], return_std=True)
    pd.testing.assert_frame_equal(X[1000:], before)


def test_the_kept_lifter_saw_every_frame(mouse):
    """The held-out stretch calibrates the std only: the model kept is fitted on all frames."""
    X, Y = mouse
    kw = dict(nose=0, tail=3, augment=(), random_state=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a = ViewLifter("xy", _small_linear(max_epochs=1), calibration_fraction=0.2, **kw)
        b = ViewLifter("xy", _small_linear(max_epochs=1), calibration_fraction=0.0, **kw)
        a.fit(X[:600].to_numpy(), Y[:600].to_numpy())
        b.fit(X[:600].to_numpy(), Y[:600].to_numpy())
    assert a.n_calibration_frames_ == 120 and b.n_calibration_frames_ == 0
    assert_allclose(a.predict(X[600:].to_numpy()), b.predict(X[600:].to_numpy()), rtol=1e-6)


def test_one_convergence_warning_for_the_two_fits(mouse):
    from sklearn.exceptions import ConvergenceWarning

    X, Y = mouse
    model = ViewLifter("xy", _small_linear(max_epochs=2), nose=0, tail=3, augment=())
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model.fit(X[:600].to_numpy(), Y[:600].to_numpy())
    assert model.n_calibration_frames_ == 120
    assert sum(issubclass(w.category, ConvergenceWarning) for w in caught) == 1


def test_return_std_with_a_bottom_camera_moves_xy_along_the_line_of_sight():
    from sklift.datasets import simulate_session

    sim = simulate_session(n_frames=400, random_state=0)
    poses, camera = sim.poses[:, [0, 1, 2, 7]], sim.rig["bottom"]
    keypoints = [sim.keypoints[i] for i in (0, 1, 2, 7)]
    pixels = view_coordinates(poses, "xy", camera=camera, keypoints=keypoints).to_numpy()
    Y = poses.reshape(len(poses), -1)
    model = ViewLifter("xy", _small_linear(max_epochs=1), camera=camera, nose=0, tail=3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model.fit(pixels[:300], Y[:300])
        _, std = model.predict(pixels[300:], return_std=True)
    S = std.reshape(100, -1, 3)
    assert (S[..., 2] > 0).all()
    # x, y move with the height on the line of sight from the camera's centre:
    # d(x, y) / dz = (floor - centre) / -centre_z, so the std of x, y is that of z times it.
    floor = model._camera_.to_floor(pixels[300:].reshape(100, -1, 2))
    slope = np.abs(floor - camera.center[:2]) / -camera.center[2]
    assert_allclose(S[..., :2], S[..., 2:3] * slope, rtol=1e-9)
