import numpy as np
import pandas as pd
import pytest
from numpy.testing import assert_allclose
from sklearn.base import clone

from sklift.preprocessing import (
    SCENARIOS,
    ViewRotator,
    ViewSelector,
    merge_view,
    rotate_view,
    rotation_matrix,
    split_view,
)
from sklift.utils import make_feature_names, to_flat, to_pose_array

KEYPOINTS = ["nose", "ear", "tailbase"]


@pytest.fixture
def poses():
    return np.random.default_rng(0).normal(scale=30.0, size=(20, 3, 3))


def _bones(P):
    return np.linalg.norm(P[:, :, None, :] - P[:, None, :, :], axis=-1)


@pytest.mark.parametrize("axis", ["x", "y", "z", [1.0, 2.0, -0.5]])
@pytest.mark.parametrize("angle", [45.0, -120.0, 90.0])
def test_rotation_matrix_is_a_proper_rotation_about_the_axis(axis, angle):
    R = rotation_matrix(angle, axis)
    assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert_allclose(np.linalg.det(R), 1.0)
    k = (
        {"x": [1, 0, 0], "y": [0, 1, 0], "z": [0, 0, 1]}.get(axis, axis)
        if isinstance(axis, str)
        else axis
    )
    k = np.asarray(k, float) / np.linalg.norm(k)
    assert_allclose(R @ k, k, atol=1e-12)  # the axis stays put
    assert_allclose(
        np.degrees(np.arccos((np.trace(R) - 1) / 2)),
        abs(angle) if abs(angle) <= 180 else 360 - abs(angle),
    )


def test_rotation_matrix_is_right_handed_and_takes_radians():
    assert_allclose(rotation_matrix(90, "x") @ [0, 1, 0], [0, 0, 1], atol=1e-12)
    assert_allclose(rotation_matrix(90, "y") @ [0, 0, 1], [1, 0, 0], atol=1e-12)
    assert_allclose(rotation_matrix(np.pi / 2, "z", degrees=False), rotation_matrix(90, "z"))
    assert_allclose(rotation_matrix(30, [0, 0, 5]), rotation_matrix(30, "z"))
    with pytest.raises(ValueError, match="axis must be"):
        rotation_matrix(10, "w")
    with pytest.raises(ValueError, match="non-zero 3-vector"):
        rotation_matrix(10, [0, 0, 0])
    with pytest.raises(ValueError, match="finite number"):
        rotation_matrix(np.nan)


def test_rotate_view_keeps_bone_lengths_and_shapes(poses):
    rotated = rotate_view(poses)
    assert rotated.shape == poses.shape
    assert_allclose(_bones(rotated), _bones(poses), atol=1e-9)
    assert_allclose(rotate_view(to_flat(poses)), to_flat(rotated))
    assert_allclose(rotated[..., 0], poses[..., 0])  # about x: x untouched
    s = np.sqrt(0.5)
    assert_allclose(rotated[..., 1], s * (poses[..., 1] - poses[..., 2]))
    assert_allclose(rotated[..., 2], s * (poses[..., 1] + poses[..., 2]))


def test_view_rotator_round_trips_and_names(poses):
    df = pd.DataFrame(to_flat(poses), columns=make_feature_names(KEYPOINTS))
    rot = ViewRotator(angle=30, axis="z").fit(df)
    Xt = rot.transform(df)
    assert_allclose(Xt, to_flat(rotate_view(poses, 30, "z")))
    assert_allclose(rot.inverse_transform(Xt), df.to_numpy(), atol=1e-9)
    out = clone(rot).set_output(transform="pandas").fit_transform(df)
    assert list(out.columns) == list(df.columns)
    assert rot.get_feature_names_out().tolist() == list(df.columns)
    arr_rot = ViewRotator().fit(to_flat(poses))
    assert arr_rot.get_feature_names_out()[:3].tolist() == ["kp0_x", "kp0_y", "kp0_z"]
    with pytest.raises(ValueError, match="not a positive multiple of 3"):
        ViewRotator().fit(np.zeros((3, 4)))


