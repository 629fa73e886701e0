import pickle
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path

import joblib
import numpy as np
import pandas as pd
import pytest
import sklearn
import torch
from _lifters_common import _sequences, _small_linear, _small_temporal
from numpy.testing import assert_allclose, assert_array_equal
from sklearn.base import clone
from sklearn.compose import TransformedTargetRegressor
from sklearn.exceptions import ConvergenceWarning
from sklearn.model_selection import GridSearchCV, GroupKFold, KFold, cross_validate
from sklearn.pipeline import Pipeline, make_pipeline
from sklearn.preprocessing import StandardScaler
from skorch.callbacks import Callback
from skorch.exceptions import DeviceWarning

import sklift.nn._base
from sklift.datasets import load_mouse3d
from sklift.nn import LinearLifter, TemporalConvLifter
from sklift.nn._temporal import _widths_for_window
from sklift.utils import make_feature_names

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("make", [_small_linear, _small_temporal])
def test_lifter_clone_keeps_params(make):
    est = make(lr=5e-4, bn_momentum=(0.2, 0.01))
    twin = clone(est)
    assert twin.get_params() == est.get_params()
    assert not hasattr(twin, "net_")


@pytest.mark.parametrize("make", [_small_linear, _small_temporal])
def test_lifter_in_pipeline_ttr_and_cross_validate(make):
    X, y = _sequences()
    model = TransformedTargetRegressor(
        Pipeline([("scale", StandardScaler()), ("lift", make())]), transformer=StandardScaler()
    )
    model.fit(X, y)
    assert model.predict(X).shape == y.shape
    scores = cross_validate(model, X, y, cv=KFold(2), scoring="neg_mean_absolute_error")
    assert np.isfinite(scores["test_score"]).all()


def test_temporal_grid_search_over_window():
    X, y = _sequences()
    pipe = Pipeline([("scale", StandardScaler()), ("lift", _small_temporal())])
    search = GridSearchCV(pipe, {"lift__window": [1, 3, 9]}, cv=KFold(2)).fit(X, y)
    assert search.best_params_["lift__window"] in (1, 3, 9)
    assert search.best_estimator_[-1].receptive_field_ == search.best_params_["lift__window"]


def test_lifters_route_groups_through_meta_estimators():
    X, y = _sequences()
    groups = np.repeat([0, 1, 2, 3], 60)
    with sklearn.config_context(enable_metadata_routing=True):
        lift = _small_temporal().set_fit_request(groups=True).set_predict_request(groups=True)
        lift.set_score_request(groups=True)
        pipe = make_pipeline(StandardScaler(), lift)
        scores = cross_validate(pipe, X, y, cv=GroupKFold(2), params={"groups": groups})
        assert np.isfinite(scores["test_score"]).all()
        pipe.fit(X, y, groups=groups)
        routed = pipe.predict(X, groups=groups)
    direct = pipe[-1].predict(pipe[0].transform(X), groups=groups)
    assert_array_equal(routed, direct)
    assert not np.allclose(routed, pipe[-1].predict(pipe[0].transform(X)))


def _strided_reference(lifter, X, groups):
    """Each frame's own window (edge-padded inside its sequence) through the strided model."""
    rf = lifter.receptive_field_
    left = rf - 1 if lifter.causal else (rf - 1) // 2
    rows = []
    for g in pd.unique(groups):
        seq = np.flatnonzero(groups == g)
        local = np.arange(len(seq))[:, None] - left + np.arange(rf)
        rows.append(seq[np.clip(local, 0, len(seq) - 1)])
    windows = torch.tensor(X[np.concatenate(rows)], dtype=torch.float32)
    module = lifter.net_.module_.eval()
    with torch.no_grad():
        return module(windows).numpy()


@pytest.mark.parametrize("causal", [False, True])
def test_temporal_dilated_prediction_equals_strided_windows(causal):
    X, y = _sequences(n=150)
    groups = np.repeat([0, 1, 2], [100, 45, 5])  # the last sequence is shorter than the window
    lifter = _small_temporal(window=None, filter_widths=(3, 5), causal=causal, max_epochs=3)
    lifter.fit(X, y, groups=groups)
    pred = lifter.predict(X, groups=groups)
    assert_allclose(pred, _strided_reference(lifter, X, groups), rtol=1e-5, atol=1e-5)


