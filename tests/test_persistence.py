"""Model files that loading cannot run code from: save_model, load_model, sklift fit / lift."""

import json
import os
import pickle
import re
import stat
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import joblib
import numpy as np
import pandas as pd
import pytest
import skops.io as sio
import torch
from numpy.testing import assert_allclose, assert_array_equal
from sklearn.base import clone
from sklearn.ensemble import BaggingRegressor
from sklearn.linear_model import Ridge
from sklearn.pipeline import Pipeline
from skorch import NeuralNetRegressor

import sklift.utils._persistence as persistence
from sklift.cli import main
from sklift.datasets import load_mouse3d, simulate_calibration_session, simulate_session
from sklift.io import write_dlc
from sklift.lifting import ViewLifter, make_lifter, view_coordinates
from sklift.nn import LinearLifter, ResidualMLP, TemporalConvLifter
from sklift.preprocessing import PoseScaler
from sklift.triangulation import DLTTriangulator, OrthogonalTriangulator
from sklift.utils import load_model, make_feature_names, save_model

REPO = Path(__file__).resolve().parents[1]
KEYPOINTS = ["Nose", "Ear_L", "Ear_R", "Tail_0"]
SMALL = dict(max_epochs=2, batch_size=32, num_threads=1, random_state=0)
TINY = ["--preset", "small", "--epochs", "1", "--threads", "1", "--random-state", "0"]


def _file(estimator, **header):
    """The bytes of a model file holding ``estimator`` as it is (a doctored or damaged one)."""
    header = {"format": persistence.FORMAT, "format_version": persistence.FORMAT_VERSION, **header}
    return persistence._dumps({**header, "estimator": estimator})[0]


def _header(path):
    """What a model file holds, built without the checks that follow the build."""
    return persistence._read_header(path, str(path), [])


def _linear(**kw):
    return LinearLifter(**{"hidden_size": 16, "n_blocks": 1, **SMALL, **kw})


def _ensemble():
    return BaggingRegressor(_linear(), n_estimators=2, bootstrap=False, random_state=0)


def _temporal(**kw):
    return TemporalConvLifter(**{"window": 9, "channels": 16, **SMALL, **kw})


@pytest.fixture(scope="module")
def mouse():
    """The real mouse (github.com/talmolab/stac-mjx, BSD-3-Clause): 4 keypoints, 300 frames."""
    Y = load_mouse3d(return_X=True, as_frame=True).X
    Y = Y[list(make_feature_names(KEYPOINTS, ("x", "y", "z")))].iloc[:300].copy()
    return view_coordinates(Y, "xy"), Y


@pytest.fixture(scope="module")
def rig():
    """A simulated five-camera session, its calibration and the orthogonal triangulator."""
    calib = simulate_calibration_session(random_state=0)
    session = simulate_session(n_frames=120, random_state=1)
    tri = OrthogonalTriangulator.from_calibration(
        calib, parallax_correction=True, bottom_camera=calib.rig["bottom"].center
    ).fit(session.detections)
    return calib, session, tri


