import warnings

import numpy as np
import pandas as pd
import pytest
from numpy.testing import assert_allclose
from sklearn.base import clone

from sklift.datasets import load_mouse3d
from sklift.preprocessing import EgocentricAligner, align_egocentric, unalign_egocentric
from sklift.utils import make_feature_names, to_flat, to_pose_array

KEYPOINTS = ["nose", "ear_left", "ear_right", "spine", "tailbase"]


def _poses(rng, n_frames=50, n_dims=3):
    """Random mouse-like poses: a body along a random heading, anywhere in the arena."""
    body = np.array([[50, 0, 20], [35, 10, 25], [35, -10, 25], [0, 0, 30], [-50, 0, 15]], float)
    body = body[:, :n_dims]
    heading = rng.uniform(-np.pi, np.pi, n_frames)
    c, s = np.cos(heading), np.sin(heading)
    P = np.repeat(body[None], n_frames, axis=0) + rng.normal(scale=3.0, size=(n_frames, 5, n_dims))
    x, y = P[..., 0].copy(), P[..., 1].copy()
    P[..., 0] = c[:, None] * x - s[:, None] * y + rng.uniform(-200, 200, (n_frames, 1))
    P[..., 1] = s[:, None] * x + c[:, None] * y + rng.uniform(-200, 200, (n_frames, 1))
    return P


def _bones(P):
    """Every pairwise distance within each frame."""
    return np.linalg.norm(P[:, :, None, :] - P[:, None, :, :], axis=-1)


@pytest.mark.parametrize("n_dims", [2, 3])
def test_align_egocentric_nose_tail_along_plus_x_and_center_at_origin(n_dims):
    P = _poses(np.random.default_rng(0), n_dims=n_dims)
    aligned, heading, offset = align_egocentric(P, nose=0, tail=4)
    d = aligned[:, 0] - aligned[:, 4]
    assert_allclose(d[:, 1], 0.0, atol=1e-9)
    assert (d[:, 0] > 0).all()
    assert_allclose((aligned[:, 0, :2] + aligned[:, 4, :2]) / 2, 0.0, atol=1e-9)
    assert_allclose(offset, (P[:, 0, :2] + P[:, 4, :2]) / 2)
    assert heading.shape == (50,) and offset.shape == (50, 2)
    if n_dims == 3:
        assert_allclose(aligned[..., 2], P[..., 2])  # z untouched


def test_align_egocentric_keeps_every_bone_length():
    P = _poses(np.random.default_rng(1))
    aligned = align_egocentric(P, nose=0, tail=4, return_transform=False)
    assert_allclose(_bones(aligned), _bones(P), atol=1e-9)


@pytest.mark.parametrize(
    "center, expected",
    [("spine", [3]), (["ear_left", "ear_right"], [1, 2]), (3, [3]), ([0, 3, 4], [0, 3, 4])],
)
def test_align_egocentric_center_options(center, expected):
    P = _poses(np.random.default_rng(2))
    aligned, _, offset = align_egocentric(
        P, nose="nose", tail="tailbase", center=center, keypoints=KEYPOINTS
    )
    assert_allclose(offset, P[:, expected, :2].mean(axis=1))
    assert_allclose(aligned[:, expected, :2].mean(axis=1), 0.0, atol=1e-9)


@pytest.mark.parametrize("n_dims", [2, 3])
def test_unalign_egocentric_round_trips(n_dims):
    P = _poses(np.random.default_rng(3), n_dims=n_dims)
    aligned, heading, offset = align_egocentric(P, nose=0, tail=4)
    assert_allclose(unalign_egocentric(aligned, heading, offset), P, atol=1e-9)
    flat = to_flat(P)
    aligned_flat, heading, offset = align_egocentric(flat, nose=0, tail=4, n_dims=n_dims)
    assert aligned_flat.shape == flat.shape
    assert_allclose(
        unalign_egocentric(aligned_flat, heading, offset, n_dims=n_dims), flat, atol=1e-9
    )


