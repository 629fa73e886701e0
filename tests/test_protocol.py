import numpy as np
import pandas as pd
import pytest
from numpy.testing import assert_allclose, assert_array_equal
from sklearn.base import clone
from sklearn.compose import TransformedTargetRegressor
from sklearn.pipeline import Pipeline

from sklift.datasets import load_mouse3d
from sklift.model_selection import (
    PAPER_TABLE,
    PRESETS,
    ChunkShuffleSplit,
    ScenarioResult,
    ScenarioSettings,
    evaluate_scenarios,
    make_lifter,
    make_lifting_data,
    window_sweep,
)
from sklift.model_selection._scenarios import protocol_requirements
from sklift.nn import LinearLifter, TemporalConvLifter
from sklift.preprocessing import PoseScaler, rotation_matrix

KEYPOINTS = ["Nose", "Ear_L", "Ear_R", "Tail_0"]


@pytest.fixture(scope="module")
def mouse():
    data = load_mouse3d()
    return data.poses[:240], data.keypoints


@pytest.fixture(scope="module")
def lifting(mouse):
    poses, keypoints = mouse
    return make_lifting_data(poses, keypoints, select=KEYPOINTS)


def _toy_poses(rng, n=50):
    """Nose, an ear and a tail base, heading and position random per frame."""
    heading = rng.uniform(-np.pi, np.pi, n)
    centre = rng.uniform(-100, 100, (n, 2))
    body = np.array([[40.0, 0.0, 20.0], [25.0, 10.0, 30.0], [-40.0, 0.0, 10.0]])
    c, s = np.cos(heading), np.sin(heading)
    R = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)  # (n, 2, 2)
    poses = np.empty((n, 3, 3))
    poses[..., :2] = np.einsum("nij,kj->nki", R, body[:, :2]) + centre[:, None]
    poses[..., 2] = body[:, 2] + rng.normal(scale=5, size=(n, 3))
    return poses, body


# ---------------------------------------------------------------------- make_lifting_data
def test_make_lifting_data_aligns_then_splits_the_view():
    rng = np.random.default_rng(0)
    poses, body = _toy_poses(rng)
    X, y = make_lifting_data(poses, ["nose", "ear", "tailbase"], scenario="xy")
    assert list(X.columns) == ["nose_x", "nose_y", "ear_x", "ear_y", "tailbase_x", "tailbase_y"]
    assert list(y.columns) == ["nose_z", "ear_z", "tailbase_z"]
    # every frame is the body in its own (egocentric) frame: heading +x, midpoint at 0
    expected_xy = body[:, :2] - (body[0, :2] + body[2, :2]) / 2
    assert_allclose(X.to_numpy(), np.tile(expected_xy.ravel(), (len(X), 1)), atol=1e-9)
    assert_allclose(y.to_numpy(), poses[..., 2])


@pytest.mark.parametrize(
    ("scenario", "inputs", "target"),
    [("xy", "xy", "z"), ("xz", "xz", "y"), ("zy", "zy", "x"), ("xz45", "xz", "y")],
)
def test_make_lifting_data_scenarios(scenario, inputs, target):
    rng = np.random.default_rng(1)
    poses, _ = _toy_poses(rng, n=10)
    names = ["nose", "ear", "tailbase"]
    X, y = make_lifting_data(poses, names, scenario=scenario)
    assert list(X.columns[:2]) == [f"nose_{inputs[0]}", f"nose_{inputs[1]}"]
    assert list(y.columns) == [f"{k}_{target}" for k in names]
    aligned, _ = make_lifting_data(poses, names, scenario="xy")
    z = make_lifting_data(poses, names, scenario="xy")[1].to_numpy()
    P = np.concatenate([aligned.to_numpy().reshape(10, 3, 2), z[..., None]], axis=2)
    if scenario == "xz45":
        P = P @ rotation_matrix(45, "x").T
    axes = {"x": 0, "y": 1, "z": 2}
    assert_allclose(y.to_numpy(), P[..., axes[target]], atol=1e-9)
    assert_allclose(X["ear_" + inputs[1]], P[:, 1, axes[inputs[1]]], atol=1e-9)


