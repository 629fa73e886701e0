import json
import os
import subprocess
import sys
from pathlib import Path

import joblib
import numpy as np
import pandas as pd
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from sklift.cli import main
from sklift.datasets import simulate_calibration_session, simulate_session
from sklift.io import read_dlc, write_dlc
from sklift.triangulation import OrthogonalTriangulator, read_orthogonal_calibration
from sklift.utils import load_model

REPO = Path(__file__).resolve().parents[1]
CAMERAS = ("bottom", "side1", "side2", "side3", "side4")
# Tiny lifters, one thread: seconds per fit, and the same numbers in and out of the command.
TINY = ["--preset", "small", "--epochs", "2", "--threads", "1", "--random-state", "0"]


def _pairs(folder, prefix, cameras=CAMERAS):
    return [f"{c}={folder / f'{prefix}{c}.h5'}" for c in cameras]


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """A calibration recording, a session and its truth, written as the command's inputs."""
    root = tmp_path_factory.mktemp("cli")
    calib = simulate_calibration_session(random_state=0)
    write_dlc(calib.detections, {c: root / f"cal_{c}.h5" for c in CAMERAS})
    pd.DataFrame(
        np.column_stack([calib.floor_pixels, calib.floor_points[:, :2]]),
        columns=["u", "v", "x", "y"],
    ).to_csv(root / "marks.csv", index=False)
    session = simulate_session(n_frames=240, random_state=1)
    write_dlc(session.detections, {c: root / f"det_{c}.h5" for c in CAMERAS})
    # The truth as a 3D file, and its x, y alone as a 2D bottom-view file in mm.
    truth = pd.DataFrame(
        session.poses.reshape(len(session.poses), -1),
        columns=pd.MultiIndex.from_product([session.keypoints, ["x", "y", "z"]]),
    )
    write_dlc(truth, root / "truth3d.h5")
    write_dlc(truth.drop(columns="z", level=1), root / "truth_xy.csv")
    return {"root": root, "calib": calib, "session": session}


@pytest.fixture(scope="module")
def calibration(files):
    root = files["root"]
    out = root / "calibration.json"
    args = ["calibrate", "cylinder", *_pairs(root, "cal_"), "--heights", "10,40,70"]
    args += ["--floor-marks", str(root / "marks.csv"), "--out", str(out)]
    assert main(args) == 0
    return out


@pytest.fixture(scope="module")
def model(files):
    out = files["root"] / "model.skops"
    args = ["fit", str(files["root"] / "truth3d.h5"), "--view", "xy", "--out", str(out), *TINY]
    assert main(args) == 0
    return out


def _error_line(capsys, command):
    err = capsys.readouterr().err.strip().splitlines()
    assert err, "expected an error message on stderr"
    assert err[-1].startswith(f"sklift {command}: error: "), err[-1]
    return err[-1]


# ----------------------------------------------------------------------------------------------
# Help
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "command",
    [
        [],
        ["demo"],
        ["calibrate"],
        ["calibrate", "cylinder"],
        ["calibrate", "board"],
        ["triangulate"],
        ["fit"],
        ["lift"],
        ["evaluate"],
    ],
)
def test_cli_help_describes_and_shows_an_example(command, capsys):
    assert main([*command, "--help"]) == 0
    out = capsys.readouterr().out
    assert "example" in out
    assert out.count("sklift ") >= 2  # the usage line and at least one example


def test_cli_usage_error_exits_2(capsys):
    assert main(["triangulate", "--bogus"]) == 2
    assert "sklift triangulate: error:" in capsys.readouterr().err
    assert main([]) == 2


def test_cli_entry_point_runs_as_a_program(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "sklift.cli",
            "lift",
            str(tmp_path / "none.skops"),
            "x.h5",
            "--out",
            str(tmp_path / "o.h5"),
        ],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
        timeout=120,
    )
    assert proc.returncode == 1
    assert proc.stderr.strip() == f"sklift lift: error: model file not found: {tmp_path}/none.skops"
    proc = subprocess.run(
        [sys.executable, "-m", "sklift.cli", "--version"],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
        timeout=120,
    )
    assert proc.returncode == 0 and proc.stdout.startswith("sklift ")