def test_align_egocentric_does_not_modify_input():
    P = _poses(np.random.default_rng(4))
    P[3, 0] = np.nan
    before = P.copy()
    align_egocentric(P, nose=0, tail=4)
    assert_allclose(P, before)


def test_align_egocentric_carries_heading_over_missing_frames():
    P = _poses(np.random.default_rng(5), n_frames=8)
    _, ref_heading, ref_offset = align_egocentric(P, nose=0, tail=4)
    P[[0, 1], 0] = np.nan  # leading frames: take frame 2's heading
    P[4, 4] = np.nan  # tail missing: take frame 3's
    P[6, 0, :2] = P[6, 4, :2]  # nose above the tail base: no heading, take frame 5's
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no division warning, no "nothing to carry" warning
        aligned, heading, offset = align_egocentric(P, nose=0, tail=4)
    assert_allclose(heading[[0, 1]], ref_heading[2])
    assert_allclose(heading[4], ref_heading[3])
    assert_allclose(heading[6], ref_heading[5])
    assert_allclose(heading[[2, 3, 5, 7]], ref_heading[[2, 3, 5, 7]])
    # The midpoint needs nose and tail; frames without it carry the offset too.
    assert_allclose(offset[[0, 1]], ref_offset[[2, 2]])
    assert_allclose(offset[4], ref_offset[3])
    assert np.isfinite(aligned[4, :4]).all() and np.isnan(aligned[4, 4]).all()
    # The carried transform is applied: undoing it gives the input back.
    assert_allclose(unalign_egocentric(aligned, heading, offset), P, atol=1e-9)


def test_align_egocentric_carry_stops_at_sequence_boundaries():
    P = _poses(np.random.default_rng(6), n_frames=6)
    _, ref, _ = align_egocentric(P, nose=0, tail=4)
    P[3, 0] = np.nan  # first frame of the second sequence
    _, heading, _ = align_egocentric(P, nose=0, tail=4, groups=[0, 0, 0, 1, 1, 1])
    assert_allclose(heading[3], ref[4])  # the next valid frame of its own sequence
    _, heading, _ = align_egocentric(P, nose=0, tail=4)
    assert_allclose(heading[3], ref[2])  # one sequence: the previous frame


def test_align_egocentric_without_any_valid_frame_warns_and_uses_heading_zero():
    P = _poses(np.random.default_rng(7), n_frames=4)
    P[:, 0] = np.nan
    with pytest.warns(UserWarning, match="nothing to carry"):
        _, heading, offset = align_egocentric(P, nose=0, tail=4)
    assert_allclose(heading, 0.0)
    assert_allclose(offset, 0.0)


def test_align_egocentric_missing_nan_gives_nan_rows():
    P = _poses(np.random.default_rng(8), n_frames=5)
    P[1, 0] = np.nan
    P[3, 0, :2] = P[3, 4, :2]
    aligned, heading, offset = align_egocentric(P, nose=0, tail=4, missing="nan")
    for i in (1, 3):
        assert np.isnan(aligned[i]).all() and np.isnan(heading[i]) and np.isnan(offset[i]).all()
    assert np.isfinite(aligned[[0, 2, 4]]).all()


def test_align_egocentric_dataframe_names_and_errors():
    P = _poses(np.random.default_rng(9), n_frames=5)
    df = pd.DataFrame(to_flat(P), columns=make_feature_names(KEYPOINTS), index=range(10, 15))
    out, _, _ = align_egocentric(df)
    assert isinstance(out, pd.DataFrame) and list(out.index) == list(range(10, 15))
    assert_allclose(out.to_numpy(), to_flat(align_egocentric(P, nose=0, tail=4)[0]))
    with pytest.raises(ValueError, match="keypoints are kp0, kp1"):
        align_egocentric(P)  # no names
    with pytest.raises(ValueError, match="tail='tail' is not a keypoint"):
        align_egocentric(df, tail="tail")
    with pytest.raises(ValueError, match="out of range"):
        align_egocentric(P, nose=0, tail=5)
    with pytest.raises(ValueError, match="missing must be"):
        align_egocentric(P, nose=0, tail=4, missing="drop")


