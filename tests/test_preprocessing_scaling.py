import warnings

import numpy as np
import pandas as pd
import pytest
from numpy.testing import assert_allclose
from sklearn.base import clone
from sklearn.compose import TransformedTargetRegressor
from sklearn.linear_model import Ridge
from sklearn.preprocessing import StandardScaler

from sklift.preprocessing import PoseScaler, scale_poses


@pytest.fixture
def X():
    rng = np.random.default_rng(0)
    return rng.normal(loc=[10, -5, 40, 12, -4, 60], scale=[2, 3, 5, 1, 4, 8], size=(200, 6))


def test_pose_scaler_per_feature_matches_standard_scaler(X):
    scaler = PoseScaler().fit(X)
    assert_allclose(scaler.transform(X), StandardScaler().fit_transform(X))
    assert_allclose(scaler.transform(X).mean(axis=0), 0.0, atol=1e-12)
    assert_allclose(scaler.transform(X).std(axis=0), 1.0)


def test_pose_scaler_per_axis_shares_statistics_and_keeps_the_shape(X):
    scaler = PoseScaler(per="axis", n_dims=3).fit(X)
    assert_allclose(scaler.mean_[:3], scaler.mean_[3:])
    assert_allclose(scaler.mean_[:3], X.reshape(-1, 3).mean(axis=0))
    assert_allclose(scaler.scale_[:3], X.reshape(-1, 3).std(axis=0))
    Xt = scaler.transform(X)
    # One factor per axis: the difference between two keypoints scales the same in every frame.
    ratio = (Xt[:, 0] - Xt[:, 3]) / (X[:, 0] - X[:, 3])
    assert_allclose(ratio, 1 / scaler.scale_[0])
    with pytest.raises(ValueError, match="not a positive multiple of 4"):
        PoseScaler(per="axis", n_dims=4).fit(X)


@pytest.mark.parametrize("per", ["feature", "axis"])
@pytest.mark.parametrize("with_mean, with_std", [(True, True), (False, True), (True, False)])
def test_pose_scaler_inverse_round_trips(X, per, with_mean, with_std):
    scaler = PoseScaler(per=per, with_mean=with_mean, with_std=with_std).fit(X)
    assert_allclose(scaler.inverse_transform(scaler.transform(X)), X, atol=1e-9)
    if not with_mean:
        assert_allclose(scaler.mean_, 0.0)
    if not with_std:
        assert_allclose(scaler.scale_, 1.0)


def test_pose_scaler_is_nan_aware(X):
    Xn = X.copy()
    Xn[::3, 1] = np.nan
    Xn[5, 4] = np.nan
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        scaler = PoseScaler().fit(Xn)
        Xt = scaler.transform(Xn)
    assert_allclose(scaler.mean_[1], np.nanmean(Xn[:, 1]))
    assert_allclose(scaler.scale_[1], np.nanstd(Xn[:, 1]))
    assert np.array_equal(np.isnan(Xt), np.isnan(Xn))
    axis = PoseScaler(per="axis").fit(Xn)
    assert_allclose(axis.mean_[1], np.nanmean(Xn.reshape(-1, 3)[:, 1]))


