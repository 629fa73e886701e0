import subprocess
import sys
from collections import deque

import numpy as np
import pandas as pd
import pytest
from numpy.testing import assert_allclose

matplotlib = pytest.importorskip("matplotlib")
matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from sklearn.linear_model import LinearRegression, Ridge  # noqa: E402
from sklearn.pipeline import make_pipeline  # noqa: E402
from sklearn.preprocessing import PolynomialFeatures  # noqa: E402

import sklift.plotting as skplt  # noqa: E402
from sklift.datasets import (  # noqa: E402
    coverage_report,
    load_mouse3d,
    make_rig,
    make_rodent_motion,
    simulate_calibration_session,
    simulate_session,
)
from sklift.datasets._motion import MOTION_KEYPOINTS  # noqa: E402
from sklift.metrics import per_keypoint_error  # noqa: E402
from sklift.model_selection import ChunkShuffleSplit, evaluate_lifter  # noqa: E402
from sklift.plotting import (  # noqa: E402
    get_skeleton,
    plot_coverage,
    plot_error_per_keypoint,
    plot_evaluation,
    plot_height_calibration,
    plot_pose_3d,
    plot_pose_comparison,
    plot_rig,
    plot_trajectories,
    plot_window_sweep,
)
from sklift.plotting._skeleton import SKELETONS  # noqa: E402
from sklift.utils import make_feature_names  # noqa: E402

SIM_KEYPOINTS = list(MOTION_KEYPOINTS)


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


@pytest.fixture(scope="module")
def mouse():
    return load_mouse3d()


@pytest.fixture(scope="module")
def motion():
    return make_rodent_motion(120, random_state=0)


@pytest.fixture(scope="module")
def calibration():
    """Side-camera height calibration data [v, x, y] -> height, and a quadratic fit."""
    calib = simulate_calibration_session(n_positions=40, random_state=0)
    markers = [k for k in calib.keypoints if k.startswith("marker")]
    v = calib.detections["side1"].xs("y", axis=1, level="coord")[markers].to_numpy()
    X = np.column_stack([v.ravel(), np.repeat(calib.positions, len(markers), axis=0)])
    y = np.tile(calib.heights, len(calib.positions))
    model = make_pipeline(PolynomialFeatures(2), LinearRegression()).fit(X, y)
    return calib, X, y, model


def _is_tree(edges, nodes):
    nodes = set(nodes)
    if len(edges) != len(nodes) - 1 or len({frozenset(e) for e in edges}) != len(edges):
        return False
    adjacency = {n: [] for n in nodes}
    for a, b in edges:
        adjacency[a].append(b)
        adjacency[b].append(a)
    start = next(iter(nodes))
    seen, queue = {start}, deque([start])
    while queue:
        for nxt in adjacency[queue.popleft()]:
            if nxt not in seen:
                seen.add(nxt)
                queue.append(nxt)
    return seen == nodes


def _frustums(ax):
    return [c for c in ax.collections if c.get_gid() == "frustum"]


# --------------------------------------------------------------------------- optional dependency


def test_import_without_matplotlib_then_clear_error():
    code = (
        "import sys\n"
        "class Block:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name.split('.')[0] in ('matplotlib', 'mpl_toolkits'):\n"
        "            raise ImportError('blocked: ' + name)\n"
        "sys.meta_path.insert(0, Block())\n"
        "import sklift.plotting\n"
        "assert 'matplotlib' not in sys.modules\n"
        "print(len(sklift.plotting.get_skeleton(['nose', 'ear_left'])))\n"
        "try:\n"
        "    sklift.plotting.plot_pose_3d([[0.0, 0.0, 0.0]])\n"
        "except ImportError as exc:\n"
        "    print(exc)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=60
    ).stdout
    assert out.splitlines()[0] == "1"
    assert "pip install matplotlib" in out


_N_ARGS = {"plot_height_calibration": 3, "plot_pose_comparison": 2}


