import numpy as np
import pandas as pd
import pytest
import sklearn
from numpy.testing import assert_allclose, assert_array_equal
from sklearn.base import BaseEstimator, RegressorMixin, clone
from sklearn.compose import TransformedTargetRegressor
from sklearn.linear_model import Ridge
from sklearn.model_selection import GridSearchCV, KFold, cross_validate
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler
from sklearn.utils.metadata_routing import get_routing_for_object
from sklearn.utils.validation import check_is_fitted, validate_data

from sklift.datasets import load_mouse3d
from sklift.metrics import get_scorer, mpjpe, mpjpe_scorer
from sklift.model_selection import ChunkShuffleSplit, EvaluationResult, evaluate_lifter
from sklift.utils import make_feature_names, sequence_bounds, to_flat


def _smooth(X, groups):
    """Each frame averaged with its two neighbours within its sequence (edges repeated)."""
    out = np.empty_like(X)
    starts, stops = sequence_bounds(groups, X.shape[0])
    for a, b in zip(starts, stops, strict=True):
        seg = np.pad(X[a:b], ((1, 1), (0, 0)), mode="edge")
        out[a:b] = (seg[:-2] + seg[1:-1] + seg[2:]) / 3.0
    return out


class NeighbourMeanRegressor(RegressorMixin, BaseEstimator):
    """A tiny temporal regressor: Ridge on the neighbour-averaged frames of each sequence.

    Records the groups it was fitted with, and the Dask worker it ran on (if any).
    """

    def __init__(self, alpha=1.0, window=None):
        self.alpha = alpha
        self.window = window

    def fit(self, X, y, groups=None):
        X, y = validate_data(self, X, y, multi_output=True)
        self.fit_groups_ = None if groups is None else np.asarray(groups)
        try:
            from distributed import get_worker

            self.worker_ = get_worker().address
        except (ImportError, ValueError):
            self.worker_ = None
        self.ridge_ = Ridge(alpha=self.alpha).fit(_smooth(X, groups), y)
        return self

    def predict(self, X, groups=None):
        check_is_fitted(self)
        X = validate_data(self, X, reset=False)
        return self.ridge_.predict(_smooth(X, groups))


@pytest.fixture(scope="module")
def mouse():
    """Real mouse poses: the x, y of 34 keypoints -> their height z (mm)."""
    data = load_mouse3d()
    poses = data.poses[:600]
    X = pd.DataFrame(
        to_flat(poses[..., :2]), columns=make_feature_names(data.keypoints, ["x", "y"])
    )
    y = pd.DataFrame(poses[..., 2], columns=make_feature_names(data.keypoints, ["z"]))
    return X, y


@pytest.fixture
def noisy(rng):
    """Noisy inputs in 3 sequences of unequal length, depth targets for 4 keypoints."""
    X = rng.normal(size=(90, 6))
    groups = np.repeat([5, 2, 7], [40, 30, 20])
    y = _smooth(X, groups) @ rng.normal(size=(6, 4)) + 0.05 * rng.normal(size=(90, 4))
    y = pd.DataFrame(y, columns=make_feature_names(["a", "b", "c", "d"], ["z"]))
    return X, y, groups


# --- ChunkShuffleSplit ---------------------------------------------------------------------------


@pytest.mark.parametrize("chunk_size", [1, 4, 7])
@pytest.mark.parametrize("test_size", [0.2, 0.35, 3])
def test_chunk_split_keeps_chunks_whole_and_test_fraction(chunk_size, test_size):
    groups = np.repeat([0, 1, 0, 2], [23, 9, 14, 30])  # id 0 twice: two sequences
    X = np.zeros((groups.size, 1))
    cv = ChunkShuffleSplit(chunk_size, n_splits=5, test_size=test_size, random_state=0)
    chunk = cv.chunk_ids(X, groups)
    n_chunks = chunk.max() + 1
    expected = test_size if isinstance(test_size, int) else int(np.ceil(test_size * n_chunks))
    # chunk ids run 0, 1, ... in row order, each chunk at most chunk_size long, inside one sequence
    assert_array_equal(np.unique(chunk), np.arange(n_chunks))
    assert (np.diff(chunk) >= 0).all()
    assert np.bincount(chunk).max() <= chunk_size
    starts, _ = sequence_bounds(groups)
    seq = np.searchsorted(starts, np.arange(groups.size), side="right") - 1
    for c in range(n_chunks):
        assert np.unique(seq[chunk == c]).size == 1
    assert cv.get_n_splits() == 5
    splits = list(cv.split(X, groups=groups))
    assert len(splits) == 5
    for train, test in splits:
        assert_array_equal(train, np.sort(train))
        assert_array_equal(test, np.sort(test))
        assert_array_equal(np.sort(np.concatenate([train, test])), np.arange(groups.size))
        assert not set(chunk[train]) & set(chunk[test])
        assert len(set(chunk[test])) == expected
    # successive splits differ
    assert not all(np.array_equal(splits[0][1], s[1]) for s in splits[1:])


