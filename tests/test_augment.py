"""ViewLifter's training augmentation: mirror images and animal sizes."""

import numpy as np
import pytest

from sklift.datasets import load_dannce_rig, load_mouse3d
from sklift.lifting import ViewLifter, view_coordinates
from sklift.lifting._augment import (
    augmented_copies,
    check_augment,
    mirror_axes,
    mirror_permutation,
    stack_sequences,
)
from sklift.nn import LinearLifter


def _pairs(names, order):
    return {(names[i], names[j]) for i, j in enumerate(order) if i < j}


def test_mirror_pairs_are_found_from_real_names():
    mouse = load_mouse3d().keypoints
    pairs = _pairs(mouse, mirror_permutation(mouse))
    assert ("Ear_R", "Ear_L") in pairs and ("Forepaw_L", "Forepaw_R") in pairs
    assert len(pairs) == 11  # every _L/_R twin of the 34 keypoints, nothing else
    rig = load_dannce_rig().keypoints
    assert ("EarL", "EarR") in _pairs(rig, mirror_permutation(rig))
    order = mirror_permutation(["nose", "left_ear", "right_ear", "leftPaw", "rightPaw", "tail"])
    np.testing.assert_array_equal(order, [0, 2, 1, 4, 3, 5])


def test_mirror_pairs_given_and_bad_pairs():
    order = mirror_permutation(["a", "b", "c"], pairs=[("a", "c")])
    np.testing.assert_array_equal(order, [2, 1, 0])
    with pytest.raises(ValueError, match="not keypoints"):
        mirror_permutation(["a", "b"], pairs=[("a", "z")])
    with pytest.raises(ValueError, match="two mirror pairs"):
        mirror_permutation(["a", "b", "c"], pairs=[("a", "b"), ("b", "c")])
    with pytest.raises(ValueError, match=r"\(left, right\)"):
        mirror_permutation(["a", "b", "c"], pairs=[("a", "b", "c")])


def test_mirror_twice_is_the_identity_and_scale_is_per_chunk():
    rng = np.random.default_rng(0)
    inputs, targets = rng.normal(size=(600, 8)), rng.normal(size=(600, 4))
    order = np.array([0, 2, 1, 3])
    seq = np.zeros(600, int)
    axes = mirror_axes(None, [0, 1], 2, whole=False)
    assert axes == (1, None)  # the bottom view: negate y, keep the depth
    (m_in, m_t, _, _), (s_in, s_t, _, s_seq) = augmented_copies(
        inputs, targets, None, seq, augment=("mirror", "scale"), order=order, axes=axes, rng=rng
    )
    (back_in, back_t, _, _) = augmented_copies(
        m_in, m_t, None, seq, augment=("mirror",), order=order, axes=axes, rng=rng
    )[0]
    np.testing.assert_array_equal(back_in, inputs)
    np.testing.assert_array_equal(back_t, targets)
    factor = s_in[:, 0] / inputs[:, 0]
    np.testing.assert_allclose(s_t[:, 0] / targets[:, 0], factor)
    assert np.all((factor >= 0.9) & (factor <= 1.1))
    assert len(np.unique(s_seq)) == 3  # 600 frames: chunks of 250, each its own sequence
    assert np.ptp(factor[s_seq == 0]) < 1e-12


def test_stack_sequences_makes_every_run_new():
    ids = stack_sequences([np.array([5, 5, 7]), np.array([5, 5])])
    np.testing.assert_array_equal(ids, [0, 0, 1, 2, 2])


def test_check_augment_and_rotated_views():
    assert check_augment("mirror") == ("mirror",)
    with pytest.raises(ValueError, match="subset of"):
        check_augment(("flip",))
    rotation = np.eye(3)
    with pytest.raises(ValueError, match="rotated view"):
        mirror_axes(rotation, [0, 2], 1, whole=False)


@pytest.fixture(scope="module")
def data():
    mouse = load_mouse3d(return_X=True, as_frame=True)
    keypoints = ["Nose", "Ear_L", "Ear_R", "Forepaw_L", "Forepaw_R", "Tail_0"]
    Y = mouse.X[[f"{k}_{c}" for k in keypoints for c in "xyz"]].iloc[:600]
    return view_coordinates(Y, "xy"), Y


@pytest.mark.parametrize("missing", ["fill", "mask"])
@pytest.mark.parametrize("augment", [("mirror",), ("scale",), ("mirror", "scale")])
def test_view_lifter_fits_with_augmentation_and_repeats(data, missing, augment):
    X, Y = data
    lifter = LinearLifter(hidden_size=16, n_blocks=1, max_epochs=1, random_state=0)
    kw = dict(augment=augment, missing=missing, random_state=0)
    a = ViewLifter("xy", lifter, **kw).fit(X[:400], Y[:400]).predict(X[400:])
    b = ViewLifter("xy", lifter, **kw).fit(X[:400], Y[:400]).predict(X[400:])
    np.testing.assert_array_equal(a, b)
    assert a.shape == (200, 18) and np.isfinite(np.asarray(a)).all()


def test_view_lifter_mirror_of_a_side_view_and_bad_views(data):
    _, Y = data
    lifter = LinearLifter(hidden_size=8, n_blocks=1, max_epochs=1, random_state=0)
    side = view_coordinates(Y, "xz")
    ViewLifter("xz", lifter, augment=("mirror",)).fit(side, Y)  # the lateral axis is the depth
    with pytest.raises(ValueError, match="rotated view"):
        ViewLifter("xz45", lifter, augment=("mirror",)).fit(view_coordinates(Y, "xz45"), Y)
    with pytest.raises(ValueError, match="subset of"):
        ViewLifter("xz", lifter, augment=("rotate",)).fit(side, Y)