@pytest.mark.parametrize("name", [n for n in skplt.__all__ if n.startswith("plot_")])
def test_plot_functions_raise_import_error_without_matplotlib(name, monkeypatch):
    monkeypatch.setitem(sys.modules, "matplotlib.pyplot", None)
    with pytest.raises(ImportError, match=r"pip install matplotlib"):
        getattr(skplt, name)(*[None] * _N_ARGS.get(name, 1))


def test_no_function_calls_show(monkeypatch, motion, mouse):
    def fail(*args, **kwargs):
        raise AssertionError("plt.show() was called")

    monkeypatch.setattr(plt, "show", fail)
    plot_pose_3d(motion.poses[0], motion.keypoints)
    plot_rig(make_rig())
    plot_trajectories(motion.poses, motion.keypoints, keypoint="nose")


# --------------------------------------------------------------------------- skeletons


@pytest.mark.parametrize("which", ["simulator", "mouse3d"])
def test_get_skeleton_is_a_tree_over_the_known_sets(which, mouse):
    keypoints = SIM_KEYPOINTS if which == "simulator" else list(mouse.keypoints)
    edges = get_skeleton(keypoints)
    assert all(a in keypoints and b in keypoints for a, b in edges)
    assert _is_tree(edges, keypoints)


def test_get_skeleton_real_mouse_bones_are_short(mouse):
    # Sensible bones join neighbouring body parts: none longer than about a third of the body.
    k = list(mouse.keypoints)
    lengths = {
        (a, b): np.linalg.norm(mouse.poses[:, k.index(a)] - mouse.poses[:, k.index(b)], axis=-1)
        for a, b in get_skeleton(k)
    }
    assert max(np.median(v) for v in lengths.values()) < 40.0
    assert ("Shoulder_L", "Elbow_L") in lengths and ("Lisfranc_R", "MTP_R") in lengths


def test_get_skeleton_real_data_sets(shared_data):
    pytest.importorskip("tables")
    dannce = [
        str(k) for k in np.load(shared_data / "dannce_mouse2_calibration_labels.npz")["keypoints"]
    ]
    assert _is_tree(get_skeleton(dannce), dannce)
    deepof = pd.read_hdf(shared_data / "dlc_topview_square_arena_deepof.h5")
    bodyparts = list(dict.fromkeys(deepof.columns.get_level_values("bodyparts")))
    assert _is_tree(get_skeleton(bodyparts), bodyparts)


def test_get_skeleton_every_builtin_set_is_a_tree():
    for bones in SKELETONS.values():
        nodes = list(dict.fromkeys(n for bone in bones for n in bone))
        assert _is_tree(get_skeleton(nodes), nodes)


@pytest.mark.parametrize("seed", range(5))
def test_get_skeleton_subset_bridges_into_a_tree(seed, mouse):
    rng = np.random.default_rng(seed)
    keep = list(rng.choice(mouse.keypoints, size=rng.integers(2, 30), replace=False))
    edges = get_skeleton(keep)
    assert _is_tree(edges, keep)
    direct = get_skeleton(keep, bridge=False)
    full = {frozenset(e) for e in get_skeleton(list(mouse.keypoints))}
    assert all(frozenset(e) in full for e in direct)
    assert all(a in keep and b in keep for a, b in direct)


def test_get_skeleton_keeps_user_spelling_and_order_free():
    edges = get_skeleton(["TAILBASE", "Nose", "hindpaw_left"])
    assert set(edges) == {("Nose", "TAILBASE"), ("TAILBASE", "hindpaw_left")}


def test_get_skeleton_unknown_and_bad_input():
    assert get_skeleton(["a", "b", "c"]) == []
    assert get_skeleton(["nose"]) == []
    assert get_skeleton([]) == []
    with pytest.raises(ValueError, match="sequence of keypoint names"):
        get_skeleton("nose")
    with pytest.raises(ValueError, match="unique"):
        get_skeleton(["nose", "nose"])


# --------------------------------------------------------------------------- 3D poses