def test_egocentric_aligner_matches_function_and_round_trips():
    P = _poses(np.random.default_rng(10))
    X = to_flat(P)
    aligner = EgocentricAligner(keypoints=KEYPOINTS).fit(X)
    expected, heading, offset = align_egocentric(P, nose=0, tail=4)
    assert_allclose(aligner.transform(X), to_flat(expected))
    h, o = aligner.compute_transform(X)
    assert_allclose(h, heading)
    assert_allclose(o, offset)
    assert_allclose(aligner.inverse_transform(aligner.transform(X), h, o), X, atol=1e-9)
    with pytest.raises(ValueError, match="needs the per-frame heading and offset"):
        aligner.inverse_transform(X)
    with pytest.raises(ValueError, match="Expected heading of shape"):
        aligner.inverse_transform(X, h[:-1], o)


def test_egocentric_aligner_2d_inverse_takes_lifted_3d_poses():
    P = _poses(np.random.default_rng(11))
    X2d = to_flat(P[..., :2])
    aligner = EgocentricAligner(nose=0, tail=4, n_dims=2).fit(X2d)
    heading, offset = aligner.compute_transform(X2d)
    aligned = to_pose_array(aligner.transform(X2d), 2)
    lifted = np.concatenate([aligned, P[..., 2:]], axis=2)  # a perfect lifter's z
    back = aligner.inverse_transform(to_flat(lifted), heading, offset)
    assert_allclose(back, to_flat(P), atol=1e-9)
    with pytest.raises(ValueError, match="expects X with 10 or 15 columns"):
        aligner.inverse_transform(X2d[:, :4], heading, offset)


def test_egocentric_aligner_transform_keeps_fitted_state():
    P = _poses(np.random.default_rng(12))
    X = to_flat(P)
    aligner = EgocentricAligner(nose=0, tail=4).fit(X)
    state = {k: v for k, v in vars(aligner).items() if k.endswith("_")}
    aligner.transform(X[::-1])
    aligner.compute_transform(X[:5])
    after = {k: v for k, v in vars(aligner).items() if k.endswith("_")}
    assert state.keys() == after.keys()
    for key in state:
        assert np.array_equal(
            np.asarray(state[key], dtype=object), np.asarray(after[key], dtype=object)
        )


def test_egocentric_aligner_keypoint_names_from_dataframe_and_set_output():
    P = _poses(np.random.default_rng(13))
    names = make_feature_names(KEYPOINTS)
    df = pd.DataFrame(to_flat(P), columns=names)
    aligner = EgocentricAligner(center=["spine"]).set_output(transform="pandas")
    out = aligner.fit_transform(df)
    assert isinstance(out, pd.DataFrame) and list(out.columns) == list(names)
    assert aligner.keypoints_ == KEYPOINTS and aligner.center_indices_.tolist() == [3]
    assert_allclose(out[["spine_x", "spine_y"]].to_numpy(), 0.0, atol=1e-9)
    clone_ = clone(aligner)
    assert clone_.get_params() == aligner.get_params()


