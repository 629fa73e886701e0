"""Property tests (hypothesis): inverses round-trip and guards hold on any valid input."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from sklift.cameras import Camera
from sklift.datasets import look_at
from sklift.preprocessing import align_egocentric, filter_by_confidence, unalign_egocentric
from sklift.utils import COORDINATE_BOUND, check_coordinate_bound

SETTINGS = settings(max_examples=40, deadline=None)
coords = st.floats(-500, 500, allow_nan=False, width=64)


def _poses(n_frames, n_keypoints, n_dims=3):
    return arrays(np.float64, (n_frames, n_keypoints, n_dims), elements=coords)


@SETTINGS
@given(P=_poses(4, 3))
def test_egocentric_alignment_round_trips(P):
    # A heading needs the nose and tail base apart.
    small = np.linalg.norm(P[:, 0, :2] - P[:, 1, :2], axis=1) < 1
    P[small, 0, :2] = P[small, 1, :2] + [5.0, 0.0]
    aligned, heading, offset = align_egocentric(P, nose=0, tail=1, return_transform=True)
    back = unalign_egocentric(aligned, heading, offset)
    np.testing.assert_allclose(back, P, atol=1e-8)
    # The tail base -> nose direction is along +x after alignment.
    d = aligned[:, 0, :2] - aligned[:, 1, :2]
    np.testing.assert_allclose(d[:, 1], 0.0, atol=1e-8)
    assert np.all(d[:, 0] > 0)


@SETTINGS
@given(
    azimuth=st.floats(-np.pi, np.pi),
    elevation=st.floats(-1.4, 1.4),
    distance=st.floats(200, 2000),
    points=arrays(np.float64, (6, 3), elements=st.floats(-80, 80, width=64)),
)
def test_projection_and_normalisation_round_trip(azimuth, elevation, distance, points):
    center = distance * np.array(
        [
            np.cos(elevation) * np.cos(azimuth),
            np.cos(elevation) * np.sin(azimuth),
            np.sin(elevation),
        ]
    )
    cam = look_at(center, [0.0, 0.0, 0.0], size=(1280, 1024))
    pixels = cam.project(points)
    rays = cam.normalize(pixels)
    xc = cam.to_camera_frame(points)
    np.testing.assert_allclose(rays, xc[:, :2] / xc[:, 2:], atol=1e-9)


@SETTINGS
@given(k1=st.floats(-0.3, 0.3), k2=st.floats(-0.1, 0.1), p=st.floats(-0.01, 0.01))
def test_undistortion_inverts_distortion(k1, k2, p):
    cam = Camera(
        "c", K=[[1500.0, 0, 640], [0, 1500.0, 512], [0, 0, 1]], dist=[k1, k2, p, -p, 0.0],
        R=np.eye(3), t=[0.0, 0.0, 500.0],
    )  # fmt: skip
    grid = np.stack(np.meshgrid(np.linspace(-60, 60, 5), np.linspace(-50, 50, 5)), -1)
    points = np.concatenate([grid.reshape(-1, 2), np.zeros((25, 1))], axis=1)
    rays = cam.normalize(cam.project(points))
    np.testing.assert_allclose(rays, points[:, :2] / 500.0, atol=1e-7)


@SETTINGS
@given(
    values=arrays(np.float64, (5, 6), elements=st.floats(-1e5, 1e5, width=64)),
    row=st.integers(0, 4),
    col=st.integers(0, 5),
    big=st.floats(1.01 * COORDINATE_BOUND, 1e300),
)
def test_one_huge_coordinate_is_always_named(values, row, col, big):
    check_coordinate_bound(values)  # plausible values pass
    values[row, col] = big
    with pytest.raises(ValueError, match=f"first at row {row}, column {col}"):
        check_coordinate_bound(values)


@SETTINGS
@given(
    lik=arrays(np.float64, (6, 2), elements=st.floats(0, 1, width=64)),
    threshold=st.floats(0, 1),
)
def test_confidence_filter_drops_exactly_the_low_detections(lik, threshold):
    X = np.zeros((6, 6))
    X[:, 2], X[:, 5] = lik[:, 0], lik[:, 1]
    X[:, [0, 1, 3, 4]] = 7.0
    out = filter_by_confidence(X, threshold=threshold)
    low = lik < threshold
    assert np.array_equal(np.isnan(out[:, [0, 3]]), low)
    assert np.array_equal(out[:, [2, 5]], lik)  # the likelihoods stay
    assert not np.shares_memory(out, X)