@pytest.mark.parametrize("which", ["simulator", "mouse3d"])
def test_plot_pose_3d_one_line_per_bone(which, motion, mouse):
    data = motion if which == "simulator" else mouse
    ax = plot_pose_3d(data.poses[0], data.keypoints)
    assert ax.name == "3d"
    assert len(ax.lines) == len(get_skeleton(data.keypoints))
    scatters = [c for c in ax.collections if c.get_gid() != "sklift-floor"]
    assert len(scatters) == 1
    assert len([c for c in ax.collections if c.get_gid() == "sklift-floor"]) == 1
    a, b = get_skeleton(data.keypoints)[0]
    xs, ys, zs = ax.lines[0].get_data_3d()
    k = list(data.keypoints)
    assert_allclose(np.column_stack([xs, ys, zs]), data.poses[0][[k.index(a), k.index(b)]])


def test_plot_pose_3d_equal_aspect_and_floor_in_view(motion):
    pose = motion.poses[0] + [0, 0, 50.0]
    ax = plot_pose_3d(pose, motion.keypoints)
    spans = [np.ptp(lim) for lim in (ax.get_xlim(), ax.get_ylim(), ax.get_zlim())]
    assert_allclose(spans, spans[0])
    lo, hi = ax.get_zlim()
    assert lo <= 0 <= hi
    assert lo <= pose[:, 2].min() and pose[:, 2].max() <= hi


def test_plot_pose_3d_flat_equals_structured(motion):
    ax1 = plot_pose_3d(motion.poses[3], motion.keypoints)
    ax2 = plot_pose_3d(motion.poses[3].ravel(), motion.keypoints)
    ax3 = plot_pose_3d(motion.poses[3].reshape(1, -1), motion.keypoints)
    for other in (ax2, ax3):
        for l1, l2 in zip(ax1.lines, other.lines, strict=True):
            assert_allclose(np.array(l1.get_data_3d()), np.array(l2.get_data_3d()))


def test_plot_pose_3d_overlay_on_same_axes(motion):
    far = motion.poses[0] + [300.0, 0.0, 0.0]
    ax = plot_pose_3d(motion.poses[0], motion.keypoints, label="truth")
    same = plot_pose_3d(far, motion.keypoints, ax=ax, linestyle="--", label="estimate")
    assert same is ax
    assert len(ax.lines) == 14
    assert ax.lines[7].get_linestyle() == "--"
    assert ax.lines[0].get_color() != ax.lines[7].get_color()
    lo, hi = ax.get_xlim()
    assert lo <= motion.poses[0][:, 0].min() and far[:, 0].max() <= hi
    assert len([c for c in ax.collections if c.get_gid() == "sklift-floor"]) == 1
    labels = [t.get_text() for t in ax.legend().get_texts()]
    assert labels == ["truth", "estimate"]


def test_plot_pose_3d_series_with_feature_names_and_custom_skeleton(motion):
    names = make_feature_names(motion.keypoints)
    series = pd.Series(motion.poses[0].ravel(), index=names)
    ax = plot_pose_3d(series)
    assert len(ax.lines) == 7
    ax = plot_pose_3d(motion.poses[0], motion.keypoints, skeleton=[("nose", "tailbase")])
    assert len(ax.lines) == 1
    ax = plot_pose_3d(motion.poses[0], skeleton=[(0, 7), (0, 1)])
    assert len(ax.lines) == 2
    ax = plot_pose_3d(motion.poses[0], skeleton=None, marker=None)
    assert len(ax.lines) == 0 and len(ax.collections) == 1  # the floor only


def test_plot_pose_3d_missing_keypoint_and_input_unchanged(motion):
    pose = motion.poses[0].copy()
    pose[2] = np.nan
    before = pose.copy()
    ax = plot_pose_3d(pose, motion.keypoints)
    assert len(ax.lines) == 7
    assert np.all(np.isfinite(ax.get_xlim()))
    assert_allclose(pose, before)


@pytest.mark.parametrize(
    "pose, match",
    [
        (np.zeros((8, 2)), r"shape \(n_keypoints, 3\)"),
        (np.zeros((2, 8, 3)), r"pick a frame"),
        (np.zeros(7), r"shape \(n_keypoints, 3\)"),
        (np.zeros((8, 3, 1)), r"shape \(n_keypoints, 3\)"),
        (np.full((8, 3), np.inf), r"inf"),
        ([["a", "b", "c"]], r"numeric"),
    ],
)
def test_plot_pose_3d_rejects_bad_shapes(pose, match):
    with pytest.raises(ValueError, match=match):
        plot_pose_3d(pose)
    assert not plt.get_fignums()  # no figure left behind