# ----------------------------------------------------------------------------------------------
# calibrate cylinder
# ----------------------------------------------------------------------------------------------


def test_calibrate_cylinder_matches_the_python_api(files, calibration, capsys):
    tri = read_orthogonal_calibration(calibration)
    reference = OrthogonalTriangulator.from_calibration(files["calib"])
    detections = files["session"].detections
    assert_allclose(
        tri.fit_transform(detections), reference.fit_transform(detections), rtol=0, atol=1e-9
    )
    data = json.loads(calibration.read_text())
    assert data["metadata"]["heights_mm"] == [10.0, 40.0, 70.0]
    assert set(data["metadata"]["report"]) == {"side1", "side2", "side3", "side4"}


def test_calibrate_cylinder_prints_residuals(files, tmp_path, capsys):
    root = files["root"]
    out = tmp_path / "cal.json"
    args = ["calibrate", "cylinder", *_pairs(root, "cal_"), "--heights", "10,40,70"]
    args += ["--floor-marks", str(root / "marks.csv"), "--out", str(out)]
    args += ["--bottom-center", "0,0,-600"]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "Floor map: 45 marks, RMS error" in text
    for cam in ("side1", "side2", "side3", "side4"):
        assert cam in text
    assert "cv_rmse_mm" in text
    tri = read_orthogonal_calibration(out)
    assert tri.parallax_correction
    assert_array_equal(tri.bottom_camera, [0.0, 0.0, -600.0])


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"heights": "10,40"}, "Got 2 heights for the 3 marker keypoints"),
        ({"marks": "missing.csv"}, "floor marks file not found"),
        ({"marks": "bad_marks.csv"}, "needs columns u,v,x,y"),
        ({"marks": "cut_marks.csv"}, "empty or non-finite value in data row 2"),
        ({"bottom": "under"}, "no detections for the bottom camera 'under'"),
        ({"pair": "side1"}, "expected camera=file pairs"),
    ],
)
def test_calibrate_cylinder_bad_input(files, tmp_path, capsys, change, message):
    root = files["root"]
    if change.get("marks") == "cut_marks.csv":  # a truncated file: the last line cut short
        lines = (root / "marks.csv").read_text().splitlines()[:3]
        (tmp_path / "bad_marks.csv").write_text("\n".join([*lines[:2], lines[2][:3]]) + "\n")
        marks_name = "bad_marks.csv"
    else:
        (tmp_path / "bad_marks.csv").write_text("a,b\n1,2\n")
        marks_name = change.get("marks")
    pairs = _pairs(root, "cal_")
    if "pair" in change:
        pairs[1] = change["pair"]
    marks = tmp_path / marks_name if "marks" in change else root / "marks.csv"
    out = tmp_path / "cal.json"
    args = ["calibrate", "cylinder", *pairs, "--heights", change.get("heights", "10,40,70")]
    args += ["--floor-marks", str(marks), "--out", str(out)]
    args += ["--bottom", change.get("bottom", "bottom")]
    assert main(args) == 1
    assert message in _error_line(capsys, "calibrate cylinder")
    assert not out.exists()
    assert list(tmp_path.iterdir()) == [tmp_path / "bad_marks.csv"]  # nothing partial


