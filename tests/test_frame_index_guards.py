"""A frame index must be in time order, and sklift's transformers carry it through a Pipeline.

A DataFrame's integer index (or ``(sequence, frame)`` MultiIndex) says where sequences start
(:func:`sklift.utils.sequence_ids`).  Rows shuffled with their index, a repeated frame, or a
sequence in pieces would make every row its own sequence (or merge recordings), so they are
errors in every step that uses time; a step that dropped the index would hand the next one a
single sequence, so a DataFrame in gives a DataFrame out.
"""

import numpy as np
import pandas as pd
import pytest
import sklearn
from numpy.testing import assert_allclose
from sklearn.base import clone
from sklearn.model_selection import KFold, ShuffleSplit, train_test_split
from sklearn.pipeline import make_pipeline

from sklift.datasets import load_mouse3d
from sklift.lifting import ViewLifter, make_lifter, view_coordinates
from sklift.model_selection import BlockShuffleSplit, ChunkShuffleSplit
from sklift.nn import LinearLifter, TemporalConvLifter
from sklift.preprocessing import (
    ConfidenceFilter,
    EgocentricAligner,
    GapFiller,
    PoseScaler,
    ViewRotator,
    ViewSelector,
    align_egocentric,
    fill_gaps,
)
from sklift.preprocessing._gaps import check_fillable
from sklift.utils import make_feature_names, sequence_ids

KEYPOINTS = ["Nose", "Ear_L", "Ear_R", "Tail_0"]
NAMES_3D = list(make_feature_names(KEYPOINTS, ["x", "y", "z"]))
SMALL = dict(max_epochs=1, batch_size=32, num_threads=1, random_state=0)


@pytest.fixture(scope="module")
def mouse():
    """The real mouse (github.com/talmolab/stac-mjx, BSD-3-Clause): 4 keypoints, 150 frames."""
    Y3d = load_mouse3d(return_X=True, as_frame=True).X[NAMES_3D].iloc[:150].copy()
    return view_coordinates(Y3d, "xy"), Y3d


def _frame(index):
    return pd.DataFrame({"nose_x": np.arange(len(index), dtype=float)}, index=index)


# ------------------------------------------------------------------------ sequence_ids guards
@pytest.mark.parametrize("seed", range(20))
def test_a_shuffled_frame_index_is_an_error_with_the_fix(seed):
    X = _frame(np.arange(150))
    train, test = train_test_split(X, test_size=0.2, random_state=seed)
    for part in (train, test):
        with pytest.raises(ValueError, match=r"out of time order.*X\.sort_index\(\)"):
            sequence_ids(part)


def test_reversed_rows_are_out_of_order():
    with pytest.raises(ValueError, match=r"frames 9, 8, 7 at rows 0 to 2"):
        sequence_ids(_frame(np.arange(10)[::-1]))


def test_a_repeated_frame_is_an_error_that_says_to_reset_the_index():
    X = _frame(np.repeat(np.arange(150), 2))
    with pytest.raises(ValueError, match=r"repeats frame 0 at rows 0 and 1 \(150 row") as err:
        sequence_ids(X)
    assert "X.reset_index(drop=True)" in str(err.value) and "groups=" in str(err.value)
    groups = np.repeat([0, 1], 150)
    assert sequence_ids(X.reset_index(drop=True), groups=groups).tolist() == groups.tolist()


@pytest.mark.parametrize(
    ("sequences", "frames", "message"),
    [
        pytest.param(["a", "a", "b", "b"], [0, 0, 0, 1], r"repeats \('a', 0\) at rows 0 and 1", id="repeated"),
        pytest.param(["a", "b", "a", "b"], [0, 0, 1, 1], r"sequence 'a' starts at row 0 and again at row 2", id="interleaved"),
        pytest.param(["a", "a", "b", "b"], [1, 0, 0, 1], r"sequence 'a' goes back from frame 1 to frame 0", id="backwards"),
    ],
)  # fmt: skip
def test_a_sequence_frame_multiindex_out_of_order_is_an_error(sequences, frames, message):
    X = _frame(pd.MultiIndex.from_arrays([sequences, frames], names=["sequence", "frame"]))
    with pytest.raises(ValueError, match=message):
        sequence_ids(X)
    if "repeats" not in message:
        assert sequence_ids(X.sort_index()).tolist() == [0, 0, 1, 1]