def test_plot_pose_3d_rejects_bad_arguments(motion):
    pose = motion.poses[0]
    with pytest.raises(ValueError, match="3 keypoint names for a pose of 8"):
        plot_pose_3d(pose, ["a", "b", "c"])
    with pytest.raises(ValueError, match="Unknown keypoint"):
        plot_pose_3d(pose, motion.keypoints, skeleton=[("nose", "tail")])
    with pytest.raises(ValueError, match=r"indices must be in \[0, 8\)"):
        plot_pose_3d(pose, skeleton=[(0, 8)])
    with pytest.raises(ValueError, match="skeleton must be 'auto'"):
        plot_pose_3d(pose, skeleton="mouse")
    with pytest.raises(ValueError, match="needs keypoints"):
        plot_pose_3d(pose, skeleton=[("nose", "tailbase")])
    _, flat_ax = plt.subplots()
    with pytest.raises(ValueError, match="3D Axes"):
        plot_pose_3d(pose, ax=flat_ax)


def test_plot_pose_comparison_errors_and_legend(mouse):
    rng = np.random.default_rng(0)
    true = mouse.poses[10]
    pred = true + rng.normal(0.0, 2.0, true.shape)
    pred[0] = np.nan
    ax = plot_pose_comparison(true, pred, mouse.keypoints)
    n_bones = len(get_skeleton(mouse.keypoints))
    assert len(ax.lines) == 2 * n_bones
    errors = [c for c in ax.collections if "error" in str(c.get_label())]
    assert len(errors) == 1
    assert len(errors[0]._segments3d) == 33  # the missing keypoint has no error line
    mean = np.linalg.norm(true[1:] - pred[1:], axis=1).mean()
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels == ["true", "lifted", f"error (mean {mean:.1f} mm)"]
    with pytest.raises(ValueError, match="pred_pose must have the shape"):
        plot_pose_comparison(true, pred[:5], None)
    with pytest.raises(ValueError, match="labels must be two"):
        plot_pose_comparison(true, pred, mouse.keypoints, labels=("a",))


# --------------------------------------------------------------------------- trajectories


def test_plot_trajectories_panels_and_lines(motion):
    axes = plot_trajectories(motion.poses, motion.keypoints, keypoint=["nose", "tailbase"], fps=50)
    assert len(axes) == 3
    assert all(len(a.lines) == 2 for a in axes)
    t, z = axes[2].lines[1].get_data()
    assert_allclose(t, np.arange(120) / 50)
    assert_allclose(z, motion.poses[:, 7, 2])
    assert axes[2].get_xlabel() == "time (s)"
    assert [a.get_ylabel() for a in axes] == ["x (mm)", "y (mm)", "z (mm)"]


def test_plot_trajectories_true_vs_lifted_depth(motion):
    lifted = motion.poses + 1.0
    ax = plot_trajectories(
        {"true": motion.poses, "lifted": lifted}, motion.keypoints, keypoint="nose", coords="z"
    )
    assert len(ax.lines) == 2
    assert ax.lines[0].get_color() == ax.lines[1].get_color()
    assert ax.lines[0].get_linestyle() != ax.lines[1].get_linestyle()
    assert_allclose(ax.lines[1].get_ydata(), lifted[:, 0, 2])
    assert ax.get_xlabel() == "frame"


def test_plot_trajectories_depth_only_dataframe(motion):
    depth = pd.DataFrame(motion.poses[..., 2], columns=[f"{k}_z" for k in motion.keypoints])
    ax = plot_trajectories(depth)
    assert len(ax.lines) == 8 and ax.get_ylabel() == "z (mm)"
    ax = plot_trajectories(motion.poses[..., 2], motion.keypoints)  # flat, one coordinate
    assert len(ax.lines) == 8 and ax.get_ylabel() == "depth (mm)"


