import os

import numpy as np
import pandas as pd
import pytest
from numpy.testing import assert_allclose

matplotlib = pytest.importorskip("matplotlib")
matplotlib.use("Agg")
import matplotlib.animation as manimation  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402

PIL_Image = pytest.importorskip("PIL.Image")

from sklift.datasets._motion import MOTION_KEYPOINTS  # noqa: E402
from sklift.plotting import animate_poses, get_skeleton  # noqa: E402
from sklift.plotting._animation import _bone_paths, _check_frames, _frame_errors  # noqa: E402
from sklift.utils import make_feature_names  # noqa: E402

KEYPOINTS = list(MOTION_KEYPOINTS)[:4] + ["tailbase"]
DPI = 30  # small frames keep the tests fast


@pytest.fixture(autouse=True)
def _close_figures():
    plt.close("all")
    yield
    plt.close("all")


@pytest.fixture
def poses():
    rng = np.random.default_rng(0)
    truth = rng.normal(0.0, 20.0, (6, 5, 3))
    lifted = truth + rng.normal(0.0, 2.0, truth.shape)
    return truth, lifted


class _RecordingPillowWriter(manimation.PillowWriter):
    """A Pillow writer that keeps the figure's title at each frame."""

    def setup(self, fig, outfile, dpi=None):
        self.titles, self.n_bone_points, self.limits = [], [], []
        super().setup(fig, outfile, dpi)

    def grab_frame(self, **savefig_kwargs):
        self.titles.append(self.fig._suptitle.get_text())
        self.n_bone_points.append(len(self.fig.axes[0].lines[0].get_data_3d()[0]))
        ax = self.fig.axes[0]
        self.limits.append([ax.get_xlim(), ax.get_ylim(), ax.get_zlim()])
        super().grab_frame(**savefig_kwargs)


class _FailingPillowWriter(manimation.PillowWriter):
    def finish(self):
        raise OSError("disk full")


def test_animate_poses_writes_gif_with_every_frame(tmp_path, poses):
    truth, lifted = poses
    out = animate_poses(truth, lifted, tmp_path / "poses.gif", keypoints=KEYPOINTS, fps=10, dpi=DPI)
    assert out == tmp_path / "poses.gif"
    assert out.suffix == ".gif"
    with PIL_Image.open(out) as image:
        assert image.n_frames == 6
        assert image.size == (7 * DPI, 6 * DPI)  # 7 x 6 inches: one panel
    assert sorted(os.listdir(tmp_path)) == ["poses.gif"]
    assert plt.get_fignums() == []


def test_animate_poses_overlays_truth_and_lifted_with_a_legend(tmp_path, poses):
    truth, lifted = poses
    writer = _RecordingPillowWriter(fps=10)
    titles = ("truth", "lifted from the bottom view")
    animate_poses(
        truth,
        lifted,
        tmp_path / "a.gif",
        keypoints=KEYPOINTS,
        titles=titles,
        writer=writer,
        dpi=DPI,
    )
    (ax,) = writer.fig.axes  # one panel
    assert [t.get_text() for t in ax.get_legend().get_texts()] == list(titles)
    bones = [line for line in ax.lines if line.get_linestyle() != "None"]
    assert len({line.get_color() for line in bones}) == 2  # two colours


def test_animate_poses_side_by_side(tmp_path, poses):
    truth, lifted = poses
    writer = _RecordingPillowWriter(fps=10)
    out = animate_poses(truth, lifted, tmp_path / "a.gif", overlay=False, writer=writer, dpi=DPI)
    assert [ax.get_title() for ax in writer.fig.axes] == ["truth", "lifted"]
    with PIL_Image.open(out) as image:
        assert image.size == (10 * DPI, 5 * DPI)  # 10 x 5 inches


def _walking(n_frames=5, step=200.0):
    """A 20 mm animal walking 200 mm along x per frame: a path far larger than the body."""
    rng = np.random.default_rng(0)
    body = rng.uniform(-10.0, 10.0, (5, 3))
    truth = body + np.arange(n_frames)[:, None, None] * [step, 0.0, 0.0]
    return truth, truth + rng.normal(0.0, 1.0, truth.shape)