def test_chunk_split_chunk_size_one_is_a_per_frame_shuffle():
    cv = ChunkShuffleSplit(1, n_splits=3, test_size=0.2, random_state=1)
    for train, test in cv.split(np.zeros((100, 2))):
        assert len(test) == 20 and len(train) == 80


def test_chunk_split_is_reproducible():
    X = np.zeros((200, 1))
    a = list(ChunkShuffleSplit(10, n_splits=4, random_state=3).split(X))
    b = list(ChunkShuffleSplit(10, n_splits=4, random_state=3).split(X))
    c = list(ChunkShuffleSplit(10, n_splits=4, random_state=4).split(X))
    for (tr_a, te_a), (tr_b, te_b) in zip(a, b, strict=True):
        assert_array_equal(tr_a, tr_b)
        assert_array_equal(te_a, te_b)
    assert not all(np.array_equal(x[1], y[1]) for x, y in zip(a, c, strict=True))


@pytest.mark.parametrize("gap", [1, 3, 6])
@pytest.mark.parametrize("chunk_size", [2, 5])
def test_chunk_split_gap_keeps_train_away_from_test(gap, chunk_size):
    groups = np.repeat([0, 1, 2], [40, 25, 35])
    X = np.zeros((groups.size, 1))
    cv = ChunkShuffleSplit(chunk_size, n_splits=6, test_size=0.1, gap=gap, random_state=0)
    no_gap = ChunkShuffleSplit(chunk_size, n_splits=6, test_size=0.1, random_state=0)
    for (train, test), (train0, test0) in zip(
        cv.split(X, groups=groups), no_gap.split(X, groups=groups), strict=True
    ):
        # the test set is kept whole; train loses only frames near the test set
        assert_array_equal(test, test0)
        assert set(train) <= set(train0)
        distance = np.abs(train[:, None] - test[None, :])
        same_seq = groups[train][:, None] == groups[test][None, :]
        assert not (same_seq & (distance <= gap)).any()
        # and only those: every dropped frame is within gap of a test frame of its sequence
        dropped = np.setdiff1d(train0, train)
        d = np.abs(dropped[:, None] - test[None, :])
        assert ((groups[dropped][:, None] == groups[test][None, :]) & (d <= gap)).any(axis=1).all()


def test_chunk_split_gap_does_not_cross_sequences():
    # chunks of one frame; a test frame at the end of sequence 0 must not drop the
    # first frame of sequence 1
    groups = np.repeat([0, 1], [2, 2])
    cv = ChunkShuffleSplit(2, n_splits=1, test_size=1, gap=1, random_state=0)
    train, test = next(cv.split(np.zeros((4, 1)), groups=groups))
    assert len(train) == 2 and len(test) == 2


@pytest.mark.parametrize(
    "params, n, match",
    [
        ({"chunk_size": 10}, 10, "at least 2 chunks.*give 1"),
        ({"chunk_size": 2, "test_size": 0.95}, 10, "none in the train set"),
        ({"chunk_size": 2, "test_size": 5}, 10, "none in the train set"),
        ({"chunk_size": 1, "test_size": 0.5, "gap": 9}, 10, "removes every train frame"),
        ({"chunk_size": 0}, 10, "chunk_size must be an integer >= 1"),
        ({"chunk_size": 2.5}, 10, "chunk_size must be an integer"),
        ({"chunk_size": 2, "n_splits": 0}, 10, "n_splits must be an integer >= 1"),
        ({"chunk_size": 2, "gap": -1}, 10, "gap must be an integer >= 0"),
        ({"chunk_size": 2, "test_size": 1.0}, 10, "fraction of chunks in \\(0, 1\\)"),
        ({"chunk_size": 2, "test_size": 0}, 10, "number of chunks >= 1"),
        ({"chunk_size": 2, "test_size": "half"}, 10, "test_size must be"),
    ],
)
def test_chunk_split_errors(params, n, match):
    with pytest.raises(ValueError, match=match):
        next(ChunkShuffleSplit(**params).split(np.zeros((n, 1))))


