import numpy as np
import pandas as pd
import pytest
import sklearn
from numpy.testing import assert_allclose
from sklearn.pipeline import make_pipeline

from sklift.preprocessing import (
    ConfidenceFilter,
    GapFiller,
    PoseScaler,
    fill_gaps,
    filter_by_confidence,
)
from sklift.utils import multiview_to_frame

nan = np.nan


def test_gap_filler_linear_interpolates_and_extends_edges():
    X = np.array([[nan, 0], [1.0, nan], [nan, nan], [nan, 6], [7.0, nan]])
    out = GapFiller(method="linear").fit_transform(X)
    assert_allclose(out, [[1, 0], [1, 2], [3, 4], [5, 6], [7, 6]])


def test_gap_filler_keeps_observed_values_and_input():
    rng = np.random.default_rng(0)
    X = rng.normal(size=(100, 4))
    X[rng.random(X.shape) < 0.3] = nan
    before = X.copy()
    for method in ("linear", "ewma"):
        out = GapFiller(method=method).fit_transform(X)
        observed = np.isfinite(X)
        assert_allclose(out[observed], X[observed])
        assert np.isfinite(out).all()
    assert_allclose(X, before)


def test_gap_filler_ewma_span_one_is_linear_and_span_smooths():
    rng = np.random.default_rng(1)
    X = np.cumsum(rng.normal(size=(60, 3)), axis=0)
    X[10:15, 0] = nan
    X[30:31, 1] = nan
    X[:3, 2] = nan
    assert_allclose(
        GapFiller("ewma", span=1).fit_transform(X), GapFiller("linear").fit_transform(X)
    )
    # With a long span the fill starts from the EWMA before the gap, not the last sample.
    x = np.array([0.0, 0.0, 0.0, 0.0, 10.0, nan, 10.0])[:, None]
    ewma = GapFiller("ewma", span=5).fit_transform(x)
    assert 0.0 < ewma[5, 0] < 10.0
    forward = pd.Series(x[:5, 0]).ewm(span=5).mean().iloc[-1]
    backward = 10.0  # only one sample after the gap
    assert_allclose(ewma[5, 0], (forward + backward) / 2)


def test_gap_filler_never_fills_across_sequences():
    X = np.array([[0.0], [nan], [2.0], [nan], [nan], [10.0], [nan]])
    groups = [0, 0, 0, 0, 1, 1, 1]
    out = GapFiller("linear").fit_transform(X, groups=groups)
    # Row 3 ends sequence 0 (takes 2), row 4 starts sequence 1 (takes 10), row 6 takes 10.
    assert_allclose(out.ravel(), [0, 1, 2, 2, 10, 10, 10])
    assert_allclose(
        GapFiller("linear").fit(X).transform(X).ravel()[3:5], [4.666667, 7.333333], rtol=1e-6
    )


def test_gap_filler_max_gap_leaves_long_gaps_whole():
    X = np.array([[0.0], [nan], [2.0], [nan], [nan], [nan], [6.0], [nan], [nan]])
    out = GapFiller("linear", max_gap=2).fit_transform(X)
    assert_allclose(out[:3].ravel(), [0, 1, 2])
    assert np.isnan(out[3:6]).all()  # a gap of 3 stays NaN whole
    assert_allclose(out[7:].ravel(), [6, 6])  # the trailing gap of 2 is filled


def test_gap_filler_all_nan_column_stays_nan():
    X = np.array([[nan, 1.0], [nan, nan], [nan, 3.0]])
    out = GapFiller().fit_transform(X)
    assert np.isnan(out[:, 0]).all()
    assert_allclose(out[:, 1], [1, 2, 3])


def test_gap_filler_is_not_row_order_invariant_with_gaps():
    # Documented: filling uses neighbouring frames, so shuffling rows changes the fill.
    X = np.array([[0.0], [nan], [10.0], [20.0]])
    filler = GapFiller("linear").fit(X)
    assert filler.transform(X)[1, 0] == 5.0
    assert filler.transform(X[[0, 1, 3, 2]])[1, 0] == 10.0