def test_plot_trajectories_given_axes(motion):
    fig, axes = plt.subplots(2)
    out = plot_trajectories(motion.poses, motion.keypoints, coords=["x", "z"], ax=axes)
    assert list(out) == list(axes)
    with pytest.raises(ValueError, match="got 2 Axes for 3 coordinate"):
        plot_trajectories(motion.poses, motion.keypoints, ax=axes)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"keypoint": "tail"}, "Unknown keypoint"),
        ({"coords": "w"}, "Unknown coordinate"),
        ({"fps": -1}, "fps must be a positive"),
    ],
)
def test_plot_trajectories_rejects_bad_arguments(kwargs, match, motion):
    with pytest.raises(ValueError, match=match):
        plot_trajectories(motion.poses, motion.keypoints, **kwargs)


def test_plot_trajectories_rejects_bad_shapes(motion):
    with pytest.raises(ValueError, match="same shape"):
        plot_trajectories({"a": motion.poses, "b": motion.poses[:10]}, motion.keypoints)
    with pytest.raises(ValueError, match="do not divide into 8 keypoints"):
        plot_trajectories(np.zeros((10, 12)), motion.keypoints)
    with pytest.raises(ValueError, match=r"shape \(n_frames, n_keypoints, n_dims\)"):
        plot_trajectories(np.zeros((2, 2, 2, 2)))
    with pytest.raises(ValueError, match="got 3 keypoint names for poses of 8"):
        plot_trajectories(motion.poses, ["a", "b", "c"])


# --------------------------------------------------------------------------- height calibration


def test_plot_height_calibration_colours_by_camera_distance(calibration):
    calib, X, y, model = calibration
    camera = calib.rig["side1"]
    ax = plot_height_calibration(model, X, y, camera=camera)
    points = ax.collections[0]
    assert_allclose(points.get_offsets(), np.column_stack([X[:, 0], y]))
    assert_allclose(points.get_array(), np.hypot(*(X[:, 1:3] - camera.center[:2]).T))
    assert len(ax.lines) == 3
    # Each curve is the fitted function of v at one marker's floor position.
    v, h = ax.lines[0].get_data()
    distance = np.asarray(points.get_array())
    row = np.abs(distance - np.quantile(distance, 0.1)).argmin()
    query = np.column_stack([v, np.repeat(X[row, 1:][None], len(v), axis=0)])
    assert_allclose(h, model.predict(query))
    # The markers of every height lie close to their curve (the fit is good).
    assert np.abs(model.predict(X) - y).max() < 2.0


def test_plot_height_calibration_without_camera_or_calibrator(calibration):
    _, X, y, model = calibration
    ax = plot_height_calibration(model, X, y, n_curves=5)
    assert_allclose(ax.collections[0].get_array(), X[:, 1])
    assert len(ax.lines) == 5
    ax = plot_height_calibration(None, X, y)
    assert len(ax.lines) == 0
    ax = plot_height_calibration(LinearRegression().fit(X[:, :1], y), X[:, 0], y)
    assert len(ax.lines) == 1


def test_plot_height_calibration_dataframe_and_position(calibration):
    calib, X, y, _ = calibration
    frame = pd.DataFrame(X, columns=["v", "x", "y"])
    model = make_pipeline(PolynomialFeatures(2), LinearRegression()).fit(frame, y)
    ax = plot_height_calibration(model, frame, pd.Series(y), camera=[520.0, 0.0])
    assert len(ax.lines) == 3
    assert "d = " in ax.lines[0].get_label()


@pytest.mark.parametrize(
    "change, match",
    [
        ({"y": np.zeros(3)}, "one height per row"),
        ({"X": np.zeros((2, 2, 2))}, r"shape \(n_samples, n_features\)"),
        ({"calibrator": object()}, "predict"),
        ({"camera": [1.0]}, "camera must be"),
        ({"n_curves": -1}, "n_curves"),
    ],
)
def test_plot_height_calibration_rejects_bad_input(change, match, calibration):
    _, X, y, model = calibration
    kwargs = {"calibrator": model, "X": X, "y": y, "camera": None, **change}
    with pytest.raises(ValueError, match=match):
        plot_height_calibration(
            kwargs.pop("calibrator"), kwargs.pop("X"), kwargs.pop("y"), **kwargs
        )