def test_temporal_causal_prediction_ignores_future_frames():
    X, y = _sequences()
    lifter = _small_temporal(causal=True).fit(X, y)
    X2 = X.copy()
    X2[150:] += 5.0
    a, b = lifter.predict(X), lifter.predict(X2)
    assert_array_equal(a[:150], b[:150])
    assert not np.allclose(a[150:], b[150:])


@pytest.mark.parametrize("causal", [False, True])
def test_temporal_training_windows_stay_within_their_sequence(causal):
    # Every training window is made of rows of its own frame's sequence (edge-padded at the
    # sequence's ends), and is centred (or ends, causal) on that frame.
    X, y = _sequences(n=60)
    groups = np.repeat([0, 1, 2], [25, 5, 30])  # one sequence shorter than the window
    lifter = _small_temporal(causal=causal)
    prepare, datasets = lifter._prepare, []
    lifter._prepare = lambda *args: datasets.append(prepare(*args)) or datasets[-1]
    lifter.fit(X, y, groups=groups)  # the windows that fit itself trains on
    inputs, _ = datasets[0].__getitems__(list(range(len(X))))
    rows = {tuple(np.round(row, 6)): i for i, row in enumerate(X.astype(np.float32))}
    window = lifter.receptive_field_
    centre = window - 1 if causal else window // 2
    for frame in range(len(X)):
        source = [rows[tuple(np.round(r, 6))] for r in inputs[frame].numpy()]
        assert all(groups[s] == groups[frame] for s in source), frame
        assert source[centre] == frame
        seq = np.flatnonzero(groups == groups[frame])
        expected = np.clip(np.arange(frame - centre, frame - centre + window), seq[0], seq[-1])
        assert source == expected.tolist(), frame


def test_temporal_symmetric_prediction_sees_future_frames():
    X, y = _sequences()
    lifter = _small_temporal().fit(X, y)
    X2 = X.copy()
    X2[150:] += 5.0
    a, b = lifter.predict(X), lifter.predict(X2)
    assert_array_equal(a[:146], b[:146])  # half a window (4 frames) before the change sees it
    for frame in range(146, 150):  # each of those 4 frames sees it
        assert not np.allclose(a[frame], b[frame]), frame


def test_temporal_context_does_not_cross_groups():
    X, y = _sequences()
    groups = np.repeat(["a", "b"], 120)
    lifter = _small_temporal().fit(X, y, groups=groups)
    X2 = X.copy()
    X2[120:] = X2[120:][::-1] + 3.0  # change sequence b entirely
    a, b = lifter.predict(X, groups=groups), lifter.predict(X2, groups=groups)
    assert_array_equal(a[:120], b[:120])
    # Without groups the end of sequence a sees sequence b.
    assert not np.allclose(lifter.predict(X)[116:120], lifter.predict(X2)[116:120])


@pytest.mark.parametrize("make", [_small_linear, _small_temporal])
def test_lifter_random_state_repeats_without_global_side_effects(make):
    X, y = _sequences()
    torch.manual_seed(123)
    state = torch.random.get_rng_state()
    threads = torch.get_num_threads()
    a = make(random_state=7).fit(X, y).predict(X)
    assert torch.equal(torch.random.get_rng_state(), state)
    assert torch.get_num_threads() == threads
    b = make(random_state=7).fit(X, y).predict(X)
    c = make(random_state=8).fit(X, y).predict(X)
    assert_array_equal(a, b)
    assert not np.allclose(a, c)
    assert a.dtype == np.float64