def test_recordings_joined_with_pd_concat_still_start_sequences():
    """A step back starts a new recording, as the docs say: pd.concat of recordings from 0."""
    a, b, c = _frame(np.arange(200)), _frame(np.arange(150)), _frame(np.arange(1))
    joined = pd.concat([a, b, c])
    assert sequence_ids(joined).tolist() == [0] * 200 + [1] * 150 + [2]
    assert sequence_ids(_frame([5, 6, 0])).tolist() == [0, 0, 1]
    # With keys, a (sequence, frame) MultiIndex: the same sequences.
    keyed = pd.concat([a, b, c], keys=["a", "b", "c"])
    assert sequence_ids(keyed).tolist() == sequence_ids(joined).tolist()
    # The rows a splitter selects from the joined recordings are in order: they pass.
    for train, test in ChunkShuffleSplit(chunk_size=27, n_splits=3, random_state=0).split(joined):
        for rows in (train, test):
            ids = sequence_ids(joined.iloc[rows])
            assert np.all(np.diff(ids) >= 0)


@pytest.mark.parametrize(
    "cv",
    [
        KFold(5),
        KFold(5, shuffle=True, random_state=0),
        ChunkShuffleSplit(chunk_size=10, n_splits=3, random_state=0),
        ChunkShuffleSplit(chunk_size=1, n_splits=3, random_state=0),
        BlockShuffleSplit(n_splits=3, test_size=0.2, n_blocks=2, gap=5, random_state=0),
    ],
    ids=["KFold", "KFold-shuffle", "ChunkShuffleSplit", "ChunkShuffleSplit-1", "BlockShuffleSplit"],
)
@pytest.mark.parametrize("index", ["frame", "sequence-frame"])
def test_splitters_that_keep_rows_in_order_pass(cv, index):
    if index == "frame":
        X = _frame(np.arange(300))
    else:
        X = pd.concat([_frame(np.arange(150))] * 2, keys=["a", "b"])
    for train, test in cv.split(X):
        for rows in (train, test):
            sequence_ids(X.iloc[rows])


def test_shuffle_split_rows_are_refused():
    X = _frame(np.arange(300))
    train, test = next(ShuffleSplit(n_splits=1, test_size=0.2, random_state=0).split(X))
    for rows in (train, test):
        with pytest.raises(ValueError, match="out of time order"):
            list(ChunkShuffleSplit(chunk_size=10, n_splits=1).split(X.iloc[rows]))


def _shuffled(X2d, Y3d):
    return train_test_split(X2d, Y3d, test_size=0.2, random_state=0)[::2]


def _calls():
    """Every step of sklift that reads time from a frame index, with what it takes."""
    lin = dict(hidden_size=8, n_blocks=1, **SMALL)
    return {
        "GapFiller": lambda X, Y: GapFiller().fit_transform(X),
        "fill_gaps": lambda X, Y: fill_gaps(X),
        "EgocentricAligner": lambda X, Y: (
            EgocentricAligner("Nose", "Tail_0", n_dims=2).fit(X).transform(X)
        ),
        "EgocentricAligner.compute_transform": lambda X, Y: (
            EgocentricAligner("Nose", "Tail_0", n_dims=2).fit(X).compute_transform(X)
        ),
        "align_egocentric": lambda X, Y: align_egocentric(X, nose="Nose", tail="Tail_0", n_dims=2),
        "ChunkShuffleSplit": lambda X, Y: list(ChunkShuffleSplit(chunk_size=9).split(X)),
        "BlockShuffleSplit": lambda X, Y: list(BlockShuffleSplit(gap=2).split(X)),
        "LinearLifter": lambda X, Y: LinearLifter(**lin).fit(X, Y),
        "TemporalConvLifter": lambda X, Y: TemporalConvLifter(window=3, channels=8, **SMALL).fit(
            X, Y
        ),
        "make_lifter": lambda X, Y: make_lifter("linear", preset="small").fit(X, Y),
        "ViewLifter": lambda X, Y: ViewLifter("xy", LinearLifter(**lin)).fit(X, Y),
    }


