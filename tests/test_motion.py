import numpy as np
import pytest
from numpy.testing import assert_array_equal

from sklift.datasets import make_rodent_motion
from sklift.datasets._motion import BEHAVIOURS, MOTION_KEYPOINTS

FPS = 50.0


@pytest.fixture(scope="module")
def motion():
    return make_rodent_motion(6000, random_state=0)


def _index(name):
    return MOTION_KEYPOINTS.index(name)


def _bouts(motion, behaviour):
    return [(s, e) for b, s, e in motion.bouts.itertuples(index=False) if b == behaviour]


def _first_lag_below(x, level, fps):
    x = x - x.mean()
    n = len(x)
    f = np.fft.rfft(x, 2 * n)
    acf = np.fft.irfft(f * np.conj(f))[:n]
    acf /= acf[0]
    return np.argmax(acf < level) / fps


def test_make_rodent_motion_output(motion):
    assert motion.poses.shape == (6000, 8, 3)
    assert motion.poses.dtype == np.float64
    assert np.isfinite(motion.poses).all()
    assert motion.keypoints == list(MOTION_KEYPOINTS)
    assert motion.behaviour.shape == (6000,)
    assert set(motion.behaviour) == set(BEHAVIOURS)
    assert motion.fps == FPS
    # The bout table tiles the frames and agrees with the per-frame labels.
    bouts = motion.bouts
    assert bouts.start.iloc[0] == 0 and bouts.stop.iloc[-1] == 6000
    assert_array_equal(bouts.start.to_numpy()[1:], bouts.stop.to_numpy()[:-1])
    labels = np.repeat(bouts.behaviour.to_numpy(), bouts.stop - bouts.start)
    assert_array_equal(labels, motion.behaviour)


def test_make_rodent_motion_bout_durations_are_realistic(motion):
    durations = (motion.bouts.stop - motion.bouts.start) / FPS
    median = durations.groupby(motion.bouts.behaviour).median()
    assert median.min() > 0.15 and median.max() < 4.0
    assert median["groom"] > median["turn"]


def test_make_rodent_motion_is_mouse_sized(motion):
    p = motion.poses
    length = np.linalg.norm(p[:, _index("nose")] - p[:, _index("tailbase")], axis=-1)
    assert 80 < np.median(length) < 100
    quiet = np.isin(motion.behaviour, ["walk", "pause", "turn"])
    ears = p[quiet][:, [_index("ear_left"), _index("ear_right")]]
    assert 25 < np.median(ears[..., 2]) < 35
    # Ears behind the nose, along the body axis from the tail base to the nose.
    axis = p[:, _index("nose"), :2] - p[:, _index("tailbase"), :2]
    axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
    ear_mid = p[:, [_index("ear_left"), _index("ear_right")], :2].mean(axis=1)
    behind = np.einsum("fi,fi->f", p[:, _index("nose"), :2] - ear_mid, axis)
    assert np.median(behind[quiet]) > 10
    # The left ear is on the left of the body axis (z up).
    to_left_ear = p[quiet][:, _index("ear_left"), :2] - ear_mid[quiet]
    side = axis[quiet, 0] * to_left_ear[:, 1] - axis[quiet, 1] * to_left_ear[:, 0]
    assert np.mean(side > 0) > 0.99


def test_make_rodent_motion_paws_on_floor_while_walking(motion):
    p = motion.poses
    paws = [_index(k) for k in MOTION_KEYPOINTS if "paw" in k]
    settled = np.zeros(len(p), dtype=bool)
    for start, stop in _bouts(motion, "walk"):
        settled[start + int(0.5 * FPS) : stop] = True
    z = p[settled][:, paws, 2]
    assert z.min() >= 0
    assert z.max() < 8  # swing lifts are small
    stance = z == 0
    assert 0.4 < stance.mean() < 0.9
    # Diagonal pairs alternate: forepaw_left swings with hindpaw_right.
    swing = p[settled][:, paws, 2] > 0
    assert np.mean(swing[:, 0] == swing[:, 3]) > np.mean(swing[:, 0] == swing[:, 2])
    # No foot sliding in stance, anywhere in the session.
    stance_both = (p[1:, paws, 2] == 0) & (p[:-1, paws, 2] == 0)
    slide = np.linalg.norm(p[1:, paws, :2] - p[:-1, paws, :2], axis=-1)
    assert stance_both.mean() > 0.3
    assert slide[stance_both].max() < 1e-9


