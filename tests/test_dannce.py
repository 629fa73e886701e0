import numpy as np
import pytest
from numpy.testing import assert_allclose

from sklift.cameras import Camera
from sklift.datasets import load_dannce_rig
from sklift.utils import check_multiview


def test_load_dannce_rig_shapes_and_names():
    rig = load_dannce_rig()
    assert rig.camera_names == [f"Camera{i}" for i in range(1, 7)]
    assert [c.name for c in rig.cameras] == rig.camera_names
    assert all(isinstance(c, Camera) for c in rig.cameras)
    assert rig.labels3d.shape == (91, 22, 3)
    assert rig.labels2d.shape == (91, 6, 22, 2)
    assert len(rig.keypoints) == 22
    assert rig.units == "mm"
    assert "github.com/spoonsso/dannce" in rig.description


@pytest.mark.parametrize("camera", range(6))
def test_load_dannce_rig_labels_reproject_exactly(camera):
    rig = load_dannce_rig()
    pixels = rig.cameras[camera].project(rig.labels3d)
    assert_allclose(pixels, rig.labels2d[:, camera], atol=1e-6)


def test_load_dannce_rig_detections_match_labels():
    rig = load_dannce_rig()
    values, cameras, keypoints = check_multiview(rig.detections)
    assert cameras == rig.camera_names
    assert keypoints == rig.keypoints
    assert_allclose(values[..., :2], rig.labels2d)
    labelled = np.isfinite(rig.labels2d).all(axis=-1)
    assert_allclose(values[..., 2], labelled.astype(float))
    # A keypoint missing in 3D is missing in every camera.
    assert np.array_equal(labelled, np.isfinite(rig.labels3d).all(axis=-1)[:, None].repeat(6, 1))


def test_load_dannce_rig_floor_is_near_zero_and_z_up():
    rig = load_dannce_rig()
    z = rig.labels3d[..., 2]
    assert -5 < np.nanmin(z) < 5
    paws = [rig.keypoints.index(k) for k in ("HindpawL", "HindpawR")]
    assert np.nanmedian(rig.labels3d[:, paws, 2]) < np.nanmedian(z)


def test_load_dannce_rig_returns_fresh_arrays():
    a, b = load_dannce_rig(), load_dannce_rig()
    a.labels3d[0, 0, 0] = 1e6
    assert b.labels3d[0, 0, 0] != 1e6