@pytest.mark.parametrize("make", [_small_linear, _small_temporal])
def test_lifter_joblib_round_trip_in_fresh_process(make, tmp_path):
    X, y = _sequences()
    lifter = make().fit(X, y)
    path = tmp_path / "lifter.joblib"
    joblib.dump(lifter, path)
    np.save(tmp_path / "X.npy", X)
    code = textwrap.dedent(
        """
        import joblib, numpy as np
        lifter = joblib.load("lifter.joblib")
        np.save("pred.npy", lifter.predict(np.load("X.npy")))
        """
    )
    env = {"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin"}
    subprocess.run([sys.executable, "-c", code], check=True, env=env, cwd=tmp_path, timeout=120)
    assert_array_equal(np.load(tmp_path / "pred.npy"), lifter.predict(X))


def test_lifter_pickled_for_cuda_loads_on_cpu():
    # Without a GPU, simulate a net fitted on CUDA: skorch stores the device and maps the
    # weights with torch.load(map_location=...) on unpickling, falling back to the CPU.
    if torch.cuda.is_available():
        pytest.skip("simulates a machine without CUDA; see test_lifter_fitted_on_cuda_*")
    X, y = _sequences()
    lifter = _small_temporal().fit(X, y)
    expected = lifter.predict(X)
    lifter.net_.device = "cuda"
    blob = pickle.dumps(lifter)
    with pytest.warns(DeviceWarning, match="(?i)cuda"):
        loaded = pickle.loads(blob)
    assert torch.device(loaded.net_.device).type == "cpu"
    assert all(p.device.type == "cpu" for p in loaded.net_.module_.parameters())
    assert_array_equal(loaded.predict(X), expected)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_lifter_fitted_on_cuda_predicts_on_cpu_in_fresh_process(tmp_path):
    X, y = _sequences()
    lifter = _small_temporal(device="cuda").fit(X, y)
    path = tmp_path / "lifter.joblib"
    joblib.dump(lifter, path)
    np.save(tmp_path / "X.npy", X)
    code = (
        f"import joblib, numpy as np, warnings; warnings.simplefilter('ignore');"
        f"m = joblib.load({str(path)!r}); assert str(m.net_.device) == 'cpu';"
        f"np.save({str(tmp_path / 'p.npy')!r}, m.predict(np.load({str(tmp_path / 'X.npy')!r})))"
    )
    env = {"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin", "CUDA_VISIBLE_DEVICES": ""}
    subprocess.run([sys.executable, "-c", code], check=True, env=env, timeout=120)
    assert_allclose(np.load(tmp_path / "p.npy"), lifter.predict(X), rtol=1e-4, atol=1e-5)


def test_temporal_n_params_at_paper_size():
    # 8 keypoints (x, y) -> 8 depths, 1024 channels, window 243: 16.85 M parameters.
    rng = np.random.default_rng(0)
    X, y = rng.normal(size=(8, 16)), rng.normal(size=(8, 8))
    lifter = TemporalConvLifter(window=243, max_epochs=1, batch_size=8, num_threads=1)
    lifter.fit(X, y)
    assert lifter.filter_widths_ == (3, 3, 3, 3, 3)
    assert lifter.n_params_ == 16_853_000
    assert lifter.n_params_ == sum(p.numel() for p in lifter.net_.module_.parameters())


def test_linear_n_params_formula():
    X, y = _sequences()
    lifter = _small_linear(hidden_size=32, n_blocks=2).fit(X, y)
    h, n_in, n_out = 32, X.shape[1], y.shape[1]
    expected = (n_in + 1) * h + 2 * h + 4 * (h * h + 3 * h) + (h + 1) * n_out
    assert lifter.n_params_ == expected