def test_egocentric_aligner_default_names_without_keypoints():
    X = to_flat(_poses(np.random.default_rng(14)))
    aligner = EgocentricAligner(nose=0, tail=4).fit(X)
    assert aligner.get_feature_names_out()[:4].tolist() == ["kp0_x", "kp0_y", "kp0_z", "kp1_x"]
    with pytest.raises(ValueError, match="nose='nose' is not a keypoint.*integer index"):
        EgocentricAligner().fit(X)
    with pytest.raises(ValueError, match="disagree with the keypoints of X's feature names"):
        EgocentricAligner(keypoints=list("abcde")).fit(
            pd.DataFrame(X, columns=make_feature_names(KEYPOINTS))
        )
    with pytest.raises(ValueError, match="nose and tail must be different"):
        EgocentricAligner(nose=0, tail=0).fit(X)
    with pytest.raises(ValueError, match="not a positive multiple of 3"):
        EgocentricAligner(nose=0, tail=1).fit(X[:, :7])
    with pytest.raises(ValueError, match="order"):
        shuffled = make_feature_names(KEYPOINTS, ["z", "y", "x"])
        EgocentricAligner().fit(pd.DataFrame(X, columns=shuffled))


def test_egocentric_aligner_on_real_mouse_gives_a_mouse_shaped_spread():
    # Origin of the data: github.com/talmolab/stac-mjx (BSD-3-Clause).
    mouse = load_mouse3d()
    aligner = EgocentricAligner(nose="Nose", tail="Tail_0", keypoints=mouse.keypoints)
    X = to_flat(mouse.poses)
    A = to_pose_array(aligner.fit_transform(X), 3)
    k = mouse.keypoints.index
    nose_x, tail_x = A[:, k("Nose"), 0], A[:, k("Tail_0"), 0]
    assert 40 < np.median(nose_x) < 70 and nose_x.min() > 30 and nose_x.max() < 80
    assert_allclose(tail_x, -nose_x, atol=1e-9)
    assert_allclose(A[:, [k("Nose"), k("Tail_0")], 1], 0.0, atol=1e-9)
    body = [k(name) for name in ("Neck", "Spine", "Trunk", "Head")]
    assert np.median(np.abs(A[:, body, 1])) < 10  # the body lies along x
    spread_x = np.ptp(A[..., 0], axis=1)
    spread_y = np.ptp(A[..., 1], axis=1)
    assert np.median(spread_y) < 0.6 * np.median(spread_x)
    assert_allclose(A[..., 2], mouse.poses[..., 2])  # heights untouched
    heading, offset = aligner.compute_transform(X)
    assert_allclose(aligner.inverse_transform(to_flat(A), heading, offset), X, atol=1e-9)
    assert_allclose(_bones(A[:200]), _bones(mouse.poses[:200]), atol=1e-9)


def test_egocentric_aligner_groups_route_through_a_pipeline():
    import sklearn
    from sklearn.pipeline import make_pipeline

    from sklift.preprocessing import ViewRotator

    P = _poses(np.random.default_rng(15), n_frames=6)
    P[3, 0] = np.nan
    X = to_flat(P)
    groups = np.array([0, 0, 0, 1, 1, 1])
    expected = to_flat(align_egocentric(P, nose=0, tail=4, groups=groups)[0])
    with sklearn.config_context(enable_metadata_routing=True):
        pipe = make_pipeline(EgocentricAligner(nose=0, tail=4), ViewRotator(angle=0.0))
        assert_allclose(pipe.fit_transform(X, groups=groups), expected, atol=1e-12)
        assert_allclose(pipe.transform(X, groups=groups), expected, atol=1e-12)
        assert not np.allclose(pipe.transform(X)[3, 3:], expected[3, 3:])


@pytest.mark.parametrize("missing", ["carry", "nan"])
def test_align_egocentric_checks_groups(missing):
    P = _poses(np.random.default_rng(16), n_frames=4)
    with pytest.raises(ValueError, match="one sequence id per row"):
        align_egocentric(P, nose=0, tail=4, missing=missing, groups=[0, 1])


def test_zero_frames_is_a_clear_error():
    from sklift.lifting import make_lifting_data

    with pytest.raises(ValueError, match="0 frames"):
        align_egocentric(np.zeros((0, 9)), nose=0, tail=1)
    with pytest.raises(ValueError, match="0 frames"):
        make_lifting_data(np.zeros((0, 3, 3)), "xy", nose=0, tail=1)