@pytest.mark.parametrize("name", list(_calls()))
def test_every_step_that_uses_time_refuses_shuffled_rows(mouse, name):
    X2d, Y3d = _shuffled(*mouse)
    Y = Y3d if name == "ViewLifter" else Y3d[[f"{k}_z" for k in KEYPOINTS]]
    with pytest.raises(ValueError, match=r"out of time order.*X\.sort_index\(\)"):
        _calls()[name](X2d, Y)
    # Sorted, the same rows are accepted.
    _calls()[name](X2d.sort_index(), Y.sort_index())


@pytest.mark.parametrize(
    ("step", "who"),
    [
        (lambda X: GapFiller().fit_transform(X), "GapFiller"),
        (lambda X: fill_gaps(X), "fill_gaps"),
        (lambda X: EgocentricAligner(0, 1, n_dims=2).fit(X).transform(X), "EgocentricAligner"),
    ],
)
def test_the_error_names_the_step(step, who):
    names = make_feature_names(["a", "b"], ["x", "y"])
    X = pd.DataFrame(np.arange(16.0).reshape(4, 4), columns=names, index=[0, 0, 1, 2])
    with pytest.raises(ValueError, match=rf"^{who}: X's integer index"):
        step(X)


# ---------------------------------------------------------------- the index through a Pipeline
@pytest.mark.parametrize(
    "step",
    [
        GapFiller(),
        EgocentricAligner("Nose", "Tail_0", n_dims=2),
        PoseScaler(n_dims=2),
    ],
    ids=lambda s: type(s).__name__,
)
@pytest.mark.filterwarnings("ignore:X does not have valid feature names")
def test_a_dataframe_in_gives_a_dataframe_out_with_its_index(mouse, step):
    X2d = mouse[0].iloc[np.r_[0:40, 90:130]]
    out = step.fit_transform(X2d)
    assert isinstance(out, pd.DataFrame)
    pd.testing.assert_index_equal(out.index, X2d.index)
    assert list(out.columns) == list(step.get_feature_names_out())
    assert isinstance(step.transform(X2d.to_numpy()), np.ndarray)  # an array gives an array
    # scikit-learn's wrapping gives the same table; set_output("default") its array.
    wrapped = clone(step).set_output(transform="pandas").fit_transform(X2d)
    pd.testing.assert_frame_equal(wrapped, out)
    plain = clone(step).set_output(transform="default").fit_transform(X2d)
    assert isinstance(plain, np.ndarray)
    assert_allclose(plain, out.to_numpy(), rtol=0, atol=0)
    with sklearn.config_context(transform_output="pandas"):
        pd.testing.assert_frame_equal(clone(step).fit_transform(X2d), out)


def test_confidence_filter_keeps_the_index_of_flat_detections():
    names = make_feature_names(["nose", "tail"], ["x", "y", "likelihood"])
    X = pd.DataFrame(
        [[1.0, 2.0, 0.99, 3.0, 4.0, 0.5]] * 3, columns=names, index=pd.Index([7, 8, 9], name="f")
    )
    out = ConfidenceFilter(threshold=0.9).fit_transform(X)
    pd.testing.assert_index_equal(out.index, X.index)
    assert out[["tail_x", "tail_y"]].isna().all().all() and out["nose_x"].eq(1.0).all()