def test_chunk_split_rejects_bad_groups():
    with pytest.raises(ValueError, match="one sequence id per row"):
        next(ChunkShuffleSplit(2).split(np.zeros((10, 1)), groups=np.zeros(9)))


def test_chunk_split_works_as_cv_in_scikit_learn(mouse):
    X, y = mouse
    cv = ChunkShuffleSplit(50, n_splits=3, random_state=0)
    out = cross_validate(Ridge(), X, y, cv=cv)
    assert out["test_score"].shape == (3,)
    search = GridSearchCV(Ridge(), {"alpha": [0.1, 10.0]}, cv=cv, scoring=mpjpe_scorer)
    search.fit(X, y)
    assert search.best_params_["alpha"] in (0.1, 10.0)
    assert repr(cv) == (
        "ChunkShuffleSplit(chunk_size=50, gap=0, n_splits=3, random_state=0,\n"
        "         test_size=0.2)"
    )


def test_chunk_split_requests_groups_in_routing():
    groups = np.repeat([0, 1], 30)
    cv = ChunkShuffleSplit(7, n_splits=2, random_state=0)
    assert get_routing_for_object(cv).split.requests == {"groups": True}
    with sklearn.config_context(enable_metadata_routing=True):
        out = cross_validate(
            Ridge(),
            np.random.default_rng(0).normal(size=(60, 3)),
            np.zeros(60),
            cv=cv,
            params={"groups": groups},
            return_indices=True,
        )
    expected = [test for _, test in cv.split(np.zeros((60, 1)), groups=groups)]
    for got, want in zip(out["indices"]["test"], expected, strict=True):
        assert_array_equal(got, want)


# --- evaluate_lifter --------------------------------------------------------------------------------


@pytest.mark.parametrize("scoring", ["mpjpe", "p_mpjpe", "neg_mean_absolute_error"])
def test_evaluate_lifter_reproduces_cross_validate(scoring, rng):
    X = rng.normal(size=(300, 8))
    poses = (X @ rng.normal(size=(8, 12)) + rng.normal(size=(300, 12))).reshape(300, 4, 3)
    y = pd.DataFrame(to_flat(poses), columns=make_feature_names(["a", "b", "c", "d"]))
    cv = ChunkShuffleSplit(25, n_splits=4, random_state=0)
    result = evaluate_lifter(Ridge(), X, y, cv=cv, scoring=scoring)
    expected = cross_validate(
        Ridge(), X, y, cv=cv, scoring=get_scorer(scoring), return_train_score=True
    )
    assert_allclose(result.splits["test_error"], -expected["test_score"])
    assert_allclose(result.splits["train_error"], -expected["train_score"])
    assert list(result.splits.columns) == [
        "split",
        "train_error",
        "test_error",
        "fit_time",
        "score_time",
    ]
    assert_array_equal(result.splits["split"], np.arange(4))
    assert (result.splits["test_error"] > 0).all()


def test_evaluate_lifter_summary_and_repr(mouse):
    X, y = mouse
    cv = ChunkShuffleSplit(50, n_splits=3, random_state=0)
    result = evaluate_lifter(Ridge(), X, y, cv=cv, return_train_score=False)
    assert isinstance(result, EvaluationResult)
    assert list(result.splits.columns) == ["split", "test_error", "fit_time", "score_time"]
    assert list(result.summary.columns) == ["mean", "std"]
    assert_allclose(result.summary.loc["test_error", "mean"], result.splits["test_error"].mean())
    assert_allclose(result.summary.loc["test_error", "std"], result.splits["test_error"].std())
    text = repr(result)
    assert "3 split(s) of ChunkShuffleSplit(chunk_size=50" in text and "test_error" in text
    assert len(result.indices) == 3 and result.estimators is None
    # the height of a mouse's keypoints from their x, y: a few mm, not metres
    assert 0.5 < result.summary.loc["test_error", "mean"] < 30.0