def _models(mouse, rig):
    """name -> (fitted model, method, input): every kind of model the format must hold."""
    X2d, Y3d = mouse
    calib, session, tri = rig
    y_depth = Y3d.iloc[:, 2::3].to_numpy()
    pixels = pd.DataFrame(
        {f"{k}_{c}": session.detections["bottom"][(k, c)] for k in session.keypoints for c in "xy"}
    )
    Y_rig = pd.DataFrame(
        tri.transform(session.detections),
        columns=make_feature_names(session.keypoints, ("x", "y", "z")),
    )
    pipeline = Pipeline([("scale", PoseScaler()), ("lift", _linear())])
    return {
        "view_lifter_linear": (ViewLifter("xy", _linear()).fit(X2d, Y3d), "predict", X2d),
        "view_lifter_temporal": (ViewLifter("xy", _temporal()).fit(X2d, Y3d), "predict", X2d),
        "view_lifter_camera": (
            ViewLifter("xy", _temporal(), camera=tri).fit(pixels, Y_rig),
            "predict",
            pixels,
        ),
        "linear_lifter": (_linear().fit(X2d.to_numpy(), y_depth), "predict", X2d.to_numpy()),
        # A deep ensemble from scikit-learn's meta-estimator: members that differ by their seed.
        "view_lifter_ensemble": (
            ViewLifter("xy", _ensemble()).fit(X2d, Y3d),
            "predict",
            X2d,
        ),
        "pipeline": (pipeline.fit(X2d, y_depth), "predict", X2d),
        "make_lifter": (
            make_lifter("temporal", preset="small", num_threads=1).fit(X2d, y_depth),
            "predict",
            X2d,
        ),
        "orthogonal": (tri, "transform", session.detections),
        "dlt": (
            DLTTriangulator(list(calib.rig)).fit(session.detections),
            "transform",
            session.detections,
        ),
    }


@pytest.fixture(scope="module")
def saved(mouse, rig, tmp_path_factory):
    """Every model saved, and its predictions made by one fresh Python process from the files.

    One process loads every model: its start (importing torch, loading the compiled loops
    from numba's cache) is paid once.  It has no timeout: on a loaded machine it may take
    minutes, and no test fails for want of wall-clock time.
    """
    folder = tmp_path_factory.mktemp("models")
    models = _models(mouse, rig)
    for name, (model, _, X) in models.items():
        save_model(model, folder / f"{name}.skops")
        pd.to_pickle(X, folder / f"{name}.X.pkl")  # the test's own input, not a model file
    code = textwrap.dedent(
        f"""
        import numpy as np, pandas as pd
        from sklift.utils import load_model
        out = {{}}
        for name, method in {[(n, m) for n, (_, m, _) in models.items()]!r}:
            model = load_model(name + ".skops")
            out[name] = np.asarray(getattr(model, method)(pd.read_pickle(name + ".X.pkl")))
        np.savez("predictions.npz", **out)
        """
    )
    env = {"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin"}
    subprocess.run([sys.executable, "-c", code], check=True, env=env, cwd=folder)
    return folder, models, dict(np.load(folder / "predictions.npz"))


# What the fresh process may differ by.  sklift promises identical results on one machine in
# one process, and results within rounding elsewhere: another process (or CPU) may take
# another code path through numba's compiled loops (vectorised differently, summed in another
# order; the DLT's refinement differed by 2e-13 mm) or through torch's kernels.  The tolerance
# is that rounding, relative to the size of the output, for the precision the model computes
# in: float64 for the triangulators, float32 (eps 1.2e-7) for the nets.  A wrong weight or a
# lost setting changes the output by far more.
_NETS = {"view_lifter_linear", "view_lifter_temporal", "view_lifter_camera", "linear_lifter"}
_NETS |= {"pipeline", "make_lifter", "view_lifter_ensemble"}


# ---------------------------------------------------------------------------- round trips
@pytest.mark.parametrize(
    "name",
    [
        "view_lifter_linear",
        "view_lifter_temporal",
        "view_lifter_camera",
        "linear_lifter",
        "view_lifter_ensemble",
        "pipeline",
        "make_lifter",
        "orthogonal",
        "dlt",
    ],
)
def test_predictions_identical_in_a_fresh_process(saved, name):
    folder, models, predictions = saved
    model, method, X = models[name]
    expected = np.asarray(getattr(model, method)(X))
    tol = 1e-5 if name in _NETS else 1e-12
    scale = np.nanmax(np.abs(expected))
    # NaN where the model's are (assert_allclose compares NaN positions), the rest to rounding.
    assert_allclose(predictions[name], expected, rtol=tol, atol=tol * scale)
    assert zipfile.is_zipfile(folder / f"{name}.skops")


