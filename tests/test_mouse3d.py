import numpy as np
from numpy.testing import assert_allclose

from sklift.datasets import load_mouse3d


def test_load_mouse3d_shapes_and_units():
    m = load_mouse3d()
    assert m.poses.shape == (3600, 34, 3) and m.poses.dtype == np.float64
    assert len(m.keypoints) == 34 and m.keypoints[0] == "Nose"
    assert m.units == "mm"
    assert "stac-mjx" in m.description and "BSD-3-Clause" in m.description
    assert not np.isnan(m.poses).any()


def test_load_mouse3d_z_up_frame_puts_paws_on_the_floor():
    m = load_mouse3d()
    k = m.keypoints
    paws = m.poses[:, [k.index("MTP_L"), k.index("MTP_R")], 2]
    assert abs(np.median(paws)) < 8  # hind paws near z = 0
    # the ears are above the paws almost always, and the spine is well above the floor
    assert np.mean(m.poses[:, k.index("Ear_L"), 2] > np.median(paws)) > 0.95
    assert np.median(m.poses[:, k.index("Trunk"), 2]) > 20


def test_load_mouse3d_frames_are_related_by_a_rigid_motion():
    z_up, orig = load_mouse3d(), load_mouse3d(frame="original")
    assert_allclose((orig.poses - z_up.origin) @ z_up.rotation.T, z_up.poses, atol=1e-9)
    assert_allclose(z_up.rotation @ z_up.rotation.T, np.eye(3), atol=1e-12)
    # in the file's own frame the floor normal points to -y
    assert z_up.rotation[2, 1] < -0.95


def test_load_mouse3d_return_X():
    m = load_mouse3d(return_X=True)
    assert m.X.shape == (3600, 102)
    assert m.feature_names[:3].tolist() == ["Nose_x", "Nose_y", "Nose_z"]