def test_animate_poses_axes_follow_the_animal(tmp_path):
    truth, lifted = _walking()
    writer = _RecordingPillowWriter(fps=10)
    animate_poses(truth, lifted, tmp_path / "a.gif", writer=writer, dpi=DPI)
    limits = np.array(writer.limits)  # (n_frames, 3 axes, 2)
    widths = limits[..., 1] - limits[..., 0]
    assert_allclose(widths, widths[:1].repeat(len(widths), axis=0))  # one size in every frame
    assert_allclose(widths[:, 0], widths[:, 1])  # x and y alike: the animal turns
    aspect = np.asarray(writer.fig.axes[0].get_box_aspect())
    assert_allclose(aspect / aspect[0], widths[0] / widths[0, 0])  # equal scales
    assert 20.0 < widths[0, 0] < 60.0  # fitted to the 20 mm animal, not its 800 mm path
    both = np.concatenate([truth, lifted], axis=1)  # (n_frames, n_points, 3)
    middle = (both.min(axis=1) + both.max(axis=1)) / 2
    assert_allclose(limits.mean(axis=-1), middle, atol=1e-6)  # centred on the animal
    inside = (both >= limits[:, None, :, 0]) & (both <= limits[:, None, :, 1])
    assert inside.all()  # the whole animal is inside


def test_animate_poses_fixed_axes_show_the_whole_path(tmp_path):
    truth, lifted = _walking()
    writer = _RecordingPillowWriter(fps=10)
    animate_poses(truth, lifted, tmp_path / "a.gif", follow=False, writer=writer, dpi=DPI)
    limits = np.array(writer.limits)
    assert_allclose(limits, limits[:1].repeat(len(limits), axis=0))  # the same in every frame
    assert limits[0, 0, 1] - limits[0, 0, 0] > 800.0


def test_animate_poses_follow_a_frame_without_keypoints(tmp_path):
    truth, lifted = _walking(3)
    truth[1] = np.nan
    lifted[1] = np.nan
    writer = _RecordingPillowWriter(fps=10)
    animate_poses(truth, lifted, tmp_path / "a.gif", writer=writer, dpi=DPI)
    assert np.isfinite(np.array(writer.limits)).all()


def test_animate_poses_accepts_str_path_and_frames(tmp_path, poses):
    truth, lifted = poses
    (tmp_path / "poses.gif").write_bytes(b"old")
    out = animate_poses(truth, lifted, str(tmp_path / "poses.gif"), frames=[0, 5], dpi=DPI)
    with PIL_Image.open(out) as image:
        assert image.n_frames == 2
    assert sorted(os.listdir(tmp_path)) == ["poses.gif"]  # replaced, no temp files left


def test_animate_poses_title_shows_frame_error(tmp_path, poses):
    truth, _ = poses
    lifted = truth + [3.0, 4.0, 0.0]
    writer = _RecordingPillowWriter(fps=10)
    animate_poses(truth, lifted, tmp_path / "a.gif", frames=[1, 3, 4], writer=writer, dpi=DPI)
    assert writer.titles == [
        "frame 1: error 5.0 mm",
        "frame 3: error 5.0 mm",
        "frame 4: error 5.0 mm",
    ]
    assert plt.get_fignums() == []


def test_frame_errors_constant_offset_and_nan():
    truth = np.zeros((4, 3, 3))
    lifted = truth + [3.0, 4.0, 0.0]
    assert_allclose(_frame_errors(truth, lifted), [5.0, 5.0, 5.0, 5.0])
    lifted[1, 0] = [30.0, 40.0, 0.0]  # one keypoint 50 mm off
    lifted[2, 0, 2] = np.nan  # missing keypoint: left out of the mean
    truth[3] = np.nan  # no keypoint at all
    errors = _frame_errors(truth, lifted)
    assert_allclose(errors[:3], [5.0, (50.0 + 5.0 + 5.0) / 3, 5.0])
    assert np.isnan(errors[3])


def test_animate_poses_title_of_frame_without_keypoints(tmp_path, poses):
    truth, lifted = poses
    lifted = lifted.copy()
    lifted[2] = np.nan
    writer = _RecordingPillowWriter(fps=10)
    animate_poses(truth, lifted, tmp_path / "a.gif", frames=[2], writer=writer, dpi=DPI)
    assert writer.titles == ["frame 2: error n/a"]


def test_bone_paths_split_segments_by_nan():
    poses = np.arange(2 * 3 * 3, dtype=float).reshape(2, 3, 3)
    paths = _bone_paths(poses, np.array([[0, 1], [1, 2]]))
    assert paths.shape == (2, 6, 3)
    assert_allclose(paths[1, [0, 1, 3, 4]], poses[1, [0, 1, 1, 2]])
    assert np.isnan(paths[:, [2, 5]]).all()