@pytest.mark.parametrize(
    ("names", "nose", "tail"),
    [
        (["Nose", "Ear_L", "Tail_0"], "Nose", "Tail_0"),
        (["snout", "ear", "tail_base"], "snout", "tail_base"),
        (["NOSE", "ear", "TailBase"], "NOSE", "TailBase"),
    ],
)
def test_make_lifting_data_finds_nose_and_tail(names, nose, tail):
    poses, _ = _toy_poses(np.random.default_rng(2), n=5)
    X, _ = make_lifting_data(poses, names)
    X2, _ = make_lifting_data(poses, names, nose=nose, tail=tail)
    pd.testing.assert_frame_equal(X, X2)
    assert_allclose(X[f"{nose}_y"], 0.0, atol=1e-9)


def test_make_lifting_data_clear_errors():
    poses, _ = _toy_poses(np.random.default_rng(3), n=5)
    with pytest.raises(ValueError, match="could not find the nose keypoint.*Pass nose="):
        make_lifting_data(poses, ["head", "ear", "tailbase"])
    with pytest.raises(ValueError, match="could not find the tail keypoint"):
        make_lifting_data(poses, ["nose", "ear", "rump"])
    with pytest.raises(ValueError, match="Unknown keypoint"):
        make_lifting_data(poses, ["nose", "ear", "tailbase"], select=["nose", "paw"])
    with pytest.raises(ValueError, match="view must be"):
        make_lifting_data(poses, ["nose", "ear", "tailbase"], scenario="xx")


def test_make_lifting_data_select_dataframe_and_real_mouse(mouse):
    poses, keypoints = mouse
    X, y = make_lifting_data(poses, keypoints, scenario="xz", select=["Tail_0", "Nose"])
    assert list(X.columns) == ["Tail_0_x", "Tail_0_z", "Nose_x", "Nose_z"]
    assert list(y.columns) == ["Tail_0_y", "Nose_y"]
    # the alignment puts the nose on +x and the tail base on -x, both on y = 0
    assert (X["Nose_x"] > 0).all() and (X["Tail_0_x"] < 0).all()
    assert_allclose(y.to_numpy(), 0.0, atol=1e-9)
    # a DataFrame names its keypoints and keeps its index
    flat = pd.DataFrame(
        poses.reshape(len(poses), -1),
        columns=[f"{k}_{c}" for k in keypoints for c in "xyz"],
        index=np.arange(len(poses)) + 1000,
    )
    Xd, yd = make_lifting_data(flat, scenario="xz", select=["Tail_0", "Nose"])
    assert_array_equal(Xd.index, flat.index)
    assert_allclose(Xd.to_numpy(), X.to_numpy())


# ---------------------------------------------------------------------------- make_lifter
@pytest.mark.parametrize("preset", sorted(PRESETS))
@pytest.mark.parametrize("model", ["linear", "temporal"])
def test_make_lifter_presets_build_the_standard_pipeline(preset, model):
    est = make_lifter(model, preset=preset, random_state=0)
    assert isinstance(est, TransformedTargetRegressor)
    assert isinstance(est.transformer, PoseScaler)
    assert isinstance(est.regressor, Pipeline)
    assert [name for name, _ in est.regressor.steps] == ["scale", "lift"]
    lifter = est.regressor[-1]
    assert isinstance(lifter, TemporalConvLifter if model == "temporal" else LinearLifter)
    params = est.get_params()
    for key, value in PRESETS[preset][model].items():
        assert params[f"regressor__lift__{key}"] == value
    assert params["regressor__lift__n_dims_target"] == 1
    assert params["regressor__lift__random_state"] == 0
    cloned = clone(est)
    assert cloned.get_params()["regressor__lift__max_epochs"] == lifter.max_epochs