def test_loaded_lifter_keeps_params_history_and_refits(saved, mouse):
    folder, models, _ = saved
    model = models["view_lifter_temporal"][0]
    loaded = load_model(folder / "view_lifter_temporal.skops")
    assert type(loaded) is ViewLifter and type(loaded.lifter_) is TemporalConvLifter
    assert loaded.get_params(deep=False).keys() == model.get_params(deep=False).keys()
    assert loaded.lifter_.get_params() == model.lifter_.get_params()
    assert loaded.keypoints_ == model.keypoints_
    assert loaded.lifter_.receptive_field_ == model.lifter_.receptive_field_
    assert loaded.lifter_.n_params_ == model.lifter_.n_params_
    net, original = loaded.lifter_.net_, model.lifter_.net_
    assert type(net) is NeuralNetRegressor and type(net.module_) is type(original.module_)
    assert net.history[:, "train_loss"] == original.history[:, "train_loss"]
    assert str(net.device) == str(original.device)
    for (k, a), (k2, b) in zip(
        net.module_.state_dict().items(), original.module_.state_dict().items(), strict=True
    ):
        assert k == k2 and torch.equal(a, b)
    # A loaded model is an estimator like any other: it clones and fits again.
    X2d, Y3d = mouse
    refit = clone(loaded).fit(X2d, Y3d)
    assert_array_equal(refit.predict(X2d), clone(model).fit(X2d, Y3d).predict(X2d))
    assert_array_equal(loaded.fit(X2d, Y3d).predict(X2d), refit.predict(X2d))


def test_save_does_not_modify_the_model(mouse, tmp_path):
    X2d, Y3d = mouse
    model = ViewLifter("xy", _linear()).fit(X2d, Y3d)
    net, lifter, before = model.lifter_.net_, model.lifter_, model.predict(X2d)
    save_model(model, tmp_path / "m.skops")
    assert model.lifter_ is lifter and lifter.net_ is net
    assert type(net) is NeuralNetRegressor
    assert_array_equal(model.predict(X2d), before)


def test_load_keeps_the_torch_seed(saved):
    folder, _, _ = saved
    torch.manual_seed(3)
    state = torch.random.get_rng_state()
    load_model(folder / "linear_lifter.skops")
    assert torch.equal(torch.random.get_rng_state(), state)


def test_net_trained_on_cuda_loads_on_the_cpu_with_a_warning(mouse, tmp_path, monkeypatch):
    X2d, Y3d = mouse
    lifter = _linear().fit(X2d.to_numpy(), Y3d.iloc[:, 2::3].to_numpy())
    saved = persistence._strip(lifter, "lifter", {})
    saved.net_.device = "cuda"  # as if trained on a GPU
    path = tmp_path / "cuda.skops"
    path.write_bytes(_file(saved))
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.warns(UserWarning, match="no CUDA device; it is loaded on the CPU"):
        loaded = load_model(path)
    assert str(loaded.net_.device) == "cpu"
    assert_array_equal(loaded.predict(X2d.to_numpy()), lifter.predict(X2d.to_numpy()))


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_model_fitted_on_cuda_round_trips_and_loads_on_a_cpu_machine(mouse, tmp_path):
    X2d, Y3d = mouse
    model = ViewLifter("xy", _temporal(device="cuda")).fit(X2d, Y3d)
    path = save_model(model, tmp_path / "gpu.skops")
    loaded = load_model(path)
    assert torch.device(loaded.lifter_.net_.device).type == "cuda"
    assert_array_equal(loaded.predict(X2d), model.predict(X2d))
    X2d.to_pickle(tmp_path / "X.pkl")
    code = (
        "import warnings, numpy as np, pandas as pd; warnings.simplefilter('ignore');"
        "from sklift.utils import load_model; m = load_model('gpu.skops');"
        "assert str(m.lifter_.net_.device) == 'cpu';"
        "np.save('p.npy', m.predict(pd.read_pickle('X.pkl')))"
    )
    env = {"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin", "CUDA_VISIBLE_DEVICES": ""}
    subprocess.run([sys.executable, "-c", code], check=True, env=env, cwd=tmp_path)  # no timeout
    assert_allclose(np.load(tmp_path / "p.npy"), model.predict(X2d), rtol=1e-4, atol=1e-4)