def test_plot_height_calibration_camera_needs_floor_position(calibration):
    calib, X, y, _ = calibration
    with pytest.raises(ValueError, match="floor position in columns 1 and 2"):
        plot_height_calibration(None, X[:, :2], y, camera=calib.rig["side1"])


# --------------------------------------------------------------------------- rig


def test_plot_rig_cameras_frustums_and_arena(motion):
    rig = make_rig()
    ax = plot_rig(rig)
    assert ax.name == "3d"
    frustums = _frustums(ax)
    assert len(frustums) == len(rig)
    for cam, coll in zip(rig, frustums, strict=True):
        segments = np.asarray(coll._segments3d)
        assert segments.shape == (8, 2, 3)
        assert_allclose(segments[:4, 0], np.broadcast_to(cam.center, (4, 3)))  # apex
        # The pyramid opens along the optical axis.
        assert np.all((segments[:4, 1] - cam.center) @ cam.R[2] > 0)
    assert [t.get_text() for t in ax.texts] == list(rig.camera_names)
    arena = [ln for ln in ax.lines if ln.get_label() == "arena"]
    assert len(arena) == 1
    x, y, _ = arena[0].get_data_3d()
    assert_allclose(np.hypot(x, y), rig.arena_radius)
    ax = plot_rig(rig, pose=motion.poses[0], keypoints=motion.keypoints)
    assert len(ax.lines) == 1 + 7


def test_plot_rig_list_of_cameras_and_bad_input():
    cams = list(make_rig())[:2]
    ax = plot_rig(cams)
    assert len(_frustums(ax)) == 2 and not ax.lines
    assert len(_frustums(plot_rig(cams[0], arena_radius=100.0))) == 1
    ax = plot_rig([cams[0].replace(size=None)])  # image size from the principal point
    assert np.isfinite(np.asarray(_frustums(ax)[0]._segments3d)).all()
    with pytest.raises(ValueError, match="sequence of sklift.cameras.Camera"):
        plot_rig([1, 2])
    with pytest.raises(ValueError, match="sequence of sklift.cameras.Camera"):
        plot_rig([])
    with pytest.raises(ValueError, match="arena_radius"):
        plot_rig(cams, arena_radius=-1)
    with pytest.raises(ValueError, match="frustum_depth"):
        plot_rig(cams, frustum_depth=0)


# --------------------------------------------------------------------------- errors per keypoint


@pytest.fixture(scope="module")
def keypoint_errors(mouse):
    rng = np.random.default_rng(0)
    cols = make_feature_names(mouse.keypoints)
    y_true = pd.DataFrame(mouse.poses[:40].reshape(40, -1), columns=cols)
    y_pred = y_true + rng.normal(0.0, 1.0, y_true.shape) * np.linspace(0.5, 3.0, y_true.shape[1])
    return per_keypoint_error(y_true, y_pred)


def test_plot_error_per_keypoint_keypoint_order(keypoint_errors):
    ax = plot_error_per_keypoint(keypoint_errors)
    assert len(ax.patches) == 34
    assert [t.get_text() for t in ax.get_yticklabels()] == list(keypoint_errors.index)
    widths = [p.get_width() for p in ax.patches]
    assert_allclose(widths, keypoint_errors.to_numpy())
    assert ax.get_xlabel() == "error (mm)"
    mean_line = [ln for ln in ax.lines if ln.get_label().startswith("mean")]
    assert_allclose(mean_line[0].get_xdata()[0], keypoint_errors.mean())


def test_plot_error_per_keypoint_sorted(keypoint_errors):
    ax = plot_error_per_keypoint(keypoint_errors, sort=True, unit="px", show_mean=False)
    expected = keypoint_errors.sort_values(ascending=False)
    assert [t.get_text() for t in ax.get_yticklabels()] == list(expected.index)
    assert_allclose([p.get_width() for p in ax.patches], expected.to_numpy())
    assert ax.get_xlabel() == "error (px)"


