import numpy as np
import pandas as pd
import pytest
from numpy.testing import assert_array_equal

from sklift.utils import (
    check_groups,
    check_keypoint_indices,
    check_multiview,
    make_feature_names,
    multiview_to_frame,
    parse_feature_names,
    sequence_bounds,
    to_flat,
    to_pose_array,
)


@pytest.mark.parametrize("n_dims", [1, 2, 3])
def test_reshape_round_trip(n_dims, rng):
    poses = rng.normal(size=(7, 5, n_dims))
    flat = to_flat(poses)
    assert flat.shape == (7, 5 * n_dims)
    # keypoint-major: the first n_dims columns are keypoint 0
    assert_array_equal(flat[:, :n_dims], poses[:, 0])
    assert_array_equal(to_pose_array(flat, n_dims), poses)


def test_to_pose_array_is_a_view_unless_copy(rng):
    flat = rng.normal(size=(3, 6))
    assert np.shares_memory(to_pose_array(flat, 3), flat)
    assert not np.shares_memory(to_pose_array(flat, 3, copy=True), flat)


@pytest.mark.parametrize(
    "X, match",
    [
        (np.zeros((4, 7)), "7 column.*not a positive multiple of 3"),
        (np.zeros(6), "1 dimension.*reshape\\(1, -1\\)"),
        (np.zeros((2, 3, 4, 5)), "4 dimension"),
        (np.zeros((4, 5, 2)), "last axis has 2 coordinates, not 3"),
        (np.zeros((4, 0)), "0 column"),
    ],
)
def test_to_pose_array_rejects_ambiguous_shapes(X, match):
    with pytest.raises(ValueError, match=match):
        to_pose_array(X, 3)


@pytest.mark.parametrize("n_dims", [0, -1, 1.5, True])
def test_to_pose_array_rejects_bad_n_dims(n_dims):
    with pytest.raises(ValueError, match="n_dims must be a positive integer"):
        to_pose_array(np.zeros((2, 6)), n_dims)


def test_to_flat_rejects_flat_input():
    with pytest.raises(ValueError, match="n_frames, n_keypoints, n_dims"):
        to_flat(np.zeros((3, 6)))


def test_feature_names_round_trip():
    names = make_feature_names(["nose", "ear_left", "tail_base"], ["x", "y", "z"])
    assert names[:4].tolist() == ["nose_x", "nose_y", "nose_z", "ear_left_x"]
    assert parse_feature_names(names) == (["nose", "ear_left", "tail_base"], ["x", "y", "z"])
    assert parse_feature_names(["nose_z", "ear_z"], n_dims=1) == (["nose", "ear"], ["z"])


@pytest.mark.parametrize(
    "names, match",
    [
        (["nose", "ear"], "without '_'"),
        (["nose_x", "nose_y", "ear_y", "ear_x"], "keypoint-major"),
        (["nose_x", "nose_y", "ear_x"], "not a multiple"),
    ],
)
def test_parse_feature_names_rejects_malformed(names, match):
    with pytest.raises(ValueError, match=match):
        parse_feature_names(names)


def test_check_keypoint_indices():
    kps = ["nose", "ear_left", "tailbase"]
    assert check_keypoint_indices("tailbase", kps) == 2
    assert_array_equal(check_keypoint_indices(["ear_left", "nose"], kps), [1, 0])
    with pytest.raises(ValueError, match=r"Unknown keypoint\(s\) \['tail'\]; expected one of"):
        check_keypoint_indices("tail", kps)


def test_sequence_bounds_and_groups():
    starts, stops = sequence_bounds(["a", "a", "b", "b", "a"])
    assert_array_equal(starts, [0, 2, 4])
    assert_array_equal(stops, [2, 4, 5])
    assert_array_equal(sequence_bounds(None, 9)[1], [9])
    assert_array_equal(check_groups(None, 3), [0, 0, 0])
    with pytest.raises(ValueError, match=r"expected shape \(5,\), got \(4,\)"):
        check_groups(np.zeros(4), 5)
    with pytest.raises(ValueError, match="NaN"):
        check_groups(np.array([0.0, np.nan]), 2)


def test_multiview_round_trip(rng):
    values = rng.uniform(0, 100, size=(6, 2, 3, 3))
    df = multiview_to_frame(values, ["bottom", "side1"], ["nose", "ear", "tail"])
    assert df.columns.names == ["camera", "keypoint", "coord"]
    assert df[("side1", "ear", "likelihood")].tolist() == values[:, 1, 1, 2].tolist()
    out, cams, kps = check_multiview(df)
    assert cams == ["bottom", "side1"] and kps == ["nose", "ear", "tail"]
    assert_array_equal(out, values)
    # selection and reordering of cameras and keypoints
    sub, cams, kps = check_multiview(df, cameras=["side1"], keypoints=["tail", "nose"])
    assert_array_equal(sub[:, 0], values[:, 1][:, [2, 0]])


