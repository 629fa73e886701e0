"""Behaviour a user relies on that no other test pins down: each test here fails if that
behaviour is quietly taken out (the DLT's reweighting, the soft_l1 loss, the visibility
channel of ViewLifter's occluded copy, the undistortion's Newton iterations)."""

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal
from scipy.optimize import least_squares
from sklearn.base import BaseEstimator, RegressorMixin

from sklift.cameras import Camera
from sklift.datasets import load_mouse3d, look_at
from sklift.lifting import ViewLifter, view_coordinates
from sklift.triangulation import triangulate_dlt
from sklift.utils import make_feature_names


def _jumps(det, rng, fraction):
    """Detections with Gaussian noise of 1 px and confident outliers 20 to 60 px off."""
    det = det + rng.normal(scale=1.0, size=det.shape)
    bad = rng.random(det.shape[:3]) < fraction
    angle = rng.uniform(-np.pi, np.pi, bad.sum())
    jump = rng.uniform(20.0, 60.0, bad.sum())[:, None]
    det[bad] += jump * np.stack([np.cos(angle), np.sin(angle)], axis=1)
    return det


def test_plain_dlt_is_the_least_squares_point_in_pixels_at_very_different_depths():
    """Without refinement the DLT is reweighted by each camera's depth (Hartley & Sturm):
    its point is the least-squares optimum of the pixel reprojection error, not the
    algebraic one, which weighs the far cameras' pixels less."""
    rng = np.random.default_rng(0)
    centers = [[150, 0, 60], [0, 2500, 300], [-300, -300, 200], [2000, -1500, 500]]
    cams = [look_at(c, [0, 0, 0], name=f"c{i}", size=(1280, 1024)) for i, c in enumerate(centers)]
    truth = rng.uniform(-30, 30, size=(20, 1, 3))
    det = np.stack([c.project(truth) for c in cams], axis=1)
    det += rng.normal(scale=1.0, size=det.shape)
    plain = triangulate_dlt(det, cams, refine=False, outlier_threshold=None).points[:, 0]

    def residuals(X, obs):
        return np.concatenate([c.project(X) - o for c, o in zip(cams, obs, strict=True)])

    best = np.array(
        [
            least_squares(residuals, t, args=(o,), xtol=1e-12, ftol=1e-12).x
            for t, o in zip(truth[:, 0], det[:, :, 0], strict=True)
        ]
    )
    # The noise moves the optimum about 1 mm from the truth; the plain DLT stays within
    # 0.02 mm of the optimum (the algebraic solution misses it by millimetres).
    assert np.abs(best - truth[:, 0]).max() > 0.5
    assert_allclose(plain, best, rtol=0, atol=0.02)


def test_soft_l1_resists_outliers_that_least_squares_averages_in():
    """With outlier views and no view rejection, loss="soft_l1" keeps the points far
    closer to the truth than plain least squares (loss="linear") does."""
    rng = np.random.default_rng(0)
    angles = np.linspace(0, 2 * np.pi, 6, endpoint=False)
    cams = [
        look_at([400 * np.cos(a), 400 * np.sin(a), 150], [0, 0, 0], name=f"c{i}", size=(1280, 1024))
        for i, a in enumerate(angles)
    ]
    truth = rng.uniform(-40, 40, size=(100, 4, 3))
    det = _jumps(np.stack([c.project(truth) for c in cams], axis=1), rng, fraction=0.15)

    def error(loss):
        points = triangulate_dlt(det, cams, loss=loss, outlier_threshold=None).points
        return np.linalg.norm(points - truth, axis=-1).mean()

    # (On these detections: about 3.3 mm for least squares, 0.7 mm for soft_l1.)
    assert error("soft_l1") < 0.4 * error("linear")


class _RecordingLifter(RegressorMixin, BaseEstimator):
    """A lifter that keeps what it was trained on (``X_``) and predicts zeros."""

    def __init__(self, n_dims_target=1):
        self.n_dims_target = n_dims_target

    def fit(self, X, y):
        self.X_ = np.array(X, dtype=float, copy=True)
        self.n_outputs_ = np.shape(y)[1]
        return self

    def predict(self, X):
        return np.zeros((len(X), self.n_outputs_))


def test_view_lifter_occluded_copy_tells_the_lifter_what_it_hid():
    """keypoint_dropout with missing="mask": in the occluded copy of the training frames the
    visibility channel is 0 exactly where a keypoint was hidden (its input is then its fill
    over time, not the observation) and 1 where the observation is kept."""
    keypoints = ["Nose", "Ear_L", "Ear_R", "Tail_0"]
    mouse = load_mouse3d(return_X=True, as_frame=True).X
    Y3d = mouse[list(make_feature_names(keypoints, ["x", "y", "z"]))].iloc[:300]
    X2d = view_coordinates(Y3d, "xz")  # a side view: the inputs are the view's coordinates
    model = ViewLifter(
        "xz",
        _RecordingLifter(),
        missing="mask",
        keypoint_dropout=0.3,
        occlusion_length=5,
        calibration_fraction=0.0,
        augment=(),
        random_state=0,
    ).fit(X2d, Y3d)
    n, k = len(X2d), len(keypoints)
    Z = model.lifter_.X_
    assert Z.shape == (2 * n, 3 * k)  # the frames, then their occluded copy
    inputs, occluded = Z[:n, : 2 * k], Z[n:, : 2 * k]
    assert_array_equal(Z[:n, 2 * k :], 1.0)  # every keypoint of X2d is seen
    visible = Z[n:, 2 * k :]
    assert set(np.unique(visible)) == {0.0, 1.0}
    assert 0.15 < 1.0 - visible.mean() < 0.45  # about keypoint_dropout hidden
    # Kept: the observation itself (up to rounding); hidden: another value (the fill).
    close = np.isclose(occluded, inputs, rtol=1e-12, atol=1e-12)
    same = close.reshape(n, k, 2).all(axis=-1)
    assert_array_equal(same, visible == 1.0)


@pytest.mark.parametrize(
    "dist",
    [
        [-0.25, 0.05, 0.001, -0.001, 0.0],
        [-0.3, 0.08, 0.0, 0.0, -0.005],
        [0.3, 0.1, 0.002, 0.001, 0],
    ],
    ids=["barrel", "barrel k3", "pincushion"],
)
def test_undistort_inverts_a_strong_lens_at_the_image_corners(dist):
    """Pixels at the corners of a strongly distorted lens (about 300 px of distortion) are
    undistorted to within 1e-6 px: the points that converge slowest get their iterations."""
    K = [[800.0, 0, 640], [0, 800.0, 512], [0, 0, 1]]
    cam = Camera("lens", K, dist, np.eye(3), np.zeros(3), size=(1280, 1024))
    corners = np.array([[0, 0], [1280, 0], [0, 1024], [1280, 1024], [1, 1], [1279, 1023]], float)
    # Mixed with points near the centre, which converge in the first steps.
    pixels = np.concatenate([corners, np.array([[640.0, 512.0], [700, 500], [600, 530]])])
    undistorted = cam.undistort(pixels)
    assert np.abs(undistorted[:4] - corners[:4]).max() > 100  # a strong distortion there
    assert_allclose(cam.distort(undistorted), pixels, rtol=0, atol=1e-6)