@pytest.mark.parametrize(
    "view, inputs, target",
    [("xy", [0, 1], 2), ("xz", [0, 2], 1), ("zy", [2, 1], 0), ("yz", [1, 2], 0), ("zx", [2, 0], 1)],
)
def test_split_view_picks_the_coordinates(poses, view, inputs, target):
    X2d, y = split_view(poses, view)
    assert isinstance(X2d, np.ndarray) and X2d.shape == (20, 6) and y.shape == (20, 3)
    assert_allclose(to_pose_array(X2d, 2), poses[..., inputs])
    assert_allclose(y, poses[..., target])
    named_X, named_y = split_view(poses, view, keypoints=KEYPOINTS)
    c = "xyz"
    assert list(named_X.columns[:2]) == [f"nose_{c[inputs[0]]}", f"nose_{c[inputs[1]]}"]
    assert list(named_y.columns) == [f"{k}_{c[target]}" for k in KEYPOINTS]
    assert_allclose(named_X.to_numpy(), X2d)


def test_split_view_rotated_scenario_is_rotation_then_side_view(poses):
    X2d, y = split_view(poses, "xz45")
    rotated = rotate_view(poses, 45.0, "x")
    assert_allclose(to_pose_array(X2d, 2), rotated[..., [0, 2]])
    assert_allclose(y, rotated[..., 1])


def test_split_view_dataframe_keeps_index_and_names(poses):
    df = pd.DataFrame(to_flat(poses), columns=make_feature_names(KEYPOINTS), index=range(100, 120))
    X2d, y = split_view(df, "xz45")
    assert list(X2d.index) == list(df.index) and list(y.index) == list(df.index)
    assert list(X2d.columns) == make_feature_names(KEYPOINTS, "xz").tolist()
    assert list(y.columns) == make_feature_names(KEYPOINTS, "y").tolist()


@pytest.mark.parametrize("view", [*SCENARIOS, "yx", "yz", "zx"])
def test_merge_view_inverts_split_view(poses, view):
    X2d, y = split_view(poses, view)
    assert_allclose(merge_view(X2d, y, view), to_flat(poses), atol=1e-9)
    X2d, y = split_view(poses, view, keypoints=KEYPOINTS)
    merged = merge_view(X2d, y, view)
    assert list(merged.columns) == make_feature_names(KEYPOINTS).tolist()
    assert_allclose(merged.to_numpy(), to_flat(poses), atol=1e-9)


def test_split_view_errors(poses):
    with pytest.raises(ValueError, match="view must be one of"):
        split_view(poses, "xx")
    with pytest.raises(ValueError, match="view must be one of"):
        split_view(poses, "xw")
    with pytest.raises(ValueError, match="view must be a string"):
        split_view(poses, 3)
    X2d, y = split_view(poses, "xy")
    with pytest.raises(ValueError, match="expects y of shape"):
        merge_view(X2d, y[:, :2], "xy")
    X2d, y = split_view(poses, "xy", keypoints=KEYPOINTS)
    with pytest.raises(ValueError, match=r"coords \['x', 'z'\]"):
        merge_view(X2d, y, "xz")  # names say x, y but the view is x, z


def test_scenarios_table_lists_the_four_paper_scenarios():
    assert list(SCENARIOS) == ["xy", "xz", "xz45", "zy"]
    assert all(isinstance(v, str) and "->" in v for v in SCENARIOS.values())


@pytest.mark.parametrize("view", [*SCENARIOS, "yz"])
def test_view_selector_matches_split_view(poses, view):
    df = pd.DataFrame(to_flat(poses), columns=make_feature_names(KEYPOINTS))
    sel = ViewSelector(view).set_output(transform="pandas")
    out = sel.fit_transform(df)
    X2d, _ = split_view(df, view)
    assert list(out.columns) == list(X2d.columns)
    assert_allclose(out.to_numpy(), X2d.to_numpy())
    arr = ViewSelector(view, keypoints=KEYPOINTS).fit(to_flat(poses))
    assert arr.get_feature_names_out().tolist() == list(X2d.columns)
    assert_allclose(arr.transform(to_flat(poses)), X2d.to_numpy())