@pytest.mark.parametrize("lifted_form", ["3d", "flat", "dataframe"])
def test_animate_poses_dataframe_with_names(tmp_path, poses, lifted_form):
    truth, lifted = poses
    columns = make_feature_names(KEYPOINTS, ("x", "y", "z"))
    truth_df = pd.DataFrame(truth.reshape(6, -1), columns=columns)
    lifted_in = {
        "3d": lifted,
        "flat": lifted.reshape(6, -1),
        "dataframe": pd.DataFrame(lifted.reshape(6, -1), columns=columns),
    }[lifted_form]
    writer = _RecordingPillowWriter(fps=10)
    out = animate_poses(
        truth_df, lifted_in, tmp_path / "df.gif", frames=[5], writer=writer, dpi=DPI
    )
    with PIL_Image.open(out) as image:
        assert image.n_frames == 1
    # The names give the default skeleton: one segment (and a NaN gap) per bone.
    assert writer.n_bone_points == [3 * len(get_skeleton(KEYPOINTS))]
    assert sorted(os.listdir(tmp_path)) == ["df.gif"]


def test_animate_poses_skeleton(tmp_path, poses):
    truth, lifted = poses
    writer = _RecordingPillowWriter(fps=10)
    animate_poses(truth, lifted, tmp_path / "a.gif", frames=[0], writer=writer, dpi=DPI)
    assert writer.n_bone_points == [0]  # unnamed keypoints: no bones
    writer = _RecordingPillowWriter(fps=10)
    animate_poses(
        truth,
        lifted,
        tmp_path / "a.gif",
        keypoints=KEYPOINTS,
        skeleton=[("nose", "tailbase"), ("ear_left", "ear_right")],
        frames=[0],
        writer=writer,
        dpi=DPI,
    )
    assert writer.n_bone_points == [6]


def test_animate_poses_dataframe_keypoints_disagree(tmp_path, poses):
    truth, lifted = poses
    columns = make_feature_names(KEYPOINTS, ("x", "y", "z"))
    truth_df = pd.DataFrame(truth.reshape(6, -1), columns=columns)
    lifted_df = pd.DataFrame(
        lifted.reshape(6, -1), columns=make_feature_names(KEYPOINTS[::-1], ("x", "y", "z"))
    )
    with pytest.raises(ValueError, match="same order"):
        animate_poses(truth_df, lifted_df, tmp_path / "a.gif")
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize(
    "lifted_shape",
    [(6, 4, 3), (5, 5, 3), (6, 12)],
    ids=["keypoints", "frames", "flat"],
)
def test_animate_poses_shape_mismatch(tmp_path, poses, lifted_shape):
    truth, _ = poses
    lifted = np.zeros(lifted_shape)
    with pytest.raises(ValueError, match=r"lifted must have the shape of truth.*\(6, 5, 3\)"):
        animate_poses(truth, lifted, tmp_path / "a.gif")
    assert os.listdir(tmp_path) == []
    assert plt.get_fignums() == []


def test_animate_poses_not_3d(tmp_path):
    with pytest.raises(ValueError, match="expects poses of shape"):
        animate_poses(np.zeros((6, 5, 2)), np.zeros((6, 5, 2)), tmp_path / "a.gif")


@pytest.mark.parametrize("suffix", [".png", ".avi", ""])
def test_animate_poses_bad_suffix(tmp_path, poses, suffix):
    truth, lifted = poses
    with pytest.raises(ValueError, match=r"\.gif \(Pillow\) or \.mp4"):
        animate_poses(truth, lifted, tmp_path / f"poses{suffix}")
    assert os.listdir(tmp_path) == []
    assert plt.get_fignums() == []


@pytest.mark.parametrize(
    "frames", [[], slice(3, 3), np.zeros(6, dtype=bool)], ids=["list", "slice", "mask"]
)
def test_animate_poses_no_frames(tmp_path, poses, frames):
    truth, lifted = poses
    with pytest.raises(ValueError, match="no frames to animate"):
        animate_poses(truth, lifted, tmp_path / "a.gif", frames=frames)
    assert os.listdir(tmp_path) == []


