"""What a lifter's fit tells its user: a delayed progress bar, and a warning when not converged."""

import pickle
import warnings

import numpy as np
import pytest
from _lifters_common import _sequences, _small_linear, _small_temporal
from numpy.testing import assert_allclose
from sklearn.base import clone
from sklearn.exceptions import ConvergenceWarning
from skorch.callbacks import Callback
from tqdm.auto import tqdm

import sklift.nn._base as base
import sklift.nn._callbacks as callbacks
from sklift.datasets import load_mouse3d
from sklift.lifting import ViewLifter, view_coordinates
from sklift.nn._callbacks import EpochProgressBar
from sklift.utils import load_model, make_feature_names, save_model


@pytest.fixture
def no_delay(monkeypatch):
    """Show the bar from the first epoch (the lifters wait 5 s of fitting by default)."""
    monkeypatch.setattr(base, "_PROGRESS_DELAY", 0)


def _quietly(model, X, y):
    """Fit with no ConvergenceWarning shown: the tests of the bar train a few epochs only."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        return model.fit(X, y)


# ----------------------------------------------------------------------------- the bar
@pytest.mark.parametrize("make", [_small_linear, _small_temporal], ids=["linear", "temporal"])
def test_fit_shows_an_epoch_bar_by_default_once_the_delay_has_passed(make, no_delay, capsys):
    X, y = _sequences()
    model = make(max_epochs=3)
    assert model.get_params()["verbose"] == 1
    _quietly(model, X, y)
    out, err = capsys.readouterr()
    assert out == ""
    assert f"{type(model).__name__}: 100%" in err and "3/3 [" in err  # epochs done / total
    assert "epoch/s" in err and "<00:00" in err  # the pace and the time left
    last = err.split("\r")[-1]
    assert f"train_loss={model.net_.history[-1, 'train_loss']:.4g}" in last


def test_fit_shows_nothing_before_the_delay(monkeypatch, capsys):
    monkeypatch.setattr(base, "_PROGRESS_DELAY", 1e6)
    X, y = _sequences()
    _quietly(_small_linear(max_epochs=3), X, y)
    assert capsys.readouterr() == ("", "")


def test_verbose_0_prints_nothing(no_delay, capsys):
    X, y = _sequences()
    _quietly(_small_linear(max_epochs=3, verbose=0), X, y)
    _quietly(_small_linear(max_epochs=30, verbose=0, early_stopping=True), X, y)
    assert capsys.readouterr() == ("", "")


def test_verbose_2_prints_skorch_table_instead_of_the_bar(no_delay, capsys):
    X, y = _sequences()
    _quietly(_small_linear(max_epochs=3, verbose=2), X, y)
    out, err = capsys.readouterr()
    assert "epoch" in out and "train_loss" in out and "dur" in out
    assert "LinearLifter:" not in err


def test_the_bar_shows_the_validation_loss_and_closes_when_early_stopping_ends_the_fit(
    no_delay, capsys
):
    X, _ = _sequences()
    y = np.random.default_rng(0).normal(size=(len(X), 3))  # nothing to learn
    model = _small_linear(max_epochs=50, lr=1e-2, early_stopping=True, n_iter_no_change=1)
    with warnings.catch_warnings():
        warnings.simplefilter("error", ConvergenceWarning)  # an early stop is not judged
        model.fit(X, y)
    n = len(model.net_.history)
    assert n < 50
    out, err = capsys.readouterr()
    assert out == ""  # early stopping's message is left to verbose >= 2
    last = err.split("\r")[-1]
    assert f"{n}/50 [" in last and "valid_loss=" in last and ", stopped]" in last
    assert "epoch_progress" in dict(model.net_.callbacks_)


class _Fail(Callback):
    def on_epoch_end(self, net, **kwargs):
        if len(net.history) == 2:
            raise RuntimeError("a failure in the second epoch")


def test_a_fit_that_raises_leaves_no_bar_open(no_delay, capsys):
    X, y = _sequences()
    open_bars = len(tqdm._instances)
    with pytest.raises(RuntimeError, match="second epoch"):
        _small_linear(max_epochs=5, callbacks=[_Fail()]).fit(X, y)
    assert len(tqdm._instances) == open_bars
    model = _quietly(_small_linear(max_epochs=3), X, y)  # the next fit draws its own bar
    assert "3/3 [" in capsys.readouterr().err and len(model.net_.history) == 3


def test_no_bar_in_a_worker_process(no_delay, monkeypatch, capsys):
    # joblib's workers (loky, multiprocessing) have a parent process; their bars would
    # overwrite one another on the same terminal line.
    monkeypatch.setattr(callbacks.multiprocessing, "parent_process", lambda: object())
    X, y = _sequences()
    _quietly(_small_linear(max_epochs=3), X, y)
    assert capsys.readouterr() == ("", "")


def test_view_lifter_fit_shows_its_lifter_bar(no_delay, capsys):
    keypoints = ["Nose", "Ear_L", "Ear_R", "Tail_0"]
    Y3d = load_mouse3d(return_X=True, as_frame=True).X
    Y3d = Y3d[list(make_feature_names(keypoints, ["x", "y", "z"]))].iloc[:200]
    X2d = view_coordinates(Y3d, "xy", nose=0, tail=3)
    model = ViewLifter("xy", _small_linear(hidden_size=16, max_epochs=3), nose=0, tail=3)
    _quietly(model, X2d, Y3d)
    assert "LinearLifter: 100%" in capsys.readouterr().err


def test_a_fitted_model_with_its_bar_pickles_clones_and_saves(no_delay, tmp_path):
    X, y = _sequences()
    model = _quietly(_small_temporal(max_epochs=3), X, y)
    bar = dict(model.net_.callbacks_)["epoch_progress"]
    assert isinstance(bar, EpochProgressBar) and not hasattr(bar, "bar_")  # no open stream
    again = pickle.loads(pickle.dumps(model))
    assert_allclose(again.predict(X), model.predict(X), rtol=1e-6, atol=1e-6)
    assert clone(model).get_params()["verbose"] == 1
    save_model(model, tmp_path / "lifter.skops")
    loaded = load_model(tmp_path / "lifter.skops")
    assert_allclose(loaded.predict(X), model.predict(X), rtol=1e-6, atol=1e-6)


def test_epoch_bar_pickles_while_open():
    class Net:
        max_epochs = 4

    bar = EpochProgressBar("fit", delay=1e6)
    bar.on_train_begin(Net())
    try:
        copy = pickle.loads(pickle.dumps(bar))
    finally:
        bar.close()
    assert copy.desc == "fit" and copy.delay == 1e6 and not hasattr(copy, "bar_")


# ----------------------------------------------------------------------------- convergence
@pytest.mark.parametrize("make", [_small_linear, _small_temporal], ids=["linear", "temporal"])
def test_an_under_trained_fit_warns_to_raise_max_epochs(make):
    X, y = _sequences()
    with pytest.warns(ConvergenceWarning) as record:
        model = make(max_epochs=5, verbose=0).fit(X, y)
    assert len(record) == 1 and record[0].filename == __file__  # reported at the caller
    message = str(record[0].message)
    assert f"{type(model).__name__} has not converged in max_epochs=5 epochs" in message
    assert "Raise max_epochs (e.g. max_epochs=10)" in message
    losses = model.net_.history[:, "train_loss"]
    assert f"({losses[-2]:.4g} -> {losses[-1]:.4g})" in message


def test_a_converged_fit_does_not_warn():
    X, y = _sequences(n=120)
    model = _small_linear(max_epochs=80, lr=3e-3, lr_decay=0.9, verbose=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error", ConvergenceWarning)
        model.fit(X, y)
    assert len(model.net_.history) == 80


@pytest.mark.parametrize(
    ("losses", "expected"),
    [
        ([1.0], None),  # one epoch: no trend
        ([1.0, 0.9], (1, 1.0, 0.9, 0.1)),  # k = 1 of 2 epochs
        ([4.0, 3.0, 2.0, 1.5, 1.2, 1.0, 0.9, 0.8, 0.7, 0.6], (2, 0.8, 0.6, 0.125)),  # k = 2 of 10
        ([1.0, 0.0, 0.0], None),  # a loss of 0: nothing to compare with
        ([1.0, np.nan, np.nan], None),  # a diverged fit is another matter
    ],
)
def test_convergence_rule_compares_the_loss_over_the_last_fifth_of_the_epochs(losses, expected):
    found = base._tail_decrease(losses)
    if expected is None:
        assert found is None
    else:
        assert found[:3] == expected[:3] and found[3] == pytest.approx(expected[3])


def test_convergence_rule_threshold_is_2_percent_per_epoch():
    # 10 epochs, k = 2: a fall of 3.9 % over the last 2 epochs is 1.95 % per epoch.
    flat = [1.0] * 8 + [1.0, 0.961]
    steep = [1.0] * 8 + [1.0, 0.959]

    class Lifter:
        max_epochs = 10

    def warns(losses):
        history = [{"train_loss": v} for v in losses]
        with warnings.catch_warnings(record=True) as record:
            warnings.simplefilter("always")
            base._warn_if_not_converged(Lifter(), history)
        return [r.category for r in record]

    assert warns(flat) == [] and warns(steep) == [ConvergenceWarning]
    Lifter.max_epochs = 11  # fewer epochs ran than max_epochs: stopped early, not judged
    assert warns(steep) == []
