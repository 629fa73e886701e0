"""The forward protocol: train on the earlier frames, test on a later stretch (ForwardSplit)."""

import numpy as np
import pandas as pd
import pytest
import sklearn
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose, assert_array_equal
from sklearn.linear_model import Ridge
from sklearn.model_selection import TimeSeriesSplit, cross_validate
from sklearn.utils.metadata_routing import get_routing_for_object

from sklift.cli import main
from sklift.datasets import load_mouse3d
from sklift.io import write_dlc
from sklift.model_selection import PRESETS, ForwardSplit, evaluate_scenarios

KEYPOINTS = ["Nose", "Ear_L", "Ear_R", "Tail_0"]
WINDOW = PRESETS["small"]["temporal"]["window"]  # the small preset's receptive field: 9


def _check_forward(splits, lengths, n_splits, stretch, gap):
    """Every property a user of the forward splits relies on, sequence by sequence."""
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    assert len(splits) == n_splits
    previous_train = np.zeros(0, dtype=int)
    previous_test_end = np.zeros(len(lengths), dtype=int) - 1
    for train, test in splits:
        for rows in (train, test):
            assert rows.dtype.kind == "i"
            assert np.all(np.diff(rows) > 0)  # sorted, no repeats
        assert np.intersect1d(train, test).size == 0
        # Training sets expand: each holds the previous one.
        assert np.isin(previous_train, train).all() and len(train) > len(previous_train)
        previous_train = train
        for s, (a, length) in enumerate(zip(starts, lengths, strict=True)):
            tr = train[(train >= a) & (train < a + length)] - a
            te = test[(test >= a) & (test < a + length)] - a
            size = stretch(length)
            # One contiguous test stretch of the asked size, after the previous split's.
            assert len(te) == size and te[-1] - te[0] == size - 1
            assert te[0] > previous_test_end[s]
            previous_test_end[s] = te[-1]
            # No test frame before a training frame, none within the gap after one; every
            # earlier frame but the gap is trained on.
            assert len(tr) >= 1 and te[0] - tr[-1] > gap
            assert_array_equal(tr, np.arange(te[0] - gap))
    # The last split tests on the end of every sequence.
    assert_array_equal(previous_test_end, np.asarray(lengths) - 1)


@settings(max_examples=150, deadline=None)
@given(
    lengths=st.lists(st.integers(1, 120), min_size=1, max_size=4),
    n_splits=st.integers(2, 6),
    test_size=st.one_of(st.floats(0.01, 0.49), st.integers(1, 20)),
    gap=st.integers(0, 30),
)
def test_forward_split_never_tests_before_or_near_a_training_frame(
    lengths, n_splits, test_size, gap
):
    lengths = np.array(lengths)
    groups = np.repeat(np.arange(len(lengths)), lengths)
    X = np.zeros((groups.size, 2))
    cv = ForwardSplit(n_splits, test_size=test_size, gap=gap)
    if isinstance(test_size, float) and n_splits * test_size >= 1:
        with pytest.raises(ValueError, match="n_splits \\* test_size must be below 1"):
            list(cv.split(X, groups=groups))
        return
    if isinstance(test_size, float):
        stretch = lambda n: int(np.floor(test_size * n + 1e-9))  # noqa: E731
    else:
        stretch = lambda n: test_size  # noqa: E731
    fits = [stretch(n) >= 1 and n - n_splits * stretch(n) - gap >= 1 for n in lengths]
    if not all(fits):
        with pytest.raises(ValueError, match=f"needs at least {cv.min_frames()} frames"):
            list(cv.split(X, groups=groups))
        return
    _check_forward(list(cv.split(X, groups=groups)), lengths, n_splits, stretch, gap)


@settings(max_examples=60, deadline=None)
@given(
    n_splits=st.integers(2, 5),
    test_size=st.one_of(st.floats(0.01, 0.3), st.integers(1, 10)),
    gap=st.integers(0, 40),
)
def test_forward_split_min_frames_is_enough_from_there_on(n_splits, test_size, gap):
    cv = ForwardSplit(n_splits, test_size=test_size, gap=gap)
    if isinstance(test_size, float) and n_splits * test_size >= 1:
        return
    need = cv.min_frames()
    for n in range(need, need + 30):
        assert len(list(cv.split(np.zeros((n, 1))))) == n_splits
    if isinstance(test_size, int):
        with pytest.raises(ValueError, match=f"needs at least {need} frames.*got {need - 1}"):
            list(cv.split(np.zeros((need - 1, 1))))