def test_fill_gaps_keeps_dataframes_and_errors():
    df = pd.DataFrame({"a_x": [1.0, nan, 3.0]}, index=[5, 6, 7])
    out = fill_gaps(df, method="linear")
    assert isinstance(out, pd.DataFrame) and list(out.index) == [5, 6, 7]
    assert_allclose(out["a_x"], [1, 2, 3])
    with pytest.raises(ValueError, match="one sequence id per row"):
        fill_gaps(df, groups=[0, 1])
    with pytest.raises(ValueError, match="method"):
        GapFiller(method="cubic").fit(df)
    with pytest.raises(ValueError, match="span"):
        GapFiller(span=0.5).fit(df)


def test_gap_filler_groups_route_through_a_pipeline():
    X = np.array([[0.0], [nan], [2.0], [nan], [nan], [10.0], [nan]])
    groups = np.array([0, 0, 0, 0, 1, 1, 1])
    with sklearn.config_context(enable_metadata_routing=True):
        pipe = make_pipeline(
            GapFiller("linear"), PoseScaler(with_std=False)
        )  # requested by default
        out = pipe.fit_transform(X, groups=groups) + pipe[-1].mean_
        assert_allclose(out.ravel(), [0, 1, 2, 2, 10, 10, 10])
        assert_allclose(pipe.transform(X, groups=groups), out - pipe[-1].mean_)


def _detections():
    rng = np.random.default_rng(2)
    values = rng.uniform(0, 500, size=(6, 2, 3, 3))
    values[..., 2] = rng.uniform(0.5, 1.0, size=(6, 2, 3))
    values[0, 0, 0, 2] = nan
    return values


def test_filter_by_confidence_multiview_layouts():
    values = _detections()
    df = multiview_to_frame(values, ["bottom", "side"], ["nose", "ear", "tail"])
    low = ~(values[..., 2] >= 0.8)
    out_arr = filter_by_confidence(values, threshold=0.8)
    assert out_arr.shape == values.shape
    assert np.isnan(out_arr[..., 0][low]).all() and np.isnan(out_arr[..., 1][low]).all()
    assert_allclose(out_arr[..., :2][~low], values[..., :2][~low])
    assert_allclose(out_arr[..., 2][1:], values[..., 2][1:])  # likelihoods kept
    out_df = filter_by_confidence(df, threshold=0.8)
    assert out_df.columns.equals(df.columns) and out_df.index.equals(df.index)
    assert_allclose(
        out_df.to_numpy(),
        multiview_to_frame(out_arr, ["bottom", "side"], ["nose", "ear", "tail"]).to_numpy(),
    )
    # Columns in another order keep their order.
    shuffled = df[df.columns[::-1]]
    out_sh = filter_by_confidence(shuffled, threshold=0.8)
    assert out_sh.columns.equals(shuffled.columns)
    assert_allclose(out_sh[df.columns].to_numpy(), out_df.to_numpy())


def test_confidence_filter_keeps_the_layout():
    values = _detections()
    df = multiview_to_frame(values, ["bottom", "side"], ["nose", "ear", "tail"])
    filt = ConfidenceFilter(threshold=0.8).fit(df)
    out = filt.transform(df)
    assert isinstance(out, pd.DataFrame) and out.columns.equals(df.columns)
    assert_allclose(out.to_numpy(), filter_by_confidence(df, 0.8).to_numpy())
    names = filt.get_feature_names_out()
    assert names[:3].tolist() == ["bottom_nose_x", "bottom_nose_y", "bottom_nose_likelihood"]
    pandas_out = ConfidenceFilter(0.8).set_output(transform="pandas").fit_transform(df)
    assert list(pandas_out.columns) == names.tolist()
    with pytest.raises(ValueError, match="fitted on other columns"):
        filt.transform(df[df.columns[::-1]])
    with pytest.raises(ValueError, match="fitted on a multi-view DataFrame"):
        filt.transform(df.to_numpy())