def test_check_multiview_does_not_modify_input(rng):
    values = rng.uniform(0, 100, size=(4, 2, 3, 3))
    values[0, 0, 0, :2] = np.nan
    before = values.copy()
    out, _, _ = check_multiview(values)
    assert_array_equal(values, before)
    assert out[0, 0, 0, 2] == 0.0  # a point without pixels has likelihood 0


@pytest.mark.parametrize(
    "bad, match",
    [
        (np.zeros((4, 2, 3)), r"got an array of shape \(4, 2, 3\)"),
        (np.zeros((4, 2, 3, 5)), r"shape \(4, 2, 3, 5\)"),
        (pd.DataFrame(np.zeros((2, 3))), "1 column level"),
    ],
)
def test_check_multiview_rejects_malformed(bad, match):
    with pytest.raises(ValueError, match=match):
        check_multiview(bad)


def test_check_multiview_unknown_camera_and_keypoint(rng):
    df = multiview_to_frame(rng.uniform(size=(3, 1, 2, 3)), ["bottom"], ["nose", "tail"])
    with pytest.raises(ValueError, match=r"Camera\(s\) \['side9'\] are not in the detections"):
        check_multiview(df, cameras=["side9"])
    with pytest.raises(ValueError, match=r"Keypoint\(s\) \['paw'\]"):
        check_multiview(df, keypoints=["paw"])
    with pytest.raises(ValueError, match="without 'likelihood'"):
        check_multiview(df.drop(columns="likelihood", level="coord"))
    with pytest.raises(ValueError, match="inf"):
        check_multiview(np.full((2, 1, 1, 3), np.inf))


def test_sequence_ids_from_a_frame_index():
    import pandas as pd

    from sklift.utils import sequence_ids

    frame = pd.DataFrame({"a": range(8)}, index=[0, 1, 2, 3, 10, 11, 12, 13])
    assert sequence_ids(frame).tolist() == [0, 0, 0, 0, 1, 1, 1, 1]
    # A thinned recording (every other frame) is still one sequence: the usual step is 2.
    thinned = pd.DataFrame({"a": range(6)}, index=[0, 2, 4, 6, 20, 22])
    assert sequence_ids(thinned).tolist() == [0, 0, 0, 0, 1, 1]
    # (sequence, frame): a new recording starts a sequence even where the frames continue.
    index = pd.MultiIndex.from_arrays([["a", "a", "b", "b"], [0, 1, 2, 3]])
    assert sequence_ids(pd.DataFrame({"v": range(4)}, index=index)).tolist() == [0, 0, 1, 1]
    # Going back in time always starts one; numpy input and non-integer indexes carry none.
    assert sequence_ids(pd.DataFrame({"a": range(3)}, index=[5, 6, 0])).tolist() == [0, 0, 1]
    assert sequence_ids(np.zeros((3, 1)), groups=[1, 1, 2]).tolist() == [1, 1, 2]
    named = pd.DataFrame({"a": range(3)}, index=["x", "y", "z"])
    assert sequence_ids(named).tolist() == [0, 0, 0]


@pytest.mark.parametrize("coord", ["prob", "score"])
def test_check_multiview_refuses_a_confidence_under_another_name(coord):
    cols = pd.MultiIndex.from_product([["bottom", "side1"], ["nose"], ["x", "y", coord]])
    df = pd.DataFrame(np.ones((3, 6)), columns=cols)
    with pytest.raises(ValueError, match=f"got coord '{coord}' where sklift expects 'likelihood'"):
        check_multiview(df, require_likelihood=False)


def test_check_numeric_cells_names_the_column_row_and_text():
    from sklift.utils._guards import check_numeric_cells

    df = pd.DataFrame(
        {"nose_x": [1.0, 2.0, 3.0], "nose_y": np.array([1.0, "n/a", "1,5"], dtype=object)},
        index=[10, 11, 12],
    )
    with pytest.raises(
        ValueError,
        match=r"^X: column 'nose_y' holds 'n/a' at row 1 \(index 11\), which is not a number "
        r"\(1 more row\(s\) of it hold text too\); expected numbers",
    ):
        check_numeric_cells(df)
    assert df["nose_y"].tolist() == [1.0, "n/a", "1,5"]  # the input is left as it was
    with pytest.raises(TypeError, match="column 'when' holds datetime64"):
        check_numeric_cells(pd.DataFrame({"when": pd.to_datetime(["2024-01-01"])}))