def test_make_rodent_motion_rearing_lifts_the_head(motion):
    p = motion.poses
    nose_z = p[:, _index("nose"), 2]
    baseline = np.median(nose_z[motion.behaviour == "pause"])
    rears = _bouts(motion, "rear")
    assert len(rears) >= 5
    lifts = np.array([nose_z[s:e].max() - baseline for s, e in rears])
    assert lifts.min() > 40 and lifts.max() < 80
    for s, e in rears:
        peak = s + np.argmax(nose_z[s:e])
        hind = p[peak, [_index("hindpaw_left"), _index("hindpaw_right")], 2]
        assert hind.max() < 6  # hind paws stay down
        assert nose_z[peak] - p[peak, _index("tailbase"), 2] > 40  # body pitched up


def test_make_rodent_motion_grooming_brings_forepaws_to_the_head(motion):
    p = motion.poses
    groom = np.zeros(len(p), dtype=bool)
    for start, stop in _bouts(motion, "groom"):
        groom[start + int(0.5 * FPS) : stop] = True
    assert groom.sum() > 100
    fore = p[groom][:, [_index("forepaw_left"), _index("forepaw_right")]]
    nose = p[groom][:, _index("nose")]
    assert np.median(np.linalg.norm(fore - nose[:, None], axis=-1)) < 25
    assert np.median(fore[..., 2]) > 8


@pytest.mark.parametrize("arena_radius", [120.0, 200.0])
def test_make_rodent_motion_stays_in_arena(arena_radius):
    m = make_rodent_motion(4000, arena_radius=arena_radius, random_state=1)
    radius = np.linalg.norm(m.poses[..., :2], axis=-1)
    assert radius.max() < arena_radius
    # It explores: the body centre gets well away from the middle.
    center = m.poses.mean(axis=1)
    assert np.linalg.norm(center[:, :2], axis=-1).max() > 0.4 * arena_radius


def test_make_rodent_motion_is_smooth(motion):
    step = np.linalg.norm(np.diff(motion.poses, axis=0), axis=-1)
    assert np.percentile(step, 99.9) < 10
    assert step.max() < 15


def test_make_rodent_motion_decorrelates_in_half_a_second(motion):
    p = motion.poses
    nose_height = p[:, _index("nose"), 2]
    body = p[:, _index("nose"), :2] - p[:, _index("tailbase"), :2]
    heading = np.unwrap(np.arctan2(body[:, 1], body[:, 0]))
    heading_change = np.diff(heading) * FPS
    for signal in (nose_height, heading_change):
        lag = _first_lag_below(signal, 1 / np.e, FPS)
        assert 0.2 <= lag <= 1.0


def test_make_rodent_motion_seeded_runs_repeat():
    a = make_rodent_motion(300, random_state=3)
    b = make_rodent_motion(300, random_state=3)
    c = make_rodent_motion(300, random_state=4)
    assert_array_equal(a.poses, b.poses)
    assert_array_equal(a.behaviour, b.behaviour)
    assert not np.array_equal(a.poses, c.poses)
    g = make_rodent_motion(300, random_state=np.random.default_rng(3))
    assert g.poses.shape == (300, 8, 3)
    r = make_rodent_motion(300, random_state=np.random.RandomState(3))
    assert r.poses.shape == (300, 8, 3)


def test_make_rodent_motion_other_frame_rate():
    m = make_rodent_motion(600, fps=30.0, random_state=0)
    assert m.fps == 30.0
    length = np.linalg.norm(m.poses[:, 0] - m.poses[:, -1], axis=-1)
    assert 80 < np.median(length) < 100


def test_make_rodent_motion_single_frame():
    m = make_rodent_motion(1, random_state=0)
    assert m.poses.shape == (1, 8, 3)
    assert np.isfinite(m.poses).all()


@pytest.mark.parametrize("n_frames", [0, -3, 2.5, True, "10"])
def test_make_rodent_motion_rejects_bad_n_frames(n_frames):
    with pytest.raises(ValueError, match="n_frames must be an integer >= 1"):
        make_rodent_motion(n_frames)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"arena_radius": 50.0}, "arena_radius must be at least 100"),
        ({"arena_radius": -1.0}, "arena_radius must be a positive number"),
        ({"fps": 0.0}, "fps must be a positive number"),
        ({"fps": np.inf}, "fps must be finite"),
    ],
)
def test_make_rodent_motion_rejects_bad_parameters(kwargs, match):
    with pytest.raises(ValueError, match=match):
        make_rodent_motion(10, **kwargs)