@pytest.mark.parametrize(("n", "test_size", "gap"), [(100, 10, 0), (57, 7, 5), (300, 20, 135)])
def test_forward_split_is_time_series_split_on_one_sequence(n, test_size, gap):
    ours = ForwardSplit(4, test_size=test_size, gap=gap).split(np.zeros((n, 3)))
    theirs = TimeSeriesSplit(4, test_size=test_size, gap=gap).split(np.zeros((n, 3)))
    for (a_train, a_test), (b_train, b_test) in zip(ours, theirs, strict=True):
        assert_array_equal(a_train, b_train)
        assert_array_equal(a_test, b_test)


def test_forward_split_fraction_and_defaults():
    cv = ForwardSplit()
    assert (cv.n_splits, cv.test_size, cv.gap) == (3, 0.2, 0)
    assert cv.get_n_splits() == 3
    assert repr(ForwardSplit(gap=9)) == "ForwardSplit(gap=9, n_splits=3, test_size=0.2)"
    splits = list(ForwardSplit(gap=9).split(np.zeros((100, 2))))
    assert [len(test) for _, test in splits] == [20, 20, 20]
    assert [test[0] for _, test in splits] == [40, 60, 80]
    assert [len(train) for train, _ in splits] == [31, 51, 71]


def test_forward_split_each_sequence_in_time():
    groups = np.repeat([3, 1], [50, 100])
    splits = list(ForwardSplit(2, test_size=0.2, gap=5).split(np.zeros((150, 1)), groups=groups))
    train, test = splits[-1]
    # The later fifth of each sequence; everything before it but the gap trains.
    assert_array_equal(test, np.r_[40:50, 130:150])
    assert_array_equal(train, np.r_[0:35, 50:125])
    # A frame index that jumps starts a sequence, as for the other splitters.
    X = pd.DataFrame({"a": np.zeros(150)}, index=np.r_[0:50, 1000:1100])
    for (a, b), (c, d) in zip(splits, ForwardSplit(2, gap=5).split(X), strict=True):
        assert_array_equal(a, c)
        assert_array_equal(b, d)


@pytest.mark.parametrize(
    ("params", "n", "match"),
    [
        ({"gap": 9}, 20, "needs at least 22 frames in each sequence .*got 20 frame"),
        ({"test_size": 10, "gap": 9}, 39, "needs at least 40 frames.*got 39"),
        ({"n_splits": 5}, 100, "n_splits \\* test_size must be below 1"),
        ({"n_splits": 1}, 100, "n_splits must be an integer >= 2, got 1"),
        ({"test_size": 0.0}, 100, "fraction of the frames in \\(0, 1\\), got 0.0"),
        ({"test_size": 0}, 100, "number of frames >= 1, got 0"),
        ({"test_size": "20%"}, 100, "test_size must be a float in \\(0, 1\\) or an int"),
        ({"gap": -1}, 100, "gap must be an integer >= 0, got -1"),
    ],
)
def test_forward_split_errors(params, n, match):
    with pytest.raises(ValueError, match=match):
        list(ForwardSplit(**params).split(np.zeros((n, 1))))


def test_forward_split_error_names_the_short_sequence():
    groups = np.repeat([0, 1], [90, 10])
    with pytest.raises(ValueError, match="2 sequences, the shortest of 10 frame.*rows 90 to 99"):
        list(ForwardSplit(gap=9).split(np.zeros((100, 1)), groups=groups))


def test_forward_split_works_as_cv_in_scikit_learn():
    cv = ForwardSplit(2, test_size=10, gap=3)
    groups = np.repeat([0, 1], 30)
    assert get_routing_for_object(cv).split.requests == {"groups": True}
    X = np.random.default_rng(0).normal(size=(60, 3))
    with sklearn.config_context(enable_metadata_routing=True):
        out = cross_validate(
            Ridge(), X, X[:, 0], cv=cv, params={"groups": groups}, return_indices=True
        )
    expected = [test for _, test in cv.split(X, groups=groups)]
    for got, want in zip(out["indices"]["test"], expected, strict=True):
        assert_array_equal(got, want)


# ---------------------------------------------------------------- evaluate_scenarios, CLI
@pytest.fixture(scope="module")
def mouse():
    data = load_mouse3d()
    return data.poses[:240], data.keypoints


@pytest.fixture(scope="module")
def forward(mouse):
    poses, keypoints = mouse
    return evaluate_scenarios(
        poses,
        keypoints,
        scenarios=("xy",),
        preset="small",
        select=KEYPOINTS,
        protocol="forward",
        lifter_params={"max_epochs": 2, "num_threads": 1},
        verbose=0,
    )


def test_evaluate_scenarios_forward_trains_on_the_past(forward):
    splits = forward.splits
    assert set(splits["protocol"]) == {"forward"}
    assert forward.protocol["protocol"] == "forward"
    # The small preset's 2 repeats; the gap is the receptive field; 20 % test stretches.
    assert len(splits) == 2 * 2 and splits["split"].tolist() == [0, 1, 0, 1]
    assert splits["gap"].unique().tolist() == [WINDOW]
    assert (splits["n_test"] == 48).all()
    assert splits["n_train"].tolist() == [240 - 2 * 48 - WINDOW, 240 - 48 - WINDOW] * 2
    assert np.isfinite(splits[["test_error", "test_error_z", "train_loss_z"]]).all(axis=None)