def test_evaluate_lifter_score_columns_when_greater_is_better(mouse):
    X, y = mouse
    result = evaluate_lifter(
        Ridge(), X, y, cv=ChunkShuffleSplit(50, n_splits=2, random_state=0), scoring="r2"
    )
    assert {"train_score", "test_score"} <= set(result.splits.columns)
    assert (result.splits["test_score"] < 1.0).all()


def _manual_split_errors(make, X, y, cv, groups=None):
    """What evaluate_lifter should give: each chunk its own sequence in fit and predict."""
    chunk = cv.chunk_ids(X, groups)
    out = []
    for train, test in cv.split(X, groups=groups):
        model = make().fit(X[train], y.iloc[train], groups=chunk[train])
        out.append(mpjpe(y.iloc[test], model.predict(X[test], groups=chunk[test])))
    return np.array(out)


def test_evaluate_lifter_routes_chunk_ids_to_a_temporal_estimator(noisy):
    X, y, groups = noisy
    cv = ChunkShuffleSplit(6, n_splits=3, random_state=0)
    result = evaluate_lifter(
        NeighbourMeanRegressor(), X, y, groups=groups, cv=cv, return_estimator=True
    )
    assert_allclose(
        result.splits["test_error"], _manual_split_errors(NeighbourMeanRegressor, X, y, cv, groups)
    )
    chunk = cv.chunk_ids(X, groups)
    for est, (train, _) in zip(result.estimators, result.indices, strict=True):
        assert_array_equal(est.fit_groups_, chunk[train])
    # cross_validate with metadata routing and the chunk ids as groups gives the same numbers
    with sklearn.config_context(enable_metadata_routing=True):
        est = NeighbourMeanRegressor().set_fit_request(groups=True)
        out = cross_validate(est, X, y, cv=cv, scoring=mpjpe_scorer, params={"groups": chunk})
    assert_allclose(result.splits["test_error"], -out["test_score"])


@pytest.mark.parametrize("routing", [False, True])
def test_evaluate_lifter_routes_through_pipeline_and_transformed_target(routing, noisy):
    X, y, groups = noisy
    cv = ChunkShuffleSplit(6, n_splits=3, random_state=1)
    model = TransformedTargetRegressor(
        make_pipeline(StandardScaler(), NeighbourMeanRegressor()), transformer=StandardScaler()
    )
    before = get_routing_for_object(model).consumes("fit", ["groups"])
    with sklearn.config_context(enable_metadata_routing=routing):
        result = evaluate_lifter(model, X, y, groups=groups, cv=cv, return_estimator=True)
    # the user's estimator is left as it was
    assert get_routing_for_object(model).consumes("fit", ["groups"]) == before == set()

    chunk = cv.chunk_ids(X, groups)
    expected, expected_z = [], []
    for est, (train, test) in zip(result.estimators, result.indices, strict=True):
        inner = est.regressor_[-1]
        assert_array_equal(inner.fit_groups_, chunk[train])
        pipe = est.regressor_
        z_pred = pipe[-1].predict(pipe[0].transform(X[test]), groups=chunk[test])
        pred = est.transformer_.inverse_transform(z_pred)
        expected.append(mpjpe(y.iloc[test], pred))
        z_true = est.transformer_.transform(y.iloc[test].to_numpy())
        expected_z.append(mpjpe(z_true, z_pred, n_dims=1))
    assert_allclose(result.splits["test_error"], expected)
    assert_allclose(result.splits["test_error_z"], expected_z)
    assert {"train_error_z", "test_error_z"} <= set(result.splits.columns)
    # z-units: the targets have a std of 1 there, so the errors are small numbers
    assert (result.splits["test_error_z"] < result.splits["test_error"] * 10).all()


def test_evaluate_lifter_makes_scikit_learn_scorers_predict_per_chunk(noisy):
    X, y, groups = noisy
    cv = ChunkShuffleSplit(6, n_splits=2, random_state=0)
    result = evaluate_lifter(
        NeighbourMeanRegressor(), X, y, groups=groups, cv=cv, scoring="neg_mean_absolute_error"
    )
    chunk = cv.chunk_ids(X, groups)
    expected = []
    for train, test in cv.split(X, groups=groups):
        model = NeighbourMeanRegressor().fit(X[train], y.iloc[train], groups=chunk[train])
        pred = model.predict(X[test], groups=chunk[test])
        expected.append(np.abs(pred - y.iloc[test].to_numpy()).mean())
    assert_allclose(result.splits["test_error"], expected)