def test_a_temporal_lifter_after_a_transformer_lifts_each_chunk_on_its_own(mouse):
    """make_lifter's PoseScaler used to drop the index: windows ran across the chunks."""
    X2d, Y3d = mouse
    y = Y3d[[f"{k}_z" for k in KEYPOINTS]]
    model = make_lifter("temporal", preset="small", random_state=0)
    model.set_params(regressor__lift__max_epochs=1).fit(X2d.iloc[:100], y.iloc[:100])
    test = X2d.iloc[np.r_[100:120, 130:150]]  # two chunks, frames 100-119 and 130-149
    both = model.predict(test)
    alone = np.concatenate([model.predict(test.iloc[:20]), model.predict(test.iloc[20:])])
    assert_allclose(both, alone, rtol=1e-6, atol=1e-6)


@pytest.mark.filterwarnings("ignore::UserWarning")  # lifted frames outside the training range
def test_gap_filler_before_view_lifter_keeps_the_chunks_apart(mouse):
    X2d, Y3d = mouse
    X_nan = X2d.mask(np.random.default_rng(0).random(X2d.shape) < 0.05)
    lifter = TemporalConvLifter(window=9, channels=8, **SMALL)
    pipe = make_pipeline(GapFiller(), ViewLifter("xy", lifter))
    pipe.fit(X_nan.iloc[:100], Y3d.iloc[:100])
    test = X_nan.iloc[np.r_[100:120, 130:150]]
    both = pipe.predict(test)
    alone = np.concatenate([pipe.predict(test.iloc[:20]), pipe.predict(test.iloc[20:])])
    assert_allclose(both, alone, rtol=1e-6, atol=1e-6)


# ------------------------------------------------------------------- nothing to fill the gaps from
def test_check_fillable_says_what_is_missing():
    rng = np.random.default_rng(0)
    V = rng.normal(size=(20, 3, 2))
    check_fillable(V, None, what="X2d", keypoints=["Nose", "Ear", "Tail"])
    with pytest.raises(ValueError, match=r"X2d holds no finite value: all 20 frame\(s\) are NaN"):
        check_fillable(np.full_like(V, np.nan), None, what="X2d")
    nose = V.copy()
    nose[:, 0, 1] = np.nan  # the nose's y is never seen
    with pytest.raises(ValueError, match=r"\['Nose'\] never seen.*nose=, tail="):
        check_fillable(nose, None, what="X2d", keypoints=["Nose", "Ear", "Tail"])
    late = V.copy()
    late[10:, 1] = np.nan  # the ear is lost in the second sequence only
    check_fillable(late, None, what="X2d")  # one sequence: it is filled from the first half
    lost = r"\['Ear'\] without any value in a whole sequence, rows 10 to 19"
    with pytest.raises(ValueError, match=lost):
        check_fillable(late, np.repeat([0, 1], 10), what="X2d", keypoints=["Nose", "Ear", "Tail"])
    # Columns filled from different frames are fillable: x seen early, y seen late.
    split = V.copy()
    split[:10, 2, 1] = np.nan
    split[10:, 2, 0] = np.nan
    check_fillable(split, None, what="X2d")


@pytest.mark.parametrize("step", [ViewSelector("xz"), ViewRotator(angle=30)], ids=repr)
def test_view_steps_keep_the_frame_index_of_3d_poses(mouse, step):
    Y3d = mouse[1].iloc[np.r_[0:40, 90:130]]
    out = step.fit_transform(Y3d)
    assert isinstance(out, pd.DataFrame)
    pd.testing.assert_index_equal(out.index, Y3d.index)
    assert isinstance(clone(step).fit_transform(Y3d.to_numpy()), np.ndarray)


def test_view_lifter_names_a_nose_that_is_never_seen(mouse):
    X2d, Y3d = mouse
    X2d = X2d.copy()
    X2d[["Nose_x", "Nose_y"]] = np.nan
    model = ViewLifter("xy", LinearLifter(hidden_size=8, n_blocks=1, **SMALL))
    with pytest.raises(ValueError, match="Nose") as info:
        model.fit(X2d, Y3d)
    assert "pass groups" not in str(info.value)