def test_check_frames():
    assert_allclose(_check_frames(None, 4, "f"), [0, 1, 2, 3])
    assert_allclose(_check_frames([-1, 0], 4, "f"), [3, 0])
    assert_allclose(_check_frames(np.array([True, False, True, False]), 4, "f"), [0, 2])
    assert_allclose(_check_frames(2, 4, "f"), [2])
    with pytest.raises(ValueError, match="must index the 4 frames"):
        _check_frames([4], 4, "f")
    with pytest.raises(ValueError, match="dtype float64"):
        _check_frames([0.5], 4, "f")


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"fps": 0}, "fps must be a positive number"),
        ({"dpi": -1}, "dpi must be a positive number"),
        ({"titles": ("only one",)}, "titles must be two strings"),
        ({"overlay": "yes"}, "overlay must be True or False"),
        ({"follow": 1}, "follow must be True or False"),
        ({"writer": 3}, "writer must be None, a writer name"),
        ({"skeleton": [("nose", "tailbase")]}, "needs keypoints"),
    ],
)
def test_animate_poses_bad_parameters(tmp_path, poses, kwargs, match):
    truth, lifted = poses
    with pytest.raises(ValueError, match=match):
        animate_poses(truth, lifted, tmp_path / "a.gif", **kwargs)
    assert os.listdir(tmp_path) == []


def test_animate_poses_missing_folder(tmp_path, poses):
    truth, lifted = poses
    with pytest.raises(FileNotFoundError, match="does not exist"):
        animate_poses(truth, lifted, tmp_path / "missing" / "a.gif")


def test_animate_poses_failure_leaves_no_file(tmp_path, poses):
    truth, lifted = poses
    (tmp_path / "old.gif").write_bytes(b"old")
    with pytest.raises(OSError, match="disk full"):
        animate_poses(
            truth, lifted, tmp_path / "old.gif", writer=_FailingPillowWriter(fps=5), frames=[0]
        )
    assert os.listdir(tmp_path) == ["old.gif"]
    assert (tmp_path / "old.gif").read_bytes() == b"old"  # the target is untouched
    assert plt.get_fignums() == []


@pytest.mark.parametrize(("mask", "mode"), [(0o022, 0o644), (0o027, 0o640)])
def test_animate_poses_file_follows_the_umask(tmp_path, poses, mask, mode):
    truth, lifted = poses
    old = os.umask(mask)
    try:
        out = animate_poses(truth, lifted, tmp_path / "a.gif", frames=[0], dpi=DPI)
    finally:
        os.umask(old)
    assert os.stat(out).st_mode & 0o777 == mode  # not the 0o600 of a temporary file


def test_animate_poses_interrupted_leaves_no_temporary(tmp_path, poses):
    class _InterruptedWriter(manimation.PillowWriter):
        """Ctrl+C after the first frame (Pillow's writer cannot finish with no frame)."""

        def grab_frame(self, **savefig_kwargs):
            if self._frames:
                raise KeyboardInterrupt
            super().grab_frame(**savefig_kwargs)

    truth, lifted = poses
    with pytest.raises(KeyboardInterrupt):
        animate_poses(truth, lifted, tmp_path / "a.gif", writer=_InterruptedWriter(fps=5))
    assert os.listdir(tmp_path) == []


def test_animate_poses_mp4_without_ffmpeg(tmp_path, poses, monkeypatch):
    truth, lifted = poses
    real = manimation.writers.is_available
    monkeypatch.setattr(
        manimation.writers, "is_available", lambda name: name != "ffmpeg" and real(name)
    )
    with pytest.raises(RuntimeError, match=r"needs ffmpeg.*\.gif"):
        animate_poses(truth, lifted, tmp_path / "poses.mp4")
    with pytest.raises(RuntimeError, match="needs ffmpeg"):
        animate_poses(truth, lifted, tmp_path / "poses.gif", writer="ffmpeg")
    assert os.listdir(tmp_path) == []
    assert plt.get_fignums() == []


@pytest.mark.skipif(not manimation.writers.is_available("ffmpeg"), reason="ffmpeg is not installed")
def test_animate_poses_mp4_with_ffmpeg(tmp_path, poses):
    truth, lifted = poses
    out = animate_poses(truth, lifted, tmp_path / "poses.mp4", frames=[0, 1], dpi=DPI)
    assert out.stat().st_size > 0
    assert sorted(os.listdir(tmp_path)) == ["poses.mp4"]


def test_animate_poses_writer_name_overrides_suffix(tmp_path, poses):
    truth, lifted = poses
    out = animate_poses(
        truth, lifted, tmp_path / "poses.webp", writer="pillow", frames=[0, 1], dpi=DPI
    )
    with PIL_Image.open(out) as image:
        assert image.format == "WEBP"
        assert image.n_frames == 2