def test_evaluate_scenarios_forward_reports_the_mean_pose_baseline(forward, mouse):
    poses, keypoints = mouse
    idx = [keypoints.index(k) for k in KEYPOINTS]
    z = poses[:, idx, 2]
    cv = ForwardSplit(2, test_size=0.2, gap=WINDOW)
    # Every test frame lifted to the training frames' mean height (the bottom view).
    expected = [np.abs(z[test] - z[train].mean(axis=0)).mean() for train, test in cv.split(z)]
    for model in ("linear", "temporal"):
        got = forward.splits.loc[forward.splits["model"] == model, "test_error_mean_pose"]
        assert_allclose(got, expected, rtol=1e-6)
    assert "Linear mean-pose test (mm)" in forward.to_markdown()
    assert "mean-pose" not in forward.to_markdown(baseline=False)
    assert "Mean-pose baseline (test, mm): (x,y)->z" in repr(forward)


def test_evaluate_scenarios_forward_says_how_many_frames_it_needs(mouse):
    poses, keypoints = mouse
    kwargs = dict(scenarios="xy", preset="small", select=KEYPOINTS, verbose=0)
    with pytest.raises(ValueError, match="protocol='forward' needs at least 22 frames.*have 20"):
        evaluate_scenarios(poses[:20], keypoints, protocol="forward", n_splits=3, **kwargs)
    with pytest.raises(ValueError, match="protocol='paper' needs at least 10 frames.*have 5"):
        evaluate_scenarios(poses[:5], keypoints, protocol="paper", **kwargs)
    with pytest.raises(ValueError, match="n_splits must be an integer >= 2"):
        evaluate_scenarios(poses, keypoints, protocol="forward", n_splits=1, **kwargs)
    with pytest.raises(ValueError, match="'paper', 'blocked' or 'forward'"):
        evaluate_scenarios(poses, keypoints, protocol="all", **kwargs)


TINY = ["--preset", "small", "--epochs", "2", "--threads", "1", "--random-state", "0"]


@pytest.fixture(scope="module")
def pose_file(tmp_path_factory, mouse):
    """A 3D file of 200 frames of the real mouse and one of a single frame."""
    poses, keypoints = mouse
    root = tmp_path_factory.mktemp("forward")
    columns = pd.MultiIndex.from_product([keypoints, ["x", "y", "z"]])
    for name, n in (("poses3d.h5", 200), ("one.h5", 1)):
        write_dlc(pd.DataFrame(poses[:n].reshape(n, -1), columns=columns), root / name)
    return root


def _error_line(capsys):
    err = capsys.readouterr().err.strip().splitlines()
    assert err and err[-1].startswith("sklift evaluate: error: "), err
    return err[-1]


def test_cli_evaluate_forward_protocol(pose_file, tmp_path, capsys):
    out = tmp_path / "forward.csv"
    args = ["evaluate", str(pose_file / "poses3d.h5"), "--scenarios", "xy", "--keypoints"]
    args += [",".join(KEYPOINTS), "--protocol", "forward", *TINY, "--out", str(out)]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "Forward protocol" in text and "Paper protocol" not in text
    assert "Temporal mean-pose test (mm)" in text and "Mean-pose baseline (test): xy" in text
    splits = pd.read_csv(out)
    assert set(splits["protocol"]) == {"forward"} and (splits["gap"] == WINDOW).all()


def test_cli_evaluate_epochs_error_names_the_option(pose_file, capsys):
    args = ["evaluate", str(pose_file / "poses3d.h5"), "--scenarios", "xy", "--epochs", "0"]
    assert main(args) == 1
    line = _error_line(capsys)
    assert "--epochs must be at least 1, got 0" in line and "max_epochs" not in line


@pytest.mark.parametrize(
    ("protocol", "needed"), [("both", 10), ("forward", 16), ("all", 10), ("blocked", 23)]
)
def test_cli_evaluate_too_few_frames_says_how_many(pose_file, capsys, protocol, needed):
    one = pose_file / "one.h5"
    assert main(["evaluate", str(one), "--protocol", protocol, *TINY]) == 1
    line = _error_line(capsys)
    assert f"{str(one)!r} has 1 frame(s)" in line
    assert f"needs at least {needed} frames" in line and "chunk_size" not in line


def test_cli_evaluate_forward_needs_two_splits(pose_file, capsys):
    args = ["evaluate", str(pose_file / "poses3d.h5"), "--protocol", "all", "--splits", "1"]
    assert main(args) == 1
    assert "--protocol forward needs --splits of at least 2" in _error_line(capsys)