def test_plot_error_per_keypoint_array_and_groups(keypoint_errors):
    values = keypoint_errors.to_numpy()
    names = list(keypoint_errors.index)
    ax = plot_error_per_keypoint(values, names)
    assert [t.get_text() for t in ax.get_yticklabels()] == names
    ax = plot_error_per_keypoint({"linear": values, "temporal": values / 2}, names)
    assert len(ax.patches) == 68
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["linear", "temporal"]
    ax = plot_error_per_keypoint(values)
    assert ax.get_yticklabels()[0].get_text() == "kp0"


def test_plot_error_per_keypoint_rejects_bad_input(keypoint_errors):
    with pytest.raises(ValueError, match=r"shape \(n_keypoints,\)"):
        plot_error_per_keypoint(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="2 keypoint names for 34 errors"):
        plot_error_per_keypoint(keypoint_errors, ["a", "b"])
    with pytest.raises(ValueError, match="empty dict"):
        plot_error_per_keypoint({})


# --------------------------------------------------------------------------- coverage


def test_plot_coverage_simulator_report_heatmap():
    report = coverage_report(simulate_session(n_frames=60, random_state=0))
    ax = plot_coverage(report)
    assert len(ax.images) == 1
    assert_allclose(ax.images[0].get_array(), report.to_numpy())
    assert [t.get_text() for t in ax.get_xticklabels()] == list(report.columns)
    assert [t.get_text() for t in ax.get_yticklabels()] == list(report.index)
    assert len(ax.texts) == report.size


def test_plot_coverage_fractions_stacked():
    report = pd.DataFrame(
        {
            "keypoint": ["nose", "tailbase", "(all)"],
            "measured": [0.9, 0.7, 0.6],
            "filled": [0.1, 0.2, 0.3],
            "missing": [0.0, 0.1, 0.1],
        }
    ).set_index("keypoint")
    report["note"] = "text"  # non-numeric columns are left out
    ax = plot_coverage(report)
    assert len(ax.patches) == 9
    right = np.array([p.get_x() + p.get_width() for p in ax.patches]).reshape(3, 3)
    assert_allclose(right[-1], 1.0)  # the last stacked column ends at 1 for every keypoint
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["measured", "filled", "missing"]
    assert len(plot_coverage(report, kind="heatmap").images) == 1
    assert len(plot_coverage(report.iloc[:, :2], kind="stacked").patches) == 6


@pytest.mark.parametrize(
    "report, kwargs, match",
    [
        (np.zeros((3, 2)), {}, "must be a DataFrame"),
        (pd.DataFrame({"a": ["x"]}), {}, "no numeric fraction columns"),
        (pd.DataFrame({"a": [1.5]}), {}, r"fractions in \[0, 1\]"),
        (pd.DataFrame({"a": [0.5]}), {"kind": "pie"}, "kind must be"),
    ],
)
def test_plot_coverage_rejects_bad_input(report, kwargs, match):
    with pytest.raises(ValueError, match=match):
        plot_coverage(report, **kwargs)


# --------------------------------------------------------------------------- window sweep, evaluation


def test_plot_window_sweep_log_axis_with_window_ticks():
    ax = plot_window_sweep([243, 27, 135, 81], [0.49, 0.6, 0.46, 0.52], [0.01, 0.01, 0.006, 0.008])
    assert ax.get_xscale() == "log"
    assert list(ax.get_xticks()) == [27, 81, 135, 243]
    assert [t.get_text() for t in ax.get_xticklabels()] == ["27", "81", "135", "243"]
    assert len(ax.containers) == 1
    line = ax.containers[0].lines[0]
    assert_allclose(line.get_xdata(), [27, 81, 135, 243])
    assert_allclose(line.get_ydata(), [0.6, 0.52, 0.46, 0.49])
    best = [ln for ln in ax.lines if ln.get_marker() == "*"][0]
    assert_allclose(best.get_xdata(), [135])
    # A second curve on the same Axes adds its windows to the ticks.
    plot_window_sweep([9, 27], [0.8, 0.7], ax=ax, label="other")
    assert list(ax.get_xticks()) == [9, 27, 81, 135, 243]