def test_make_lifter_paper_preset_is_the_papers():
    temporal = make_lifter("temporal", preset="paper").regressor[-1]
    linear = make_lifter("linear", preset="paper").regressor[-1]
    assert (temporal.window, temporal.channels, temporal.max_epochs) == (135, 1024, 150)
    assert (linear.hidden_size, linear.max_epochs) == (1024, 150)
    for lifter in (temporal, linear):
        assert (lifter.lr, lifter.lr_decay, lifter.dropout) == (1e-3, 0.95, 0.25)


@pytest.mark.parametrize("model", ["linear", "temporal"])
def test_make_lifter_small_fits_tiny_data_in_mm(lifting, model):
    X, y = lifting
    est = make_lifter(model, preset="small", random_state=0).fit(X, y)
    pred = est.predict(X)
    assert pred.shape == y.shape
    # predictions come back in the targets' units (mm), not z-units
    assert abs(pred.mean() - y.to_numpy().mean()) < 3 * y.to_numpy().std()
    again = make_lifter(model, preset="small", random_state=0).fit(X, y).predict(X)
    assert_allclose(pred, again)


def test_make_lifter_overrides_and_errors():
    est = make_lifter("temporal", preset="small", window=27, channels=8)
    assert est.regressor[-1].window == 27
    assert est.regressor[-1].channels == 8
    with pytest.raises(ValueError, match="temporal model only"):
        make_lifter("linear", window=27)
    with pytest.raises(ValueError, match="preset must be one of"):
        make_lifter("linear", preset="huge")
    with pytest.raises(ValueError, match="model must be one of"):
        make_lifter("transformer")


# --------------------------------------------------------------------- evaluate_scenarios
@pytest.fixture(scope="module")
def scenario_result(mouse):
    poses, keypoints = mouse
    return evaluate_scenarios(
        poses, keypoints, scenarios=("xy", "xz45"), preset="small", select=KEYPOINTS
    )


def test_evaluate_scenarios_table_shape(scenario_result):
    result = scenario_result
    assert isinstance(result, ScenarioResult)
    # 2 scenarios x 2 models x 2 splits (the small preset)
    assert len(result.splits) == 8
    cols = {"train_loss_z", "train_error_z", "test_error_z", "train_error", "test_error"}
    assert cols <= set(result.splits.columns)
    assert np.isfinite(result.splits[sorted(cols)].to_numpy()).all()
    table = result.table()
    assert table.shape == (2, 4)
    assert list(table.index) == ["(x,y)->z", "(x,z)->y 45deg"]
    assert list(table.columns) == [
        ("linear", "Train loss (dropout on)"),
        ("linear", "Test"),
        ("temporal", "Train loss (dropout on)"),
        ("temporal", "Test"),
    ]
    assert all("±" in cell for cell in table.to_numpy().ravel())
    mm = result.table("mm", train="eval")
    assert mm.shape == (2, 4) and ("linear", "Train") in mm.columns
    with pytest.raises(ValueError, match="units must be"):
        result.table("cm")


def test_evaluate_scenarios_protocol_per_model(scenario_result):
    chunks = scenario_result.splits.groupby("model")["chunk_size"].unique()
    assert chunks["linear"].tolist() == [1]
    assert chunks["temporal"].tolist() == [PRESETS["small"]["temporal"]["window"]]
    assert scenario_result.protocol["chunk_size"] == {"linear": 1, "temporal": 9}
    n = scenario_result.splits[["n_train", "n_test"]].sum(axis=1)
    assert (n == 240).all()
    # 20 % of the chunks, rounded up: 48 frames of 240, or 6 of the 27 chunks of 9 (the last
    # one 6 frames long)
    n_test = scenario_result.splits.groupby("model")["n_test"].unique()
    assert n_test["linear"].tolist() == [48]
    assert set(n_test["temporal"]) <= {48, 54}


def test_evaluate_scenarios_markdown_and_dict(scenario_result):
    md = scenario_result.to_markdown(reference=PAPER_TABLE)
    lines = md.splitlines()
    assert len(lines) == 2 + 2
    assert lines[0].count("|") == lines[2].count("|")
    assert "Linear paper train / test (z)" in lines[0]
    assert "4.17 ± 1.52 / 1.47 ± 0.03" in lines[2]
    out = scenario_result.to_dict()
    assert len(out["splits"]) == 8 and len(out["summary"]) == 4
    assert "test_error_z_mean" in out["summary"][0]