def test_lifters_on_real_mouse_learn_and_temporal_beats_linear():
    # Bundled real mouse (github.com/talmolab/stac-mjx, BSD-3-Clause).  Bottom view: (x, y) of
    # 8 keypoints, each frame centred on its mean x, y -> their heights z.  The paper's
    # protocol in small: chunks of 150 frames assigned at random to train or test; each chunk
    # is a sequence (groups), so no test frame sees a training frame as context.
    mouse = load_mouse3d()
    keypoints = ["Nose", "Ear_R", "Ear_L", "Neck", "Spine", "Tail_0", "Forepaw_L", "Forepaw_R"]
    poses = mouse.poses[:, [mouse.keypoints.index(k) for k in keypoints]]
    xy = poses[:, :, :2] - poses[:, :, :2].mean(axis=1, keepdims=True)
    X, z = xy.reshape(len(poses), -1), poses[:, :, 2]
    chunk = np.arange(len(X)) // 150
    test = np.isin(chunk, np.random.default_rng(0).choice(chunk.max() + 1, 6, replace=False))
    train = ~test
    mean_error = np.abs(z[test] - z[train].mean(axis=0)).mean()

    def test_error(lifter):
        with sklearn.config_context(enable_metadata_routing=True):
            lifter.set_fit_request(groups=True).set_predict_request(groups=True)
            model = TransformedTargetRegressor(
                make_pipeline(StandardScaler(), lifter), transformer=StandardScaler()
            )
            model.fit(X[train], z[train], groups=chunk[train])
            return np.abs(model.predict(X[test], groups=chunk[test]) - z[test]).mean()

    # Seeds 0-5 give 0.62-0.67 (linear) and 0.57-0.60 (temporal) of the mean predictor's error
    # (without egocentric alignment the heading is left for the models to untangle).
    common = dict(max_epochs=25, batch_size=64, num_threads=1, random_state=0)
    linear = test_error(LinearLifter(hidden_size=128, **common))
    temporal = test_error(TemporalConvLifter(window=27, channels=64, **common))
    assert linear < 0.8 * mean_error
    assert temporal < 0.7 * mean_error
    assert temporal < linear


# ------------------------------------------------------------------ targets, history, options
@pytest.mark.parametrize("make", [_small_linear, _small_temporal])
def test_lifter_1d_target_gives_1d_prediction(make):
    X, y = _sequences()
    pred = make().fit(X, y[:, 0]).predict(X)
    assert pred.shape == (len(X),)


@pytest.mark.parametrize(("coords", "n_dims"), [(["z"], 1), (["x", "y", "z"], 3), (["x", "z"], 2)])
def test_lifter_infers_n_dims_target_from_column_names(coords, n_dims):
    X, _ = _sequences()
    names = make_feature_names(["nose", "ear_left"], coords)
    y = pd.DataFrame(np.random.default_rng(0).normal(size=(len(X), len(names))), columns=names)
    lifter = _small_linear().fit(X, y)
    assert lifter.n_dims_target_ == n_dims
    assert lifter.net_.criterion_.n_dims == n_dims
    assert _small_linear().fit(X, y.to_numpy()).n_dims_target_ == 1
    assert _small_linear(n_dims_target=len(coords)).fit(X, y.to_numpy()).n_dims_target_ == n_dims


@pytest.mark.parametrize("make", [_small_linear, _small_temporal])
def test_lifter_history_records_loss_lr_and_bn_momentum(make):
    X, y = _sequences()
    lifter = make(max_epochs=4, lr=1e-3, lr_decay=0.5, bn_momentum=(0.1, 0.001)).fit(X, y)
    history = lifter.net_.history
    assert len(history) == 4
    assert np.isfinite(history[:, "train_loss"]).all()
    assert_allclose(history[:, "event_lr"], [1e-3 * 0.5**k for k in range(4)])  # lr of each epoch
    assert_allclose(history[:, "bn_momentum"], [0.1 * 0.01 ** (e / 4) for e in range(4)])
    bns = [m for m in lifter.net_.module_.modules() if isinstance(m, torch.nn.BatchNorm1d)]
    assert all(bn.momentum == pytest.approx(0.1 * 0.01**0.75) for bn in bns)


def test_lifter_training_loss_decreases():
    X, y = _sequences()
    lifter = _small_temporal(max_epochs=15, dropout=0.0).fit(X, y)
    loss = lifter.net_.history[:, "train_loss"]
    assert loss[-1] < 0.6 * loss[0]


def test_lifter_early_stopping_holds_out_validation_frames():
    X, y = _sequences()
    lifter = _small_linear(
        early_stopping=True, validation_fraction=0.2, n_iter_no_change=2, max_epochs=30
    ).fit(X, y)
    history = lifter.net_.history
    assert "valid_loss" in history[-1]
    assert len(history) <= 30
    batch_sizes = [b["train_batch_size"] for b in history[0, "batches"] if "train_batch_size" in b]
    assert sum(batch_sizes) == (240 - 48) // 32 * 32