def _evaluation(seed):
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(120, 4))
    y = X @ rng.normal(size=(4, 3)) + 0.1 * rng.normal(size=(120, 3))
    cv = ChunkShuffleSplit(chunk_size=20, n_splits=3, random_state=0)
    return evaluate_lifter(Ridge(), X, y, cv=cv, n_dims=3)


def test_plot_window_sweep_from_results():
    results = {27: _evaluation(0), 81: _evaluation(1)}
    ax = plot_window_sweep(results)
    line = ax.containers[0].lines[0]
    assert_allclose(
        line.get_ydata(), [r.summary.loc["test_error", "mean"] for r in results.values()]
    )


@pytest.mark.parametrize(
    "args, match",
    [
        (([1, 2], [1.0]), "one value per window"),
        (([1, 2], [1.0, 2.0], [1.0]), "one value per window"),
        (([0, 2], [1.0, 2.0]), "positive window sizes"),
        (([1, 2], [1.0, 2.0], [-1.0, 1.0]), "non-negative"),
        (([1, 2],), "mean is required"),
    ],
)
def test_plot_window_sweep_rejects_bad_input(args, match):
    with pytest.raises(ValueError, match=match):
        plot_window_sweep(*args)


def test_plot_evaluation_grouped_bars_with_std():
    a, b = _evaluation(0), _evaluation(1)
    results = {("(x,y)->z", "linear"): a, ("(x,y)->z", "temporal"): b, ("(x,z)->y", "linear"): b}
    ax = plot_evaluation(results)
    assert len(ax.patches) == 6  # 3 results x (train, test)
    assert [t.get_text() for t in ax.get_xticklabels()] == ["(x,y)->z", "(x,z)->y"]
    heights = sorted(p.get_height() for p in ax.patches)
    expected = sorted(
        r.summary.loc[c, "mean"] for r in results.values() for c in ("train_error", "test_error")
    )
    assert_allclose(heights, expected)
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels == ["linear train", "linear test", "temporal train", "temporal test"]
    # The error bars span mean +- std (ddof=1).
    bars = [c for c in ax.containers if hasattr(c, "errorbar") and c.errorbar is not None]
    seg = bars[1].errorbar.lines[2][0].get_segments()[0]  # linear test, first group
    assert_allclose(np.ptp(seg[:, 1]) / 2, a.summary.loc["test_error", "std"])


def test_plot_evaluation_dataframes_and_test_only():
    frame = pd.DataFrame({"train_error": [1.0, 1.2], "test_error": [0.5, 0.7]})
    ax = plot_evaluation({"linear": frame, "temporal": frame / 2})
    assert len(ax.patches) == 4
    ax = plot_evaluation({"linear": frame[["test_error"]]})
    assert len(ax.patches) == 1
    ax = plot_evaluation({"linear": frame}, show_train=False)
    assert len(ax.patches) == 1


def test_plot_evaluation_rejects_bad_input():
    with pytest.raises(ValueError, match="non-empty dict"):
        plot_evaluation([])
    with pytest.raises(ValueError, match="'test_error' column"):
        plot_evaluation({"a": pd.DataFrame({"error": [1.0]})})


# --------------------------------------------------------------------------- rendering


def test_every_figure_renders(tmp_path, motion, calibration):
    _, X, y, model = calibration
    figures = [
        plot_pose_3d(motion.poses[0], motion.keypoints),
        plot_pose_comparison(motion.poses[0], motion.poses[1], motion.keypoints),
        plot_trajectories(motion.poses, motion.keypoints, keypoint="nose")[0],
        plot_height_calibration(model, X, y),
        plot_rig(make_rig()),
        plot_error_per_keypoint(np.arange(1.0, 9.0), motion.keypoints),
        plot_coverage(pd.DataFrame({"measured": [0.5], "missing": [0.5]})),
        plot_window_sweep([27, 81], [1.0, 0.9], [0.1, 0.1]),
        plot_evaluation({"a": pd.DataFrame({"test_error": [1.0, 1.1]})}),
    ]
    for i, ax in enumerate(figures):
        path = tmp_path / f"figure_{i}.png"
        ax.figure.savefig(path, dpi=40)
        assert path.stat().st_size > 1000