def test_evaluate_scenarios_seeded_and_chunk_override(mouse):
    poses, keypoints = mouse
    kwargs = dict(scenarios="xy", models="linear", preset="small", select=KEYPOINTS, n_splits=2)
    a = evaluate_scenarios(poses, keypoints, chunk_size=20, **kwargs)
    b = evaluate_scenarios(poses, keypoints, chunk_size=20, **kwargs)
    cols = ["train_error_z", "test_error_z", "test_error"]
    assert_allclose(a.splits[cols], b.splits[cols])
    assert (a.splits["chunk_size"] == 20).all()
    # the two repeats differ (new split, new initial weights)
    assert a.splits["test_error"].iloc[0] != a.splits["test_error"].iloc[1]
    with pytest.raises(ValueError, match="model must be one of"):
        evaluate_scenarios(poses, keypoints, models=("mlp",), preset="small")


# --------------------------------------------------------------------------- window_sweep
def test_window_sweep_two_windows(lifting):
    X, y = lifting
    sweep = window_sweep(X, y, windows=(1, 3), preset="small")
    assert sweep.index.tolist() == [1, 3]
    assert sweep.index.name == "window"
    for col in ("test_error_z_mean", "test_error_z_std", "test_error_mean", "test_error_std"):
        assert np.isfinite(sweep[col]).all()
    assert (sweep["chunk_size"] == 3).all()
    assert (sweep["n_splits"] == PRESETS["small"]["n_splits"]).all()
    # mm and z-units differ by the targets' spread
    assert (sweep["test_error_mean"] > sweep["test_error_z_mean"]).all()
    assert "split0_test_z" in sweep.attrs["cv_results"]


def test_window_sweep_fixed_chunks_and_errors(lifting):
    X, y = lifting
    cv = ChunkShuffleSplit(24, n_splits=2, random_state=0)
    sweep = window_sweep(X, y, windows=(3,), cv=cv, preset="small")
    assert sweep["chunk_size"].iloc[0] == 24
    # the same fits as evaluate_lifter on the same splits: the error in mm matches
    from sklift.model_selection import evaluate_lifter

    est = make_lifter("temporal", preset="small", window=3, random_state=0)
    ref = evaluate_lifter(est, X, y, cv=cv)
    assert_allclose(sweep["test_error_mean"].iloc[0], ref.summary.loc["test_error", "mean"])
    assert_allclose(sweep["test_error_z_mean"].iloc[0], ref.summary.loc["test_error_z", "mean"])
    with pytest.raises(ValueError, match="needs a ChunkShuffleSplit"):
        window_sweep(X, y, windows=(3,), cv=object(), preset="small")
    with pytest.raises(ValueError, match="exactly one 'window'"):
        window_sweep(X, y, windows=(3,), estimator=make_lifter("linear", preset="small"))


@pytest.mark.parametrize("cv", [2, ChunkShuffleSplit(3, n_splits=2, random_state=0)])
def test_window_sweep_cv_int_or_splitter_gives_the_same_splits(lifting, cv):
    X, y = lifting
    kwargs = dict(windows=(1, 3), preset="small", max_epochs=2)
    sweep = window_sweep(X, y, cv=cv, **kwargs)
    # An int: that many splits with chunks of the largest window, seeded by random_state
    # (the default 0), so the splitter of the same chunks, splits and seed gives the same.
    assert sweep["chunk_size"].tolist() == [3, 3] and sweep["n_splits"].tolist() == [2, 2]
    ref = window_sweep(X, y, **kwargs)  # the small preset's 2 splits
    assert_allclose(sweep["test_error_z_mean"], ref["test_error_z_mean"], rtol=1e-5)