def test_confidence_filter_flat_layout():
    flat = _detections()[:, 0].reshape(6, -1)
    filt = ConfidenceFilter().fit(flat)
    out = filt.transform(flat)
    lik = flat[:, 2::3]
    assert np.isnan(out[:, 0::3][~(lik >= 0.95)]).all()
    assert_allclose(out[:, 2::3], lik)
    names = [
        "nose_x",
        "nose_y",
        "nose_likelihood",
        "ear_x",
        "ear_y",
        "ear_likelihood",
        "t_x",
        "t_y",
        "t_likelihood",
    ]
    df = pd.DataFrame(flat, columns=names)
    out_df = ConfidenceFilter().set_output(transform="pandas").fit_transform(df)
    assert list(out_df.columns) == names
    assert_allclose(out_df.to_numpy(), out)
    assert_allclose(filter_by_confidence(df).to_numpy(), out)
    assert ConfidenceFilter().fit(flat).get_feature_names_out()[:3].tolist() == [
        "kp0_x",
        "kp0_y",
        "kp0_likelihood",
    ]
    with pytest.raises(ValueError, match="k_likelihood"):
        ConfidenceFilter().fit(
            pd.DataFrame(flat, columns=[n.replace("likelihood", "z") for n in names])
        )
    with pytest.raises(ValueError, match="not a positive multiple of 3"):
        ConfidenceFilter().fit(flat[:, :4])
    with pytest.raises(ValueError, match="likelihood"):
        filter_by_confidence(
            multiview_to_frame(_detections()[..., :2], ["a", "b"], ["n", "e", "t"], ["x", "y"])
        )


def test_confidence_filter_then_gap_filler_on_a_real_deeplabcut_file(shared_data):
    # Origin: github.com/mlfpm/deepof (MIT), a DeepLabCut top-view file.
    path = shared_data / "dlc_topview_square_arena_deepof.h5"
    if not path.is_file():
        pytest.skip(f"real data file {path} is not present")
    df = pd.read_hdf(path)  # columns (scorer, bodyparts, coords): one "camera", the scorer
    filtered = ConfidenceFilter(threshold=0.95).fit_transform(df)
    assert filtered.columns.equals(df.columns) and filtered.index.equals(df.index)
    lik = df.xs("likelihood", axis=1, level="coords")
    x = filtered.xs("x", axis=1, level="coords")
    assert np.array_equal(x.isna().to_numpy(), (lik < 0.95).to_numpy())
    assert 0 < x.isna().to_numpy().sum() < x.size
    filled = fill_gaps(filtered, method="ewma", span=5)
    assert filled.columns.equals(df.columns)
    assert not filled.isna().any().any()
    kept = ~x.isna().to_numpy()
    assert_allclose(filled.xs("x", axis=1, level="coords").to_numpy()[kept], x.to_numpy()[kept])


def test_confidence_filter_contracts_on_valid_detections(rng):
    # What the scikit-learn checks it cannot run verify (their likelihoods are no
    # probabilities): pickling, row order and subsets, pipelines, the input left unchanged.
    import pickle

    from sklearn.pipeline import make_pipeline

    X = rng.uniform(0, 500, size=(40, 12))
    X[:, 2::3] = rng.uniform(0, 1, size=(40, 4))
    before = X.copy()
    est = ConfidenceFilter(threshold=0.5).fit(X)
    out = est.transform(X)
    np.testing.assert_array_equal(X, before)
    assert out.dtype == np.float64
    np.testing.assert_array_equal(pickle.loads(pickle.dumps(est)).transform(X), out)
    order = rng.permutation(len(X))
    np.testing.assert_array_equal(est.transform(X[order]), out[order])
    np.testing.assert_array_equal(est.transform(X[::3]), out[::3])
    np.testing.assert_array_equal(
        make_pipeline(ConfidenceFilter(threshold=0.5)).fit_transform(X), out
    )
    np.testing.assert_array_equal(est.transform(np.asfortranarray(X)), out)
    np.testing.assert_array_equal(est.transform(X.tolist()), out)
    for bad, match in [(50.0, "Percent-scaled"), (-0.2, "a likelihood of -0.2")]:
        wrong = X.copy()
        wrong[3, 2] = bad
        with pytest.raises(ValueError, match=match):
            est.transform(wrong)