def test_check_numeric_cells_converts_numbers_and_passes_the_rest():
    from sklift.utils._guards import check_numeric_cells

    numeric = pd.DataFrame(np.ones((3, 2)), columns=["a_x", "a_y"])
    assert check_numeric_cells(numeric) is numeric  # nothing to convert: no copy
    array = np.ones((3, 2))
    assert check_numeric_cells(array) is array
    text = pd.DataFrame(
        {"a_x": np.array(["512.25", None, 3], dtype=object), "a_y": [1.0, 2.0, 3.0]}
    )
    text.attrs["path"] = "p.csv"
    out = check_numeric_cells(text)
    assert out.dtypes.tolist() == [np.float64, np.float64]
    assert_array_equal(out["a_x"], [512.25, np.nan, 3.0])
    assert out.attrs == {"path": "p.csv"}
    assert text["a_x"].dtype == object  # a new frame: the input keeps its text


def test_make_lifting_data_names_a_text_cell():
    from sklift.lifting import make_lifting_data

    rng = np.random.default_rng(0)
    cols = make_feature_names(["Nose", "Ear", "Tail_0"])
    poses = pd.DataFrame(rng.normal(scale=20.0, size=(12, 9)), columns=cols).astype(object)
    poses.iloc[5, 0] = "n/a"
    with pytest.raises(
        ValueError, match=r"make_lifting_data: poses: column 'Nose_x' holds 'n/a' at row 5"
    ):
        make_lifting_data(poses)
    poses.iloc[5, 0] = "1.5"  # a number as text is a number
    X, _ = make_lifting_data(poses)
    assert np.isfinite(X.to_numpy()).all()


def test_check_coordinate_bound_names_the_row_label():
    from sklift.utils import check_coordinate_bound

    values = np.zeros((3, 2))
    values[2, 1] = 1e30
    with pytest.raises(ValueError, match=r"row 2 \(index 'c'\), column 1 \(b_x\): 1e\+30"):
        check_coordinate_bound(values, columns=["a_x", "b_x"], index=["a", "b", "c"])
    with pytest.raises(ValueError, match=r"first at row 2, column 1: 1e\+30"):
        check_coordinate_bound(values, index=[0, 1, 2])  # the label is the position


@pytest.mark.parametrize("name", ["align_egocentric", "fill_gaps", "rotate_view"])
def test_pose_functions_name_a_text_cell(name):
    """Every function that reads poses through the shared reader names the text cell."""
    import sklift.preprocessing as pp

    rng = np.random.default_rng(0)
    cols = make_feature_names(["Nose", "Ear", "Tail_0"])
    poses = pd.DataFrame(rng.normal(scale=20.0, size=(12, 9)), columns=cols).astype(object)
    poses.iloc[4, 3] = "nan?"
    kwargs = {"align_egocentric": {"nose": "Nose", "tail": "Tail_0"}, "rotate_view": {"angle": 0.3}}
    with pytest.raises(ValueError, match=r"column 'Ear_x' holds 'nan\?' at row 4"):
        getattr(pp, name)(poses, **kwargs.get(name, {}))


@pytest.mark.parametrize(
    "make",
    [
        lambda pp: pp.GapFiller(),
        lambda pp: pp.EgocentricAligner(nose="Nose", tail="Tail_0"),
        lambda pp: pp.ViewSelector("xy"),
        lambda pp: pp.ViewRotator(),
        lambda pp: pp.PoseScaler(),
    ],
    ids=["GapFiller", "EgocentricAligner", "ViewSelector", "ViewRotator", "PoseScaler"],
)
def test_pose_transformers_name_a_text_cell(make):
    import sklift.preprocessing as pp

    rng = np.random.default_rng(0)
    cols = make_feature_names(["Nose", "Ear", "Tail_0"])
    poses = pd.DataFrame(rng.normal(scale=20.0, size=(12, 9)), columns=cols).astype(object)
    poses.iloc[4, 3] = "nan?"
    est = make(pp)
    with pytest.raises(ValueError, match=rf"{type(est).__name__}: X: column 'Ear_x' holds"):
        est.fit(poses)
    est.fit(poses.drop(index=4).astype(float))
    with pytest.raises(ValueError, match=r"column 'Ear_x' holds 'nan\?' at row 4"):
        est.transform(poses)


@pytest.mark.parametrize("how", ["class", "function"])
def test_confidence_filter_names_a_text_cell_instead_of_dropping_it(how):
    """A text cell in a detection table was silently turned into a missing point."""
    from sklift.datasets import simulate_session
    from sklift.preprocessing import ConfidenceFilter, filter_by_confidence

    det = simulate_session(n_frames=20, random_state=0).detections.astype(object)
    det.iloc[3, 0] = "n/a"
    with pytest.raises(ValueError, match=r"column \('bottom', '\w+', 'x'\) holds 'n/a' at row 3"):
        if how == "class":
            ConfidenceFilter().fit_transform(det)
        else:
            filter_by_confidence(det)