def test_window_sweep_warns_of_chunks_shorter_than_the_window(lifting):
    X, y = lifting
    cv = ChunkShuffleSplit(2, n_splits=1, random_state=0)
    with pytest.warns(UserWarning, match=r"chunks of cv \(2 frames\) are shorter than the largest"):
        window_sweep(X, y, windows=(3,), cv=cv, preset="small", max_epochs=1)
    with pytest.raises(ValueError, match="an int cv is a number of splits >= 1, got 0"):
        window_sweep(X, y, windows=(3,), cv=0, preset="small")


@pytest.mark.parametrize("old", [{"chunk_size": 20}, {"n_splits": 3}])
def test_window_sweep_old_chunk_keywords_name_cv(lifting, old):
    X, y = lifting
    with pytest.raises(TypeError, match=r"no longer takes .*pass cv=ChunkShuffleSplit"):
        window_sweep(X, y, windows=(3,), preset="small", **old)


def test_make_lifting_data_alignment_zeros_are_exact(mouse):
    poses, keypoints = mouse
    X, y = make_lifting_data(poses, keypoints, scenario="xz", select=KEYPOINTS)
    # the nose and tail base lie on the x axis: their lateral y is zero, not rounding noise
    assert (y["Nose_y"] == 0).all() and (y["Tail_0_y"] == 0).all()
    assert (y["Ear_L_y"] != 0).all()
    z = PoseScaler().fit_transform(y).to_numpy()
    assert_allclose(z[:, [0, 3]], 0.0)
    assert_allclose(z[:, 1:3].std(axis=0), 1.0)
    X, _ = make_lifting_data(poses, keypoints, scenario="xy", select=KEYPOINTS)
    assert (X["Nose_y"] == 0).all()


def test_evaluate_scenarios_scores_against_truth(mouse):
    poses, keypoints = mouse
    kwargs = dict(scenarios="xy", models="temporal", preset="small", select=KEYPOINTS)
    same = evaluate_scenarios(poses, keypoints, truth=poses, **kwargs)
    assert_allclose(same.splits["test_error_truth"], same.splits["test_error"])
    shifted = poses.copy()
    shifted[..., 2] += 1000.0
    off = evaluate_scenarios(poses, keypoints, truth=shifted, **kwargs)
    # the same fits (same seeds); the truth a metre higher
    assert_allclose(off.splits["test_error"], same.splits["test_error"])
    assert (off.splits["test_error_truth"] > 900.0).all()
    assert "vs truth (mm)" in off.to_markdown(units=("mm",))
    with pytest.raises(ValueError, match="truth must have the shape"):
        evaluate_scenarios(poses, keypoints, truth=poses[:10], **kwargs)


def test_evaluate_scenarios_blocked_protocol_holds_out_long_blocks():
    from sklift.datasets import load_mouse3d

    mouse = load_mouse3d()
    kps = ["Nose", "Ear_L", "Ear_R", "Tail_0"]
    result = evaluate_scenarios(
        mouse.poses[:900],
        mouse.keypoints,
        scenarios=("xy",),
        preset="small",
        select=kps,
        protocol="blocked",
        verbose=0,
    )
    splits = result.splits
    assert set(splits["protocol"]) == {"blocked"}
    # One splitter for both models: the same blocks of 90 frames, a gap of the window (9).
    assert splits["block_size"].unique().tolist() == [90]
    assert splits["gap"].unique().tolist() == [PRESETS["small"]["temporal"]["window"]]
    assert (splits["n_test"] == 180).all() and (splits["n_train"] == 900 - 180 - 4 * 9).all()
    assert np.isfinite(splits["test_error_mean_pose"]).all()
    assert result.protocol["protocol"] == "blocked"
    with pytest.raises(ValueError, match="protocol must be"):
        evaluate_scenarios(mouse.poses[:300], mouse.keypoints, protocol="shuffled", verbose=0)


@pytest.mark.parametrize("protocol", ["paper", "blocked", "forward"])
def test_protocol_requirements_is_the_frame_count_evaluate_scenarios_asks_for(protocol, mouse):
    poses, keypoints = mouse
    repeats, needed, why = protocol_requirements(
        ScenarioSettings(protocol=protocol, preset="small")
    )
    assert repeats == PRESETS["small"]["n_splits"]
    assert needed > 1 and why
    with pytest.raises(ValueError, match=f"needs at least {needed} frames"):
        evaluate_scenarios(
            poses[: needed - 1], keypoints, protocol=protocol, preset="small", verbose=0
        )