def test_pose_scaler_constant_and_empty_columns_do_not_divide_by_zero():
    X = np.array([[1.0, np.nan, 3.0], [1.0, np.nan, 5.0]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        scaler = PoseScaler().fit(X)
        Xt = scaler.transform(X)
    assert_allclose(scaler.scale_, [1.0, 1.0, 1.0])
    assert_allclose(Xt[:, 0], 0.0)
    assert np.isnan(Xt[:, 1]).all()


def test_scale_poses_is_the_function_twin(X):
    assert_allclose(scale_poses(X, per="axis"), PoseScaler(per="axis").fit_transform(X))


def test_pose_scaler_feature_names_and_clone(X):
    df = pd.DataFrame(X, columns=[f"k{i // 3}_{'xyz'[i % 3]}" for i in range(6)])
    scaler = PoseScaler(per="axis").set_output(transform="pandas")
    out = scaler.fit_transform(df)
    assert list(out.columns) == list(df.columns)
    assert clone(scaler).get_params() == scaler.get_params()


@pytest.mark.parametrize("y_2d", [False, True])
def test_pose_scaler_as_target_transformer(X, y_2d):
    rng = np.random.default_rng(1)
    W = rng.normal(size=(6, 3))
    Y = X @ W + 100.0 + rng.normal(scale=0.1, size=(200, 3))
    y = Y if y_2d else Y[:, 0]
    model = TransformedTargetRegressor(
        regressor=Ridge(alpha=1e-6), transformer=PoseScaler(n_dims=1)
    )
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # check_inverse would warn if the inverse were off
        model.fit(X, y)
    pred = model.predict(X)
    assert pred.shape == y.shape
    scaler = model.transformer_
    err_mm = np.abs(pred - y).mean()
    err_z = np.abs(
        scaler.transform(np.reshape(pred, (200, -1))) - scaler.transform(np.reshape(y, (200, -1)))
    ).mean()
    assert err_mm < 0.2
    assert_allclose(err_z, np.mean(np.abs(pred - y).reshape(200, -1) / scaler.scale_), rtol=1e-9)
    # per="axis" with n_dims=1 on a depth-only target: one statistic for all keypoints.
    axis = TransformedTargetRegressor(
        regressor=Ridge(), transformer=PoseScaler(per="axis", n_dims=1)
    )
    axis.fit(X, y)
    assert np.unique(axis.transformer_.scale_).size == 1


def test_pose_scaler_keeps_rounding_noise_columns_unscaled(rng):
    # After egocentric alignment the nose's lateral coordinate is rounding noise around 0.
    X = rng.normal(scale=20.0, size=(500, 6))
    X[:, 1] = rng.normal(scale=1e-14, size=500)
    scaler = PoseScaler(n_dims=3).fit(X)
    assert scaler.scale_[1] == 1.0
    assert np.abs(scaler.transform(X)[:, 1]).max() < 1e-12


def test_one_corrupt_value_is_an_error_not_a_scale_of_one(rng):
    # A single 1e30 would make every other column's deviation negligible and its scale 1.
    from sklift.preprocessing import GapFiller, fill_gaps

    X = rng.normal(size=(50, 6)) * 10.0
    X[5, 0] = 1e30
    for run in (
        lambda: PoseScaler().fit(X),
        lambda: scale_poses(X),
        lambda: PoseScaler().fit(X[6:]).transform(X),
        lambda: GapFiller().fit(X).transform(X),
        lambda: fill_gaps(X),
    ):
        with pytest.raises(ValueError, match=r"1e\+30"):
            run()


def test_per_axis_scaling_refuses_columns_out_of_keypoint_order(rng):
    names = [f"{k}_{c}" for k in ("nose", "tail") for c in "xyz"]
    X = pd.DataFrame(rng.normal(size=(20, 6)), columns=names)
    shuffled = X[[names[i] for i in (3, 1, 5, 0, 4, 2)]]
    for run in (
        lambda: PoseScaler(per="axis").fit(shuffled),
        lambda: scale_poses(shuffled, per="axis"),
    ):
        with pytest.raises(ValueError, match="keypoint-major"):
            run()
    assert_allclose(PoseScaler(per="axis").fit_transform(X), scale_poses(X, per="axis"))


def test_a_text_cell_is_an_error_naming_the_column_and_row(rng):
    # pandas raised "could not convert string to float: 'n/a'" from deep inside, not saying where.
    X = pd.DataFrame(
        rng.normal(size=(20, 6)), columns=[f"k{i // 3}_{'xyz'[i % 3]}" for i in range(6)]
    )
    bad = X.astype(object)
    bad.iloc[5, 4] = "n/a"
    before = bad.copy()
    fitted = PoseScaler().fit(X)
    for run in (
        lambda: PoseScaler().fit(bad),
        lambda: PoseScaler().fit_transform(bad),
        lambda: fitted.transform(bad),
        lambda: fitted.inverse_transform(bad),
        lambda: scale_poses(bad),
    ):
        with pytest.raises(ValueError, match=r"column 'k1_y' holds 'n/a' at row 5, which is not a"):
            run()
    pd.testing.assert_frame_equal(bad, before)
    # Numbers written as text are numbers; an empty cell is a missing value.
    as_text = X.astype(str).astype(object)
    as_text.iloc[2, 0] = None
    expected = X.copy()
    expected.iloc[2, 0] = np.nan
    assert_allclose(PoseScaler().fit_transform(as_text), PoseScaler().fit_transform(expected))