def test_lifter_verbose_shows_an_epoch_bar_and_verbose_2_the_table(capsys, monkeypatch):
    monkeypatch.setattr(sklift.nn._base, "_PROGRESS_DELAY", 0)  # tests/test_fit_progress.py
    X, y = _sequences()
    model = _small_linear(verbose=1).fit(X, y)
    captured = capsys.readouterr()
    epochs = model.get_params()["max_epochs"]
    assert f"{epochs}/{epochs}" in captured.err and "train_loss=" in captured.err  # tqdm, ETA
    assert captured.out == ""
    _small_linear(verbose=2).fit(X, y)
    assert "train_loss" in capsys.readouterr().out  # skorch's table of the losses
    _small_linear(verbose=0).fit(X, y)
    assert capsys.readouterr() == ("", "")


class _EpochCounter(Callback):
    def __init__(self):
        self.epochs = 0

    def on_epoch_end(self, net, **kwargs):
        self.epochs += 1


def test_lifter_passes_user_callbacks_without_mutating_them():
    X, y = _sequences()
    counter = _EpochCounter()
    lifter = _small_linear(max_epochs=3, callbacks=[("count", counter)]).fit(X, y)
    assert counter.epochs == 0
    assert dict(lifter.net_.callbacks_)["count"].epochs == 3


def test_lifter_drops_a_last_batch_of_one_row():
    X, y = _sequences(n=65)  # 2 batches of 32 and one of 1: batch norm cannot train on 1 row
    _small_linear().fit(X, y)
    _small_temporal().fit(X, y)


# ------------------------------------------------------------------ windows
def test_window_factorisation():
    assert _widths_for_window(135) == (3, 3, 3, 5)
    assert _widths_for_window(243) == (3, 3, 3, 3, 3)
    assert _widths_for_window(27) == (3, 3, 3)
    assert _widths_for_window(81) == (3, 3, 3, 3)
    assert _widths_for_window(9) == (3, 3)
    assert _widths_for_window(3) == (3,)
    assert _widths_for_window(1) == (1,)
    assert _widths_for_window(75) == (3, 5, 5)


def test_temporal_default_window_is_135():
    assert TemporalConvLifter()._resolve_widths() == (3, 3, 3, 5)
    assert TemporalConvLifter(filter_widths=(3, 3))._resolve_widths() == (3, 3)
    assert TemporalConvLifter(window=9, filter_widths=[3, 3])._resolve_widths() == (3, 3)


@pytest.mark.parametrize(
    ("params", "match"),
    [
        ({"window": 28}, "window must be odd"),
        ({"window": 9, "filter_widths": (3, 5)}, "disagree"),
        ({"window": 11 * 3}, "factor above 7"),
        ({"filter_widths": (3, 4)}, "positive odd integers"),
        ({"filter_widths": ()}, "positive odd integers"),
    ],
)
def test_temporal_rejects_bad_windows(params, match):
    X, y = _sequences(n=40)
    with pytest.raises(ValueError, match=match):
        _small_temporal(**{"window": None, **params}).fit(X, y)


def test_temporal_window_longer_than_every_sequence_works():
    X, y = _sequences(n=60)
    groups = np.repeat(np.arange(6), 10)
    lifter = _small_temporal(window=27).fit(X, y, groups=groups)
    pred = lifter.predict(X, groups=groups)
    assert pred.shape == y.shape and np.isfinite(pred).all()
    assert lifter.predict(X[:1]).shape == (1, y.shape[1])


# ------------------------------------------------------------------ bad input
@pytest.mark.parametrize("make", [_small_linear, _small_temporal])
@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_lifter_rejects_non_finite_frames(make, bad):
    X, y = _sequences()
    X_bad = X.copy()
    X_bad[[5, 17], 1] = bad
    with pytest.raises(ValueError, match=r"NaN or inf in 2 frame\(s\), first at rows \[5, 17\]"):
        make().fit(X_bad, y)
    lifter = make().fit(X, y)
    with pytest.raises(ValueError, match=r"first at rows \[5, 17\]"):
        lifter.predict(X_bad)
    assert np.isnan(X_bad[5, 1]) or np.isinf(X_bad[5, 1])  # input unchanged