# ------------------------------------------------------------------------- ScenarioSettings
TINY = dict(scenarios="xy", models="linear", preset="small", select=KEYPOINTS, n_splits=1)


def test_evaluate_scenarios_settings_or_keywords_give_the_same_result(mouse):
    poses, keypoints = mouse
    params = {"linear": {"max_epochs": 2}}
    by_keywords = evaluate_scenarios(poses, keypoints, lifter_params=params, verbose=0, **TINY)
    settings = ScenarioSettings(lifter_params=params, **TINY)
    by_settings = evaluate_scenarios(poses, keypoints, settings=settings, verbose=0)
    cols = ["train_error_z", "test_error_z", "test_error", "n_train", "n_test"]
    assert_allclose(by_settings.splits[cols], by_keywords.splits[cols], rtol=1e-5)
    info = {k: v for k, v in by_settings.protocol.items() if k != "wall_time_s"}
    assert info == {k: v for k, v in by_keywords.protocol.items() if k != "wall_time_s"}
    assert info["scenarios"] == ["xy"] and info["n_splits"] == 1 and info["random_state"] == 0
    # A keyword overrides the same setting of settings, which is left as it was.
    chunked = evaluate_scenarios(poses, keypoints, settings=settings, chunk_size=20, verbose=0)
    assert (chunked.splits["chunk_size"] == 20).all() and settings.chunk_size is None
    assert chunked.protocol["chunk_size"] == {"linear": 20}


def test_evaluate_scenarios_unknown_keyword_lists_the_settings(mouse):
    poses, keypoints = mouse
    with pytest.raises(TypeError, match=r"\['n_split'\].*did you mean 'n_splits'.*'lifter_params'"):
        evaluate_scenarios(poses, keypoints, n_split=2)
    with pytest.raises(TypeError, match="settings"):
        evaluate_scenarios(poses, keypoints, settings={"n_splits": 2})


def test_scenario_settings_checks_and_replace():
    settings = ScenarioSettings(scenarios="xy", models=["linear"])
    assert settings.scenarios == ("xy",) and settings.models == ("linear",)
    assert settings.as_params()["protocol"] == "paper"
    blocked = settings.replace(protocol="blocked", n_splits=4)
    assert (blocked.protocol, blocked.n_splits, settings.protocol) == ("blocked", 4, "paper")
    assert ScenarioSettings(protocol="forward", preset="quick")._repeats() == 3
    assert ScenarioSettings(protocol="forward", preset="paper")._repeats() == 3
    assert ScenarioSettings(preset="paper")._repeats() == PRESETS["paper"]["n_splits"]
    with pytest.raises(ValueError, match="'paper', 'blocked' or 'forward'"):
        settings.replace(protocol="all")
    with pytest.raises(ValueError, match=r"unknown scenario\(s\) \['top'\]"):
        ScenarioSettings(scenarios=("xy", "top"))
    with pytest.raises(ValueError, match="model must be one of"):
        ScenarioSettings(models="mlp")
    with pytest.raises(ValueError, match="preset must be one of"):
        ScenarioSettings(preset="huge")
    with pytest.raises(ValueError, match="at least one scenario and one model"):
        ScenarioSettings(models=())
    with pytest.raises(ValueError, match="'n_splits' parameter of ScenarioSettings.replace"):
        settings.replace(n_splits=0)
    with pytest.raises(TypeError, match="unexpected keyword"):
        settings.replace(n_jobs=2)


def test_scenario_settings_lifter_params_one_dict_or_per_model():
    one = ScenarioSettings(lifter_params={"max_epochs": 3})
    assert one._model_params("linear") == one._model_params("temporal") == {"max_epochs": 3}
    per = ScenarioSettings(lifter_params={"temporal": {"window": 3}})
    assert per._model_params("temporal") == {"window": 3} and per._model_params("linear") == {}