# ------------------------------------------------------------------------------- writing
def test_save_is_atomic_and_follows_the_umask(saved, tmp_path, monkeypatch):
    folder, _, _ = saved
    target = tmp_path / "model.skops"
    target.write_bytes(b"the previous model")
    model = load_model(folder / "linear_lifter.skops")

    def fail(fd):
        raise OSError("disk full")

    monkeypatch.setattr(persistence.os, "fsync", fail)
    with pytest.raises(OSError, match="disk full"):
        save_model(model, target)
    assert target.read_bytes() == b"the previous model"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.skops"]  # no temp file left
    monkeypatch.undo()
    old = os.umask(0o027)
    try:
        assert save_model(model, target) == str(target)
    finally:
        os.umask(old)
    assert stat.S_IMODE(target.stat().st_mode) == 0o640
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.skops"]
    X = np.zeros((3, 8))
    assert_array_equal(load_model(target).predict(X), model.predict(X))


def test_save_refuses_what_the_format_cannot_hold(tmp_path):
    target = tmp_path / "m.skops"
    net = NeuralNetRegressor(module=ResidualMLP, module__n_inputs=2, module__n_outputs=1)
    with pytest.raises(TypeError, match=r"Pipeline\.steps\[0\]\[1\]: it is a skorch"):
        save_model(Pipeline([("net", net)]), target)
    with pytest.raises(TypeError, match="torch objects only as the nets"):
        save_model(Ridge(alpha=torch.zeros(2)), target)
    with pytest.raises(ValueError, match="'model' parameter"):
        save_model("not a model", target)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        save_model(Ridge(), tmp_path / "no" / "m.skops")
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------------ refusing code
class _Payload:
    """A pickle that creates a file when it is loaded: what a malicious model file does."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


@pytest.mark.parametrize("writer", ["pickle", "joblib", "joblib_compressed"])
@pytest.mark.parametrize("name", ["evil.joblib", "evil.skops", "evil"])
def test_load_refuses_a_pickle_without_running_it(tmp_path, writer, name):
    marker, path = tmp_path / "marker", tmp_path / name
    if writer == "pickle":
        path.write_bytes(pickle.dumps(_Payload(marker)))
    else:
        joblib.dump(_Payload(marker), path, compress=3 if writer == "joblib_compressed" else 0)
    with pytest.raises(ValueError, match=r"is a pickle \(joblib\) file.*runs code"):
        load_model(path)
    assert not marker.exists()


def _evil_module(tmp_path, monkeypatch):
    """An importable module whose class creates a marker file when it is constructed."""
    (tmp_path / "labcode.py").write_text(
        textwrap.dedent(
            """
            from pathlib import Path

            class Feature:
                def __setstate__(self, state):
                    Path(state["marker"]).write_text("ran")
            """
        )
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    import labcode

    return labcode


def test_load_lists_untrusted_types_and_constructs_none(tmp_path, monkeypatch):
    labcode = _evil_module(tmp_path, monkeypatch)
    marker = tmp_path / "marker"
    feature = labcode.Feature()
    feature.__dict__["marker"] = str(marker)
    path = tmp_path / "m.skops"
    payload = {"scale": PoseScaler(), "feature": feature, "call": eval}
    path.write_bytes(_file(payload))
    with pytest.raises(ValueError, match=r"not trusted.*\['builtins.eval', 'labcode.Feature'\]"):
        load_model(path)
    assert not marker.exists()
    with pytest.raises(ValueError, match=r"\['builtins.eval'\]"):
        load_model(path, trusted=["labcode.Feature"])
    assert not marker.exists()
    with pytest.raises(TypeError, match="trusted must hold type names"):
        load_model(path, trusted=[1])
    # Types the caller names are trusted: their code runs, as the caller chose.
    loaded = load_model(path, trusted=[labcode.Feature, "builtins.eval"])
    assert marker.read_text() == "ran" and loaded["call"] is eval


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("module", "subprocess.Popen", "names module 'subprocess.Popen'"),
        # A registered class that is not a net's module, and a module by its private path.
        ("module", "sklift.cameras.Camera", "names module 'sklift.cameras.Camera'"),
        ("module", "sklift.nn._modules.ResidualMLP", "names module 'sklift.nn._modules"),
        ("criterion", "sklift.nn.ResidualMLP", "names criterion 'sklift.nn.ResidualMLP'"),
        ("criterion", "os.system", "names criterion 'os.system'"),
        ("params", {"callbacks": "disable"}, "not plain settings"),
        ("module_state", {"expand.weight": np.array(["x"])}, "not a dict of arrays"),
    ],
)
def test_load_refuses_a_doctored_net(saved, tmp_path, field, value, message):
    folder, _, _ = saved
    header = _header(folder / "linear_lifter.skops")
    setattr(header["estimator"].net_, field, value)
    path = tmp_path / "doctored.skops"
    path.write_bytes(persistence._dumps(header)[0])
    with pytest.raises(ValueError, match=message):
        load_model(path)


def test_an_ensemble_keeps_its_members_and_refuses_a_doctored_state(saved, tmp_path):
    folder, models, _ = saved
    loaded = load_model(folder / "view_lifter_ensemble.skops")
    members = loaded.lifter_.estimators_
    assert len(members) == 2 and members[0].random_state != members[1].random_state
    # What the ensemble's class sets beyond its parameters must be what the class sets.
    header = _header(folder / "view_lifter_ensemble.skops")
    header["estimator"].lifter_.estimator_params = ("net_",)
    path = tmp_path / "doctored.skops"
    path.write_bytes(persistence._dumps(header)[0])
    with pytest.raises(ValueError, match=r"BaggingRegressor does not match its class"):
        load_model(path)


def test_load_refuses_a_fitted_lifter_without_its_net(saved, tmp_path):
    folder, _, _ = saved
    header = _header(folder / "linear_lifter.skops")
    header["estimator"].net_ = PoseScaler()
    path = tmp_path / "doctored.skops"
    path.write_bytes(persistence._dumps(header)[0])
    with pytest.raises(ValueError, match="a fitted lifter without its saved net"):
        load_model(path)


def test_load_bad_files(saved, tmp_path):
    folder, _, _ = saved
    good = (folder / "linear_lifter.skops").read_bytes()
    with pytest.raises(FileNotFoundError, match="model file not found"):
        load_model(tmp_path / "none.skops")
    cases = {
        "text.skops": (b"hello", "is not an sklift model file"),
        "empty.skops": (b"", "is not an sklift model file"),
        "truncated.skops": (good[: len(good) // 2], "is not a readable sklift model file"),
        "plain.skops": (sio.dumps(Ridge()), "is a skops file but not an sklift model file"),
        "future.skops": (
            sio.dumps({"format": persistence.FORMAT, "format_version": 99, "estimator": Ridge()}),
            r"format version 99, newer than this sklift .* reads \(version 2\): upgrade",
        ),
        "string_version.skops": (
            sio.dumps({"format": persistence.FORMAT, "format_version": "1", "estimator": Ridge()}),
            r"damaged: its format version is '1' \(str\)",
        ),
    }
    for name, (data, message) in cases.items():
        (tmp_path / name).write_bytes(data)
        with pytest.raises(ValueError, match=message):
            load_model(tmp_path / name)


def test_load_warns_for_another_sklift_version(tmp_path):
    path = tmp_path / "old.skops"
    path.write_bytes(_file(PoseScaler(), versions={"sklift": "0.0.1"}))
    with pytest.warns(UserWarning, match="saved with sklift 0.0.1"):
        assert isinstance(load_model(path), PoseScaler)


# ----------------------------------------------------------------------------- the command
@pytest.fixture(scope="module")
def cli_files(tmp_path_factory, mouse):
    """A 3D file of the mouse and the model `sklift fit` trains on it."""
    root = tmp_path_factory.mktemp("cli")
    _, Y3d = mouse
    poses = pd.DataFrame(
        Y3d.to_numpy(), columns=pd.MultiIndex.from_product([KEYPOINTS, ["x", "y", "z"]])
    )
    write_dlc(poses, root / "poses3d.h5")
    model = root / "lifter.skops"
    args = ["fit", str(root / "poses3d.h5"), "--model", "linear", "--out", str(model), *TINY]
    assert main(args) == 0
    return root, model


def _error(capsys, command):
    """The one error line of the command (after its progress lines)."""
    err = capsys.readouterr().err.strip().splitlines()
    errors = [line for line in err if ": error: " in line]
    assert len(errors) == 1 and err[-1].startswith(f"sklift {command}: error: "), err
    return err[-1]


def test_fit_writes_the_safe_format_and_lift_reads_it(cli_files, tmp_path):
    root, model = cli_files
    assert zipfile.is_zipfile(model)
    assert sio.get_untrusted_types(file=model) == [
        "sklift.lifting.ViewLifter",
        "sklift.nn.LinearLifter",
        "sklift.preprocessing.PoseScaler",
        "sklift.utils.SavedNet",
    ]
    out = tmp_path / "lifted.h5"
    assert main(["lift", str(model), str(root / "poses3d.h5"), "--out", str(out)]) == 0
    assert out.is_file()


def test_fit_refuses_a_pickle_name(cli_files, tmp_path, capsys):
    root, _ = cli_files
    out = tmp_path / "m.joblib"
    assert main(["fit", str(root / "poses3d.h5"), "--out", str(out), *TINY]) == 1
    line = _error(capsys, "fit")
    assert "runs code" in line and f"use --out {tmp_path / 'm.skops'}" in line
    assert list(tmp_path.iterdir()) == []


def test_lift_refuses_a_malicious_pickle_and_trust_pickle_runs_it(cli_files, tmp_path, capsys):
    root, _ = cli_files
    marker, evil = tmp_path / "marker", tmp_path / "evil.joblib"
    joblib.dump(_Payload(marker), evil)
    args = ["lift", str(evil), str(root / "poses3d.h5"), "--out", str(tmp_path / "o.h5")]
    assert main(args) == 1
    line = _error(capsys, "lift")
    assert "is a joblib/pickle model file" in line and "--trust-pickle" in line
    assert not marker.exists() and not (tmp_path / "o.h5").exists()
    # --trust-pickle loads it with joblib: its code runs, as the help says.
    assert main([*args, "--trust-pickle"]) == 1
    assert "not a fitted ViewLifter" in _error(capsys, "lift")
    assert marker.exists()


def test_lift_trust_pickle_loads_a_joblib_model(cli_files, tmp_path):
    root, model = cli_files
    old = tmp_path / "old.joblib"
    joblib.dump(load_model(model), old)
    outs = [tmp_path / "safe.csv", tmp_path / "pickle.csv"]
    assert main(["lift", str(model), str(root / "poses3d.h5"), "--out", str(outs[0])]) == 0
    args = ["lift", "--trust-pickle", str(old), str(root / "poses3d.h5"), "--out", str(outs[1])]
    assert main(args) == 0
    assert outs[0].read_text() == outs[1].read_text()


def test_lift_reads_the_format_from_the_bytes_not_the_name(cli_files, tmp_path, capsys):
    root, model = cli_files
    renamed = tmp_path / "lifter.joblib"
    renamed.write_bytes(model.read_bytes())
    data = str(root / "poses3d.h5")
    assert main(["lift", str(renamed), data, "--out", str(tmp_path / "a.h5")]) == 0
    disguised = tmp_path / "disguised.skops"
    disguised.write_bytes(pickle.dumps(_Payload(tmp_path / "marker")))
    assert main(["lift", str(disguised), data, "--out", str(tmp_path / "b.h5")]) == 1
    assert "--trust-pickle" in _error(capsys, "lift")
    assert not (tmp_path / "marker").exists()


def test_lift_refuses_untrusted_types_in_one_line(cli_files, tmp_path, capsys, monkeypatch):
    root, _ = cli_files
    labcode = _evil_module(tmp_path, monkeypatch)
    feature = labcode.Feature()
    feature.__dict__["marker"] = str(tmp_path / "marker")
    path = tmp_path / "m.skops"
    path.write_bytes(_file(feature))
    args = ["lift", str(path), str(root / "poses3d.h5"), "--out", str(tmp_path / "o.h5")]
    assert main(args) == 1
    assert "not trusted" in _error(capsys, "lift") and not (tmp_path / "marker").exists()


def test_lift_help_warns_about_pickles(capsys):
    assert main(["lift", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "--trust-pickle" in text and "RUNS CODE" in text
    assert main(["fit", "--help"]) == 0
    assert "MODEL.skops" in capsys.readouterr().out


def test_a_file_of_an_older_sklift_is_refused_with_how_to_refit(mouse, tmp_path):
    """sklift 0.1 wrote format 1, naming classes by private paths: refused, nothing built."""
    X2d, Y3d = mouse
    lifter = _linear().fit(X2d.to_numpy(), Y3d.iloc[:, 2::3].to_numpy())
    old = {"format": persistence.FORMAT, "format_version": 1}
    path = tmp_path / "old.skops"
    path.write_bytes(sio.dumps({**old, "estimator": persistence._strip(lifter, "lifter", {})}))
    with pytest.raises(ValueError, match=r"written by an older sklift \(model format version 1"):
        load_model(path)
    with pytest.raises(ValueError, match=r"Refit the model with this sklift and save it again"):
        load_model(path)


_PUBLIC = re.compile(r"sklift(\.[a-z][a-z0-9]*)+\.[A-Z][A-Za-z0-9]*")


def _sklift_names(node, found):
    """Every sklift name a schema holds: its types, and strings (a saved net's module)."""
    if isinstance(node, dict):
        module, cls = node.get("__module__"), node.get("__class__")
        if isinstance(module, str) and module.startswith("sklift") and isinstance(cls, str):
            found.add(f"{module}.{cls}")
        if node.get("__loader__") == "JsonNode":
            value = json.loads(node["content"])
            if isinstance(value, str) and value.startswith("sklift."):
                found.add(value)
        for value in node.values():
            _sklift_names(value, found)
    elif isinstance(node, list):
        for value in node:
            _sklift_names(value, found)
    return found


@pytest.mark.parametrize("name", sorted(_NETS | {"orthogonal", "dlt"}))
def test_a_file_names_sklift_classes_by_public_names_only(saved, name):
    """Every sklift name in a file (types, a saved net's module) is sklift.<package>.<Name>."""
    folder, _, _ = saved
    with zipfile.ZipFile(folder / f"{name}.skops") as z:
        names = _sklift_names(json.loads(z.read("schema.json")), set())
    assert names, "no sklift name in the file"
    assert sorted(n for n in names if not _PUBLIC.fullmatch(n)) == []
    if name == "view_lifter_camera":
        assert {"sklift.lifting.BottomView", "sklift.cameras.FloorHomography"} <= names
    if name in _NETS:
        assert "sklift.utils.SavedNet" in names and "sklift.nn.MPJPELoss" in names