@pytest.mark.parametrize("make", [_small_linear, _small_temporal])
def test_lifter_rejects_groups_of_wrong_length(make):
    X, y = _sequences()
    with pytest.raises(ValueError, match=r"one sequence id per row: expected shape \(240,\)"):
        make().fit(X, y, groups=np.zeros(10))
    lifter = make().fit(X, y)
    with pytest.raises(ValueError, match="one sequence id per row"):
        lifter.predict(X, groups=np.zeros(239))


@pytest.mark.parametrize("make", [_small_linear, _small_temporal])
def test_lifter_rejects_bad_shapes(make):
    X, y = _sequences()
    with pytest.raises(ValueError, match="not a multiple of n_dims_target=2"):
        make(n_dims_target=2).fit(X, y)  # 3 target columns
    lifter = make().fit(X, y)
    with pytest.raises(ValueError, match="features"):
        lifter.predict(X[:, :-1])
    with pytest.raises(ValueError, match="inconsistent numbers of samples"):
        make().fit(X, y[:-1])


@pytest.mark.parametrize(
    ("params", "match"),
    [
        ({"bn_momentum": (0.1,)}, "bn_momentum must be"),
        ({"bn_momentum": (0.1, 0.0)}, "bn_momentum must be"),
        ({"device": "gpu-please"}, "device must be"),
        ({"dropout": 1.0}, "dropout"),
        ({"batch_size": 1}, "batch_size"),
    ],
)
def test_lifter_rejects_bad_params(params, match):
    X, y = _sequences(n=40)
    with pytest.raises(ValueError, match=match):
        _small_linear(**params).fit(X, y)


def test_lifter_does_not_warn_on_read_only_input():
    X, y = _sequences()
    X.setflags(write=False)
    y.setflags(write=False)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warnings.simplefilter("ignore", ConvergenceWarning)  # 2 epochs: not converged
        _small_temporal().fit(X, y).predict(X)


# ------------------------------------------------------------------ missing keypoints
@pytest.mark.parametrize("make", [_small_linear, _small_temporal], ids=["linear", "temporal"])
def test_lifters_mask_missing_keypoints_with_a_visibility_channel(make):
    X, y = _sequences()
    rng = np.random.default_rng(1)
    V = X.reshape(len(X), -1, 2).copy()
    V[rng.random(V.shape[:2]) < 0.25] = np.nan  # a keypoint is missing as a whole
    Xn = V.reshape(len(X), -1)
    with pytest.raises(ValueError, match="missing='mask'"):
        make().fit(Xn, y)
    model = make(missing="mask").fit(Xn, y)
    n_inputs = model.net_.get_params()["module__n_inputs"]
    assert n_inputs == X.shape[1] + X.shape[1] // 2  # coords + visibility
    pred = model.predict(Xn)
    assert pred.shape == y.shape and np.isfinite(pred).all()
    # Seeded fits repeat; a keypoint with one NaN coordinate is missing as a whole.
    assert_array_equal(pred, make(missing="mask").fit(Xn, y).predict(Xn))
    half = Xn.copy()
    half[:, 1::2] = np.where(np.isnan(Xn[:, ::2]), 7.0, Xn[:, 1::2])  # y seen, x missing
    assert_array_equal(model.predict(half), pred)
    with pytest.raises(ValueError, match="inf"):
        model.predict(np.where(np.isnan(Xn), np.inf, Xn))


def test_lifters_ignore_nan_targets_and_reject_all_nan():
    X, y = _sequences()
    yn = y.copy()
    yn[::3, 0] = np.nan  # a partly labelled frame still trains
    model = _small_linear().fit(X, yn)
    assert np.isfinite(model.net_.history[-1, "train_loss"])
    # The NaN targets are left out of the loss: no NaN reaches the weights.
    assert all(torch.isfinite(p).all() for p in model.net_.module_.parameters())
    with pytest.raises(ValueError, match="Input y contains NaN"):
        _small_linear().fit(X, np.full_like(y, np.nan))
    with pytest.raises(ValueError, match="Input y contains infinity"):
        _small_linear().fit(X, np.where(yn > 0, np.inf, y))