# ----------------------------------------------------------------------------------------------
# triangulate
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("suffix", [".h5", ".csv"])
def test_triangulate_orthogonal_matches_the_python_api(
    files, calibration, tmp_path, capsys, suffix
):
    out = tmp_path / f"poses{suffix}"
    args = ["triangulate", *_pairs(files["root"], "det_"), "--calibration", str(calibration)]
    assert main([*args, "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "Coverage (orthogonal" in text and "(all)" in text and "z_from_side1" in text
    df = read_dlc(out)
    session = files["session"]
    assert list(dict.fromkeys(df.columns.get_level_values(1))) == [
        "x",
        "y",
        "z",
        "n_side_cameras",
        "filled",
    ]
    poses = df.xs("z", axis=1, level=1)  # keypoint order kept
    assert list(poses.columns) == session.keypoints
    tri = read_orthogonal_calibration(calibration)
    result = tri.fit(session.detections).triangulate(session.detections)
    xyz = df.loc[:, [(k, c) for k in session.keypoints for c in "xyz"]].to_numpy()
    assert_allclose(xyz.reshape(result.poses.shape), result.poses)
    assert_array_equal(df.xs("filled", axis=1, level=1).to_numpy(), result.filled)
    err = np.linalg.norm(result.poses - session.poses, axis=-1)
    assert np.median(err[result.measured]) < 2.0


def test_triangulate_refuses_to_overwrite(files, calibration, tmp_path, capsys):
    out = tmp_path / "poses.h5"
    out.write_text("keep me")
    args = ["triangulate", *_pairs(files["root"], "det_"), "--calibration", str(calibration)]
    assert main([*args, "--out", str(out)]) == 1
    assert "exists; pass --force" in _error_line(capsys, "triangulate")
    assert out.read_text() == "keep me"
    assert main([*args, "--out", str(out), "--force"]) == 0
    assert read_dlc(out).shape[0] == 240


def _short_file(files, tmp_path):
    df = read_dlc(files["root"] / "det_side2.h5").iloc[:100]
    write_dlc(df, tmp_path / "short.h5")
    return tmp_path / "short.h5"


@pytest.mark.parametrize(
    ("case", "message"),
    [
        ("missing_file", "camera 'side1': file not found"),
        ("missing_camera", "camera(s) ['side4'] of the calibration"),
        ("frame_count", "Cameras differ in frame count"),
        ("not_dlc", "is not a DeepLabCut"),
        ("bad_calibration", "is not an sklift calibration file (JSON)"),
        ("missing_calibration", "calibration file not found"),
        ("bad_suffix", "must end in .h5 or .hdf5 or .csv"),
        ("twice", "camera 'side1' is given twice"),
    ],
)
def test_triangulate_bad_input(files, calibration, tmp_path, capsys, case, message):
    pairs = _pairs(files["root"], "det_")
    cal = calibration
    out = tmp_path / "poses.h5"
    if case == "missing_file":
        pairs[1] = f"side1={tmp_path / 'nope.h5'}"
    elif case == "missing_camera":
        pairs = pairs[:-1]
    elif case == "frame_count":
        pairs[2] = f"side2={_short_file(files, tmp_path)}"
    elif case == "not_dlc":
        (tmp_path / "junk.csv").write_text("not,a,dlc\n1,2,3\n")
        pairs[0] = f"bottom={tmp_path / 'junk.csv'}"
    elif case == "bad_calibration":
        cal = tmp_path / "cal.json"
        cal.write_text("{not json")
    elif case == "missing_calibration":
        cal = tmp_path / "none.json"
    elif case == "bad_suffix":
        out = tmp_path / "poses.txt"
    elif case == "twice":
        pairs.append(pairs[1])
    before = set(tmp_path.iterdir())
    assert main(["triangulate", *pairs, "--calibration", str(cal), "--out", str(out)]) == 1
    assert message in _error_line(capsys, "triangulate")
    assert set(tmp_path.iterdir()) == before  # nothing written, not even a partial file


# ----------------------------------------------------------------------------------------------
# fit and lift
# ----------------------------------------------------------------------------------------------


def _xyz(df):
    """The x, y, z of a file of `sklift lift`, without the std coords, ``(n_frames, K * 3)``."""
    return df.drop(columns=["x_std", "y_std", "z_std"], level=1).to_numpy()


def _python_lifted(files):
    """The same model trained and applied with the Python API."""
    from sklift.lifting import make_view_lifter, view_coordinates

    session = files["session"]
    poses, kps = session.poses, session.keypoints
    Y = pd.DataFrame(
        poses.reshape(len(poses), -1), columns=[f"{k}_{c}" for k in kps for c in "xyz"]
    )
    X = view_coordinates(Y, "xy")
    est = make_view_lifter(
        "xy", "temporal", preset="small", random_state=0, max_epochs=2, num_threads=1
    )
    est.fit(X, Y)
    return est.predict(X).to_numpy().reshape(poses.shape), est


def test_fit_then_lift_gives_the_python_api_numbers(files, model, tmp_path, capsys):
    from sklift.lifting import ViewLifter

    saved = load_model(model)
    assert isinstance(saved, ViewLifter)  # the file holds exactly one fitted ViewLifter
    assert saved.view == "xy" and saved.keypoints_ == files["session"].keypoints
    assert saved.keypoints_[saved.nose_index_] == "nose"
    assert saved.keypoints_[saved.tail_index_] == "tailbase"
    expected, est = _python_lifted(files)
    assert_allclose(
        saved.lifter_.net_.history[-1, "train_loss"],
        est.lifter_.net_.history[-1, "train_loss"],
    )
    session = files["session"]
    # From the 3D file (x, y of the view kept, z lifted) and from the 2D file of x, y in mm.
    for name in ("truth3d.h5", "truth_xy.csv"):
        out = tmp_path / f"lifted_{name}.h5"
        assert main(["lift", str(model), str(files["root"] / name), "--out", str(out)]) == 0
        df = read_dlc(out)
        # x, y, z and their standard deviations x_std, y_std, z_std per keypoint
        assert df.columns.get_level_values(1)[:6].tolist() == [
            "x",
            "y",
            "z",
            "x_std",
            "y_std",
            "z_std",
        ]
        lifted = _xyz(df).reshape(session.poses.shape)
        assert_allclose(lifted, expected, atol=1e-6)
        assert_allclose(lifted[..., :2], session.poses[..., :2], atol=1e-9)
    assert "3D error against the file's own poses" in capsys.readouterr().out


def test_fit_with_calibration_lifts_bottom_pixels(files, calibration, tmp_path):
    model = tmp_path / "pixels.skops"
    args = ["fit", str(files["root"] / "truth3d.h5"), "--calibration", str(calibration)]
    assert main([*args, "--out", str(model), *TINY]) == 0
    out = tmp_path / "lifted.csv"
    assert main(["lift", str(model), str(files["root"] / "det_bottom.h5"), "--out", str(out)]) == 0
    df = read_dlc(out)
    lifted = _xyz(df).reshape(files["session"].poses.shape)
    err_xy = np.linalg.norm(lifted[..., :2] - files["session"].poses[..., :2], axis=-1)
    assert np.median(err_xy) < 5.0  # floor map + fills, no side camera at all
    assert (df.xs("z_std", level=1, axis=1).to_numpy() > 0).all()  # the lifted height's std


def test_fit_calibration_needs_the_bottom_view(files, calibration, tmp_path, capsys):
    args = ["fit", str(files["root"] / "truth3d.h5"), "--view", "xz", "--calibration"]
    assert main([*args, str(calibration), "--out", str(tmp_path / "m.skops"), *TINY]) == 1
    assert "it needs --view xy" in _error_line(capsys, "fit")


def test_lift_several_inputs_need_a_stem(files, model, tmp_path, capsys):
    inputs = [str(files["root"] / "truth3d.h5"), str(files["root"] / "truth_xy.csv")]
    assert main(["lift", str(model), *inputs, "--out", str(tmp_path / "o.h5")]) == 1
    assert "put '{stem}' in --out" in _error_line(capsys, "lift")
    assert main(["lift", str(model), *inputs, "--out", str(tmp_path / "l_{stem}.h5")]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["l_truth3d.h5", "l_truth_xy.h5"]


def _sleap_analysis_file(path, poses, keypoints, score):
    """A SLEAP analysis .h5 of one track: x, y of ``poses``, every point scored ``score``."""
    import h5py

    n_frames, n_nodes = poses.shape[:2]
    with h5py.File(path, "w") as f:
        f.create_dataset("tracks", data=poses[..., :2].transpose(2, 1, 0)[None])
        f.create_dataset("node_names", data=[k.encode() for k in keypoints])
        f.create_dataset("point_scores", data=np.full((1, n_nodes, n_frames), score))
    return path


def test_lift_reads_sleap_with_threshold_0_by_default(files, model, tmp_path, capsys):
    session = files["session"]
    sleap = _sleap_analysis_file(tmp_path / "bottom.h5", session.poses, session.keypoints, 0.3)
    from_labels, from_sleap = tmp_path / "labels.h5", tmp_path / "sleap.h5"
    assert (
        main(["lift", str(model), str(files["root"] / "truth_xy.csv"), "--out", str(from_labels)])
        == 0
    )
    # SLEAP scores are not probabilities: 0.3 is a good point, kept by the default threshold 0.
    assert main(["lift", str(model), str(sleap), "--out", str(from_sleap)]) == 0
    assert_allclose(read_dlc(from_sleap).to_numpy(), read_dlc(from_labels).to_numpy())
    out = tmp_path / "o.h5"
    assert (
        main(["lift", str(model), str(sleap), "--likelihood-threshold", "0.6", "--out", str(out)])
        == 1
    )
    assert "have no reliable value in any frame" in _error_line(capsys, "lift")
    assert (
        main(["lift", str(model), str(sleap), "--likelihood-threshold", "60", "--out", str(out)])
        == 1
    )
    assert "must be a number in [0, 1], got 60 (a percentage?" in _error_line(capsys, "lift")
    assert not out.exists()


@pytest.mark.parametrize(
    ("case", "message"),
    [
        ("text", "is not an sklift model"),
        ("other_pickle", "pass --trust-pickle"),
        ("missing", "model file not found"),
        ("missing_keypoint", "lacks keypoint(s) ['tailbase']"),
        ("exists", "exists; pass --force"),
    ],
)
def test_lift_bad_input(files, model, tmp_path, capsys, case, message):
    model_path, data = model, files["root"] / "truth3d.h5"
    out = tmp_path / "out.h5"
    if case == "text":
        model_path = tmp_path / "m.skops"
        model_path.write_text("hello")
    elif case == "other_pickle":
        model_path = tmp_path / "m.joblib"
        joblib.dump({"estimator": None}, model_path)
    elif case == "missing":
        model_path = tmp_path / "none.skops"
    elif case == "missing_keypoint":
        data = tmp_path / "no_tail.h5"
        write_dlc(read_dlc(files["root"] / "truth3d.h5").drop(columns="tailbase", level=0), data)
    elif case == "exists":
        out.write_text("keep me")
    before = {p: p.stat().st_mtime for p in tmp_path.iterdir()}
    assert main(["lift", str(model_path), str(data), "--out", str(out)]) == 1
    assert message in _error_line(capsys, "lift")
    assert {p: p.stat().st_mtime for p in tmp_path.iterdir()} == before


def test_lift_refuses_2d_input_for_a_side_view_model(files, tmp_path, capsys):
    model = tmp_path / "side.skops"
    args = ["fit", str(files["root"] / "truth3d.h5"), "--view", "xz45", "--model", "linear"]
    assert main([*args, "--out", str(model), *TINY]) == 0
    out = tmp_path / "o.h5"
    assert main(["lift", str(model), str(files["root"] / "truth_xy.csv"), "--out", str(out)]) == 1
    assert "pass a 3D file" in _error_line(capsys, "lift")
    assert main(["lift", str(model), str(files["root"] / "truth3d.h5"), "--out", str(out)]) == 0
    lifted = _xyz(read_dlc(out)).reshape(files["session"].poses.shape)
    assert np.isfinite(lifted).all()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--view", "xy", "--nose", "snout"], "--nose 'snout' is not a keypoint"),
        (["--model", "linear", "--window", "9"], "--channels and --window are for --model"),
        (["--keypoints", "nose,wing"], "unknown keypoint(s) ['wing']"),
        (["--keypoints", "nose,ear_left"], "must include the nose and tail base"),
        (["--epochs", "0"], "--epochs must be at least 1, got 0"),
        (["--batch-size", "1"], "--batch-size must be at least 2, got 1"),
        (["--channels", "-1"], "--channels must be at least 1, got -1"),
        (["--model", "linear", "--hidden", "0"], "--hidden must be at least 1, got 0"),
    ],
)
def test_fit_bad_input(files, tmp_path, capsys, args, message):
    out = tmp_path / "m.skops"
    assert main(["fit", str(files["root"] / "truth3d.h5"), *TINY, *args, "--out", str(out)]) == 1
    assert message in _error_line(capsys, "fit")
    assert not out.exists()


def test_fit_on_one_frame_says_it_needs_two(files, tmp_path, capsys):
    # scikit-learn's "Found array with 1 sample(s) (shape=(1, 16))" named no file.
    one = tmp_path / "one.csv"
    write_dlc(read_dlc(files["root"] / "truth3d.h5").iloc[:1], one)
    out = tmp_path / "m.skops"
    assert main(["fit", str(one), "--out", str(out), *TINY]) == 1
    line = _error_line(capsys, "fit")
    assert f"{str(one)!r} has 1 frame; sklift fit needs at least 2 frames" in line
    assert not out.exists()


def test_fit_refuses_a_2d_file(files, tmp_path, capsys):
    out = tmp_path / "m.skops"
    assert main(["fit", str(files["root"] / "truth_xy.csv"), "--out", str(out), *TINY]) == 1
    assert "is not a 3D pose file" in _error_line(capsys, "fit")


# ----------------------------------------------------------------------------------------------
# evaluate and demo
# ----------------------------------------------------------------------------------------------


def test_evaluate_prints_and_writes_the_table(files, tmp_path, capsys):
    out = tmp_path / "table.md"
    args = ["evaluate", str(files["root"] / "truth3d.h5"), "--scenarios", "xy,xz45"]
    args += ["--preset", "small", "--splits", "2", "--threads", "1", "--paper", "--out", str(out)]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "(x,y)->z" in text and "(x,z)->y 45deg" in text
    assert "Temporal test (mm)" in text and "paper" in text
    assert "Paper protocol" in text and "Blocked protocol" in text and "Mean-pose baseline" in text
    assert out.read_text().startswith("Paper protocol")
    assert "| Scenario " in out.read_text()


def test_evaluate_bad_scenario(files, capsys):
    assert main(["evaluate", str(files["root"] / "truth3d.h5"), "--scenarios", "xy,top"]) == 1
    assert "unknown scenario(s) ['top']" in _error_line(capsys, "evaluate")
    assert main(["evaluate", str(files["root"] / "truth3d.h5"), "--splits", "0"]) == 1
    assert "--splits: The 'n_splits' parameter" in _error_line(capsys, "evaluate")


def test_evaluate_options_are_the_settings_of_evaluate_scenarios():
    from sklift._cli._evaluate import _settings
    from sklift.cli import _parser
    from sklift.model_selection import ScenarioSettings

    args = _parser().parse_args(["evaluate", "p.h5", "--models", "linear", "--epochs", "2"])
    settings = _settings(args)
    # What the options leave out is ScenarioSettings' default, spelled there only.
    default = ScenarioSettings()
    assert settings.scenarios == default.scenarios and settings.preset == default.preset
    assert settings.random_state == default.random_state and settings.n_splits is None
    assert settings.models == ("linear",)
    assert settings.lifter_params == {"linear": {"max_epochs": 2}}
    args = _parser().parse_args(["evaluate", "p.h5", "--splits", "4", "--keypoints", "a,b"])
    assert (_settings(args).n_splits, _settings(args).select) == (4, ["a", "b"])


def test_demo_quick_writes_model_poses_and_figures(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--quick", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "Orthogonal triangulation" in text and "real mouse, blocked" in text
    assert "blocked / paper" in text
    assert "github.com/talmolab/stac-mjx" in text
    # Each keypoint's held-out error beside the mean-pose baseline; the bottom view hardly
    # sees the back (Head, Neck, Trunk, Spine: filled in most frames), and says so.
    assert "mean pose (mm)" in text and "filled %" in text and "hardly seen" in text
    assert "the view hardly sees" in text and "Spine" in text.split("the view hardly sees")[1]
    for name in (
        "bottom_lifter.skops",
        "poses3d_real_mouse.h5",
        "calibration/calibration.json",
        "results.md",
        "README.txt",
        "summary.json",
    ):
        assert (out / name).is_file(), name
    for fig in ("calibration", "pose_lifted", "error_per_keypoint", "coverage", "lifting"):
        assert (out / "figures" / f"{fig}.png").stat().st_size > 10_000
    assert (out / "figures" / "lifted.gif").stat().st_size > 10_000
    results = (out / "results.md").read_text()
    assert "real mouse, paper" in results and "real mouse, blocked" in results
    assert "Per keypoint, beside the mean-pose baseline" in results
    summary = json.loads((out / "summary.json").read_text())
    assert "(mean)" in summary["final_model"]["per_keypoint"]
    poses = read_dlc(out / "poses3d_real_mouse.h5")
    assert poses.shape == (600, 34 * 5)
    # The saved model is an sklift model: `sklift lift` applies it to the 3D file.
    lifted = tmp_path / "lifted.h5"
    assert (
        main(
            [
                "lift",
                str(out / "bottom_lifter.skops"),
                str(out / "poses3d_real_mouse.h5"),
                "--out",
                str(lifted),
            ]
        )
        == 0
    )
    # A folder of an earlier demo is replaced; any other existing path needs --force.
    (out / "stale.txt").write_text("from an earlier run")
    assert main(["demo", "--quick", "--no-figures", "--out", str(out)]) == 0
    assert not (out / "stale.txt").exists() and not (out / "figures").exists()
    other = tmp_path / "mine"
    other.mkdir()
    assert main(["demo", "--quick", "--out", str(other)]) == 1
    assert "exists; pass --force" in _error_line(capsys, "demo")
    assert list(other.iterdir()) == []
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


# ----------------------------------------------------------------------------------------------
# The DLT method and the OpenCV board calibration
# ----------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def anipose_toml(files):
    from sklift.io import write_anipose_calibration

    path = files["root"] / "calibration.toml"
    write_anipose_calibration(list(files["session"].rig), path)
    return path


def test_triangulate_dlt_matches_the_python_api(files, anipose_toml, tmp_path, capsys):
    from sklift.io import read_anipose_calibration
    from sklift.triangulation import DLTTriangulator

    out = tmp_path / "poses.h5"
    args = ["triangulate", *_pairs(files["root"], "det_"), "--calibration", str(anipose_toml)]
    assert main([*args, "--out", str(out)]) == 0  # the method follows the .toml
    text = capsys.readouterr().out
    assert "Coverage (dlt" in text and "median_error_px" in text
    df = read_dlc(out)
    assert list(dict.fromkeys(df.columns.get_level_values(1))) == ["x", "y", "z", "error", "ncams"]
    session = files["session"]
    tri = DLTTriangulator(read_anipose_calibration(anipose_toml)).fit(session.detections)
    result = tri.triangulate(session.detections)
    xyz = df.loc[:, [(k, c) for k in session.keypoints for c in "xyz"]].to_numpy()
    assert_allclose(xyz.reshape(result.points.shape), result.points, equal_nan=True)
    assert_allclose(
        df.xs("error", axis=1, level=1).to_numpy(), result.reprojection_error, equal_nan=True
    )
    ok = np.isfinite(result.points).all(axis=-1)
    assert np.median(np.linalg.norm(result.points - session.poses, axis=-1)[ok]) < 2.0


def test_triangulate_dlt_needs_every_calibrated_camera(files, anipose_toml, tmp_path, capsys):
    pairs = _pairs(files["root"], "det_", cameras=CAMERAS[:3])
    out = tmp_path / "poses.h5"
    assert main(["triangulate", *pairs, "--calibration", str(anipose_toml), "--out", str(out)]) == 1
    assert "camera(s) ['side3', 'side4'] of the calibration" in _error_line(capsys, "triangulate")
    assert not out.exists()
    # --method orthogonal on an anipose file: a clear error, not a traceback.
    assert (
        main(
            [
                "triangulate",
                *_pairs(files["root"], "det_"),
                "--calibration",
                str(anipose_toml),
                "--method",
                "orthogonal",
                "--out",
                str(out),
            ]
        )
        == 1
    )
    assert "is not an sklift calibration file (JSON)" in _error_line(capsys, "triangulate")


@pytest.fixture(scope="module")
def board_images(tmp_path_factory):
    """Rendered checkerboard views of two cameras 180 mm apart, as PNG folders."""
    import cv2

    from sklift.cameras import Camera, Checkerboard

    root = tmp_path_factory.mktemp("board")
    board = Checkerboard(7, 6, square_size=25.0)
    K = [[700.0, 0, 319.5], [0, 700.0, 239.5], [0, 0, 1]]
    cams = []
    for name, x, yaw in (("left", -90.0, 0.15), ("right", 90.0, -0.15)):
        R = cv2.Rodrigues(np.array([0.0, yaw, 0.0]))[0]
        cams.append(Camera(name, K, None, R, -R @ np.array([x, 0.0, 0.0]), size=(640, 480)))
    rng = np.random.default_rng(0)
    for cam in cams:
        (root / cam.name).mkdir()
    for i in range(10):
        rvec = rng.normal(0.0, 0.25, 3)
        tvec = np.array([-75.0, -62.0, 600.0]) + rng.normal(0.0, [30.0, 20.0, 40.0])
        for cam in cams:
            cv2.imwrite(str(root / cam.name / f"view{i:02d}.png"), board.render(cam, rvec, tvec))
    return root, cams


def test_calibrate_board_writes_an_anipose_file(board_images, tmp_path, capsys):
    from sklift.io import read_anipose_calibration

    root, cams = board_images
    out = tmp_path / "cal.toml"
    args = ["calibrate", "board", f"left={root / 'left'}", f"right={root / 'right'}"]
    assert main([*args, "--board", "7x6", "--square", "25", "--out", str(out)]) == 0
    assert "reprojection_error_px" in capsys.readouterr().out
    est = read_anipose_calibration(out)
    assert [c.name for c in est] == ["left", "right"]
    baseline = np.linalg.norm(est[1].center - est[0].center)
    assert abs(baseline - 180.0) < 2.0  # mm, from the 25 mm squares


@pytest.mark.parametrize(
    ("case", "message"),
    [
        ("missing_folder", "camera 'right': folder not found"),
        ("empty_folder", "no images"),
        ("counts", "cameras have different numbers of images"),
        ("board", "expected COLSxROWS"),
    ],
)
def test_calibrate_board_bad_input(board_images, tmp_path, capsys, case, message):
    import shutil

    root, _ = board_images
    left, right = root / "left", root / "right"
    board = "7x6"
    if case == "missing_folder":
        right = tmp_path / "nope"
    elif case == "empty_folder":
        right = tmp_path / "empty"
        right.mkdir()
    elif case == "counts":
        right = tmp_path / "few"
        right.mkdir()
        for p in sorted((root / "right").iterdir())[:4]:
            shutil.copy(p, right / p.name)
    elif case == "board":
        board = "7by6"
    out = tmp_path / "cal.toml"
    args = ["calibrate", "board", f"left={left}", f"right={right}", "--board", board]
    code = main([*args, "--square", "25", "--out", str(out)])
    if case == "board":
        assert code == 2 and message in capsys.readouterr().err
    else:
        assert code == 1
        assert message in _error_line(capsys, "calibrate board")
    assert not out.exists()


def test_triangulate_options_reach_the_triangulators(files, calibration, anipose_toml, tmp_path):
    from sklift.io import read_anipose_calibration
    from sklift.triangulation import DLTTriangulator

    session = files["session"]
    pairs = _pairs(files["root"], "det_")
    out = tmp_path / "ortho.h5"
    cal = ["--calibration", str(calibration)]
    assert main(["triangulate", *pairs, *cal, "--outlier-threshold", "5", "--out", str(out)]) == 0
    tri = read_orthogonal_calibration(calibration, outlier_threshold=5.0)
    result = tri.fit(session.detections).triangulate(session.detections)
    xyz = read_dlc(out).loc[:, [(k, c) for k in session.keypoints for c in "xyz"]].to_numpy()
    assert_allclose(xyz.reshape(result.poses.shape), result.poses)
    out = tmp_path / "dlt.h5"
    cal = ["--calibration", str(anipose_toml)]
    assert main(["triangulate", *pairs, *cal, "--refine", "--jobs", "2", "--out", str(out)]) == 0
    tri = DLTTriangulator(read_anipose_calibration(anipose_toml), refine=True)
    points = tri.fit(session.detections).transform(session.detections)
    xyz = read_dlc(out).loc[:, [(k, c) for k in session.keypoints for c in "xyz"]].to_numpy()
    assert_allclose(xyz, points, equal_nan=True)
    bad = ["triangulate", *pairs, "--calibration", str(calibration), "--out", str(out), "--force"]
    assert main([*bad, "--outlier-threshold", "-1"]) == 1