def test_evaluate_lifter_pipeline_with_plain_ridge(mouse):
    X, y = mouse
    cv = ChunkShuffleSplit(50, n_splits=2, random_state=0)
    model = TransformedTargetRegressor(
        make_pipeline(StandardScaler(), Ridge()), transformer=StandardScaler()
    )
    result = evaluate_lifter(model, X, y, cv=cv)
    expected = cross_validate(model, X, y, cv=cv, scoring=mpjpe_scorer)
    assert_allclose(result.splits["test_error"], -expected["test_score"])
    assert "test_error_z" in result.splits


def test_evaluate_lifter_keeps_requests_the_user_set(noisy):
    X, y, groups = noisy
    cv = ChunkShuffleSplit(6, n_splits=2, random_state=0)
    with sklearn.config_context(enable_metadata_routing=True):
        inner = (
            NeighbourMeanRegressor().set_fit_request(groups=False).set_predict_request(groups=False)
        )
    model = make_pipeline(StandardScaler(), inner)
    result = evaluate_lifter(model, X, y, groups=groups, cv=cv, return_estimator=True)
    assert all(est[-1].fit_groups_ is None for est in result.estimators)


def test_evaluate_lifter_other_splitters_use_runs_of_consecutive_rows(noisy):
    X, y, groups = noisy
    result = evaluate_lifter(
        NeighbourMeanRegressor(), X, y, groups=groups, cv=KFold(3), return_estimator=True
    )
    # KFold(3) on 90 rows: the first fold tests rows 0-29, trains on 30-89 (sequence 5 from row
    # 30 to 39, then sequences 2 and 7): three runs
    first = result.estimators[0].fit_groups_
    assert_array_equal(np.unique(first, return_counts=True)[1], [10, 30, 20])


def test_evaluate_lifter_default_cv_uses_the_window(noisy):
    X, y, groups = noisy
    result = evaluate_lifter(NeighbourMeanRegressor(window=9), X, y, groups=groups, cv=2)
    assert isinstance(result.cv, ChunkShuffleSplit)
    assert (result.cv.chunk_size, result.cv.n_splits, result.cv.test_size) == (9, 2, 0.2)
    model = TransformedTargetRegressor(
        make_pipeline(StandardScaler(), NeighbourMeanRegressor(window=15))
    )
    assert evaluate_lifter(model, X, y, cv=1).cv.chunk_size == 15
    result = evaluate_lifter(Ridge(), np.zeros((300, 2)), y=np.zeros((300, 3)), n_dims=3)
    assert (result.cv.chunk_size, result.cv.get_n_splits()) == (135, 10)


def test_evaluate_lifter_needs_n_dims_for_arrays(rng):
    X, y = rng.normal(size=(40, 3)), rng.normal(size=(40, 6))
    with pytest.raises(ValueError, match="pass n_dims"):
        evaluate_lifter(Ridge(), X, y, cv=ChunkShuffleSplit(5, n_splits=2))
    result = evaluate_lifter(Ridge(), X, y, cv=ChunkShuffleSplit(5, n_splits=2), n_dims=3)
    assert result.splits.shape[0] == 2
    with pytest.raises(ValueError, match="scoring must be"):
        evaluate_lifter(Ridge(), X, y, scoring=["mpjpe", "r2"])


def test_evaluate_lifter_on_a_dask_cluster(noisy):
    distributed = pytest.importorskip("distributed")
    joblib = pytest.importorskip("joblib")
    X, y, groups = noisy
    cv = ChunkShuffleSplit(6, n_splits=4, random_state=0)
    model = TransformedTargetRegressor(
        make_pipeline(StandardScaler(), NeighbourMeanRegressor()), transformer=StandardScaler()
    )
    serial = evaluate_lifter(clone(model), X, y, groups=groups, cv=cv)
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None
        ) as cluster,
        distributed.Client(cluster) as client,
        joblib.parallel_config(backend="dask"),
    ):
        workers = set(client.scheduler_info()["workers"])
        result = evaluate_lifter(model, X, y, groups=groups, cv=cv, return_estimator=True)
    ran_on = {est.regressor_[-1].worker_ for est in result.estimators}
    assert ran_on and ran_on <= workers
    cols = ["train_error", "test_error", "train_error_z", "test_error_z"]
    assert_allclose(result.splits[cols], serial.splits[cols])