def test_mpjpe_loss_ignores_nan_targets():
    from sklift.nn import MPJPELoss

    pred = torch.zeros(2, 6)
    true = torch.tensor([[3.0, 4.0, 0.0, float("nan"), 0.0, 0.0], [0.0, 0.0, 1.0, 0.0, 0.0, 2.0]])
    loss = MPJPELoss(n_dims=3, ignore_nan=True)(pred, true)
    assert float(loss) == pytest.approx((5.0 + 1.0 + 2.0) / 3)
    true = torch.tensor([[1.0, float("nan"), 3.0]])
    depth = MPJPELoss(n_dims=1, ignore_nan=True)(torch.zeros(1, 3), true)
    assert float(depth) == pytest.approx(2.0)


@pytest.mark.parametrize("length", [1, 4])
def test_keypoint_dropout_hides_keypoints_reproducibly(length):
    X, y = _sequences()
    with pytest.raises(ValueError, match="needs missing='mask'"):
        _small_temporal(keypoint_dropout=0.3).fit(X, y)
    a = _small_temporal(missing="mask", keypoint_dropout=0.3, occlusion_length=length).fit(X, y)
    b = _small_temporal(missing="mask", keypoint_dropout=0.3, occlusion_length=length).fit(X, y)
    assert_array_equal(a.predict(X), b.predict(X))  # seeded by random_state
    plain = _small_temporal(missing="mask").fit(X, y)
    assert not np.array_equal(a.predict(X), plain.predict(X))


def test_occlusion_hides_whole_keypoints_in_runs():
    from sklift.nn._data import _Occlusion

    torch.manual_seed(0)
    x = torch.ones(500, 9, 3 * 2 + 3)  # windows of 9 frames, 3 keypoints of 2 coords + vis
    out = _Occlusion(3, 2, p=0.5, length=4)(x)
    vis = out[..., 6:]
    coords = out[..., :6].reshape(500, 9, 3, 2)
    assert torch.equal(coords[..., 0], vis) and torch.equal(coords[..., 1], vis)
    hidden = (vis == 0).sum(dim=1)  # frames hidden per window and keypoint
    assert int(hidden.max()) <= 4 and 0.2 < float((hidden > 0).float().mean()) < 0.6
    # A hidden run is contiguous: the visibility changes at most twice along the window.
    changes = (vis[:, 1:] != vis[:, :-1]).sum(dim=1)
    assert int(changes.max()) <= 2


@pytest.mark.parametrize("make", [_small_linear, _small_temporal])
def test_lifter_names_a_text_cell_in_x_or_y(make):
    # pandas raised "could not convert string to float: 'n/a'" from deep inside.
    X, y = _sequences(n=40)
    X = pd.DataFrame(X, columns=make_feature_names(["a", "b", "c"], ["x", "y"]))
    y = pd.DataFrame(y, columns=["a_z", "b_z", "c_z"])
    X_bad, y_bad = X.astype(object), y.astype(object)
    X_bad.iloc[7, 3] = "n/a"
    y_bad.iloc[9, 2] = "abc"
    name = make().__class__.__name__
    with pytest.raises(ValueError, match=rf"{name}: X: column 'b_y' holds 'n/a' at row 7"):
        make().fit(X_bad, y)
    with pytest.raises(ValueError, match=rf"{name}: y: column 'c_z' holds 'abc' at row 9"):
        make().fit(X, y_bad)
    lifter = make().fit(X, y)
    with pytest.raises(ValueError, match=r"column 'b_y' holds 'n/a' at row 7"):
        lifter.predict(X_bad)
    with pytest.raises(ValueError, match=r"column 'c_z' holds 'abc' at row 9"):
        lifter.score(X, y_bad)
    assert X_bad.iloc[7, 3] == "n/a" and y_bad.iloc[9, 2] == "abc"  # inputs unchanged