def test_view_selector_names_after_a_rotator(poses):
    df = pd.DataFrame(to_flat(poses), columns=make_feature_names(KEYPOINTS))
    rot = ViewRotator(45).fit(df)
    sel = ViewSelector("xz").fit(
        pd.DataFrame(rot.transform(df), columns=rot.get_feature_names_out())
    )
    assert sel.get_feature_names_out().tolist() == [
        "nose_x",
        "nose_z",
        "ear_x",
        "ear_z",
        "tailbase_x",
        "tailbase_z",
    ]
    assert ViewSelector("xz").fit(to_flat(poses)).get_feature_names_out()[:2].tolist() == [
        "kp0_x",
        "kp0_z",
    ]
    with pytest.raises(ValueError, match="view must be one of"):
        ViewSelector("q").fit(to_flat(poses))


def test_shuffled_pose_columns_are_an_error_not_taken_by_position():
    import pandas as pd

    from sklift.preprocessing import ViewRotator, ViewSelector

    cols = ["nose_x", "nose_y", "nose_z", "tail_x", "tail_y", "tail_z"]
    df = pd.DataFrame(np.arange(30.0).reshape(5, 6), columns=cols)
    shuffled = df[["nose_z", "nose_x", "nose_y", "tail_y", "tail_x", "tail_z"]]
    for est in (ViewRotator(), ViewSelector()):
        with pytest.raises(ValueError, match="never taken by position"):
            est.fit(shuffled)
        est.fit(df)  # in order: fine


# Gaps found by mutation testing (benchmarks/results/mutation.md): each test kills mutants of
# sklift/preprocessing/_rotation.py that the tests above let survive.


def test_rotation_matrix_default_axis_is_x():
    assert_allclose(rotation_matrix(90), rotation_matrix(90, "x"))
    assert_allclose(rotation_matrix(90) @ [0, 1, 0], [0, 0, 1], atol=1e-12)


@pytest.mark.parametrize("angle", [True, "45", None, np.inf])
def test_rotation_matrix_rejects_an_angle_that_is_not_a_finite_number(angle):
    with pytest.raises(ValueError, match="angle must be a finite number"):
        rotation_matrix(angle)


@pytest.mark.parametrize(
    "axis", [[1.0, 0.0], [np.nan, 0.0, 1.0], [np.inf, 0.0, 0.0], [[1.0, 0.0, 0.0]]]
)
def test_rotation_matrix_rejects_an_axis_that_is_not_a_finite_3_vector(axis):
    # A NaN axis would otherwise give a matrix of NaN, a short one a traceback from scipy.
    with pytest.raises(ValueError, match="finite non-zero 3-vector"):
        rotation_matrix(10, axis)


def test_rotate_view_takes_radians(poses):
    assert_allclose(
        rotate_view(poses, np.pi / 2, "z", degrees=False), rotate_view(poses, 90.0, "z")
    )


def test_rotate_view_rejects_2d_poses_and_wrong_keypoints_by_name(poses):
    with pytest.raises(
        ValueError, match=r"rotate_view expects poses of shape \(n_frames, n_keypoints, 3\)"
    ):
        rotate_view(poses[..., :2])
    with pytest.raises(ValueError, match="keypoints has 2 name"):
        rotate_view(poses, keypoints=["nose", "ear"])


def test_view_rotator_transform_rejects_another_width_than_fit(poses):
    rot = ViewRotator().fit(to_flat(poses))
    with pytest.raises(ValueError, match="expecting 9 features"):
        rot.transform(np.zeros((2, 12)))
    assert rot.n_features_in_ == 9


def test_view_rotator_feature_names_out_are_the_given_names(poses):
    rot = ViewRotator().fit(to_flat(poses))
    names = make_feature_names(KEYPOINTS)
    assert rot.get_feature_names_out(names).tolist() == list(names)


def test_view_rotator_passes_missing_keypoints_through(poses):
    X = to_flat(poses)
    X[3, 3:6] = np.nan
    X_before = X.copy()
    rot = ViewRotator(angle=30, axis="z").fit(X)
    assert rot.__sklearn_tags__().input_tags.allow_nan
    Xt = rot.transform(X)
    np.testing.assert_array_equal(np.isnan(Xt), np.isnan(X))
    assert_allclose(rot.inverse_transform(Xt), X, atol=1e-9)
    np.testing.assert_array_equal(X, X_before)
