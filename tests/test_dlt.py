import pickle
import tracemalloc
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from numpy.testing import assert_allclose, assert_array_equal
from sklearn.base import clone
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import FunctionTransformer

from conftest import SHARED_DATA
from sklift.cameras import Camera, cameras_from_projection_matrices
from sklift.datasets import look_at as datasets_look_at
from sklift.io import write_anipose_calibration
from sklift.triangulation import DLTSettings, DLTTriangulator, triangulate_dlt
from sklift.triangulation.dlt._linear import block_scratch
from sklift.utils import multiview_to_frame

DATA = SHARED_DATA
DANNCE = DATA / "dannce_mouse2_calibration_labels.npz"
# The plain DLT: no refinement, no outlier rejection.
PLAIN = {"refine": False, "outlier_threshold": None}


def look_at(name, center, target=(0.0, 0.0, 0.0), f=1000.0, dist=None, size=(1280, 1024)):
    """sklift.datasets.look_at with slightly anisotropic intrinsics (fy = 1.01 fx)."""
    K = [[f, 0, size[0] / 2], [0, f * 1.01, size[1] / 2], [0, 0, 1]]
    return datasets_look_at(center, target, name=name, K=K, dist=dist, size=size)


def ring_rig(n=5, radius=400.0, height=150.0, distortion=True):
    cams = []
    for i, a in enumerate(np.linspace(0, 2 * np.pi, n, endpoint=False)):
        dist = [-0.2 + 0.02 * i, 0.1, 0.001, -0.001, 0.0] if distortion else None
        cams.append(look_at(f"cam{i}", [radius * np.cos(a), radius * np.sin(a), height], dist=dist))
    return cams


def project_all(cams, points):
    """points (F, K, 3) -> detections (F, C, K, 3) with likelihood 1."""
    px = np.stack([c.project(points) for c in cams], axis=1)
    return np.concatenate([px, np.ones(px.shape[:-1] + (1,))], axis=-1)


def with_outliers(det, rng, fraction=0.08, noise=1.0):
    """Detections with Gaussian noise and confident outliers 20 to 60 px off; and their mask."""
    det = det.copy()
    det[..., :2] += rng.normal(scale=noise, size=det[..., :2].shape)
    bad = rng.random(det.shape[:3]) < fraction
    angle = rng.uniform(-np.pi, np.pi, bad.sum())
    jump = rng.uniform(20.0, 60.0, bad.sum())[:, None]
    det[..., :2][bad] += jump * np.stack([np.cos(angle), np.sin(angle)], axis=1)
    return det, bad


def mean_error(points, truth):
    return np.nanmean(np.linalg.norm(points - truth, axis=-1))


@pytest.fixture
def rng():
    return np.random.default_rng(0)


@pytest.fixture
def synthetic(rng):
    cams = ring_rig()
    points = rng.uniform(-40, 40, size=(60, 8, 3))
    return cams, points, project_all(cams, points)


@pytest.fixture(scope="module")
def dannce():
    if not DANNCE.is_file():
        pytest.skip(f"real data file {DANNCE} is not present")
    d = np.load(DANNCE)
    cams = [
        Camera(f"Camera{i + 1}", d["K"][i], d["dist"][i], d["R"][i], d["t"][i]) for i in range(6)
    ]
    return cams, d["labels3d"], d["labels2d"], [str(k) for k in d["keypoints"]]


# ---------------------------------------------------------------- real 6-camera rig (DANNCE)


@pytest.mark.parametrize(
    "options", [{}, PLAIN, {"loss": "cauchy"}], ids=["default", "plain", "cauchy"]
)
@pytest.mark.parametrize("solver", ["linear", "eigh", "svd"])
def test_triangulate_dlt_dannce_labels_exact(dannce, solver, options):
    cams, labels3d, labels2d, _ = dannce
    result = triangulate_dlt(labels2d, cams, solver=solver, **options)
    labelled = np.isfinite(labels3d).all(axis=-1)
    assert_allclose(result.points[labelled], labels3d[labelled], atol=1e-6)
    assert np.isnan(result.points[~labelled]).all()
    assert (result.n_cameras[~labelled] == 0).all()
    assert (result.n_cameras[labelled] == 6).all()
    assert result.views_used.transpose(0, 2, 1)[labelled].all()
    assert not result.views_rejected.any()
    assert np.nanmax(result.reprojection_error) < 1e-6


def test_triangulate_dlt_dannce_noise_default_as_good_as_plain(dannce, rng):
    """On Gaussian noise the Huber default is the least-squares point: no loss of accuracy."""
    cams, labels3d, labels2d, _ = dannce
    noisy = labels2d + rng.normal(size=labels2d.shape)
    errors = {
        name: mean_error(triangulate_dlt(noisy, cams, **kw).points, labels3d)
        for name, kw in {
            "plain": PLAIN,
            "default": {},
            "soft_l1": {"loss": "soft_l1", "f_scale": 2.0},
        }.items()
    }
    # 1 px of noise on the real rig gives 0.150-0.151 mm (seeds 0-2): a lost undistortion or
    # weighting moves it far beyond 0.17.
    assert errors["plain"] < 0.17
    assert errors["default"] <= errors["plain"] * 1.005
    # A loss that down-weights every view gives up a little on pure Gaussian noise.
    assert errors["soft_l1"] <= errors["plain"] * 1.03


def test_triangulate_dlt_dannce_outliers_rejected(dannce, rng):
    cams, labels3d, labels2d, _ = dannce
    det = np.concatenate([labels2d, np.ones(labels2d.shape[:-1] + (1,))], axis=-1)
    noisy, bad = with_outliers(det, rng, fraction=0.1)
    plain = triangulate_dlt(noisy, cams, **PLAIN)
    refined = triangulate_dlt(noisy, cams, outlier_threshold=None)
    robust = triangulate_dlt(noisy, cams)
    e_plain, e_refined, e_robust = (
        mean_error(r.points, labels3d) for r in (plain, refined, robust)
    )
    assert e_robust < 0.25 * e_plain
    assert e_robust < 0.8 * e_refined
    assert e_robust < 0.3
    # The views it leaves out are the outliers, and it finds nearly all of them.
    labelled = np.isfinite(labels3d).all(axis=-1)[:, None, :] & np.ones((1, 6, 1), bool)
    rejected = robust.views_rejected
    assert (rejected & bad).sum() >= 0.98 * rejected.sum()
    assert (rejected & bad).sum() >= 0.9 * (bad & labelled).sum()
    assert_array_equal(robust.n_cameras, robust.views_used.sum(axis=1))


def test_dlt_triangulator_dannce_dataframe(dannce):
    cams, labels3d, labels2d, keypoints = dannce
    det = np.concatenate([labels2d, np.ones(labels2d.shape[:-1] + (1,))], axis=-1)
    frame = multiview_to_frame(det, [c.name for c in cams], keypoints)
    # Cameras in another order in the DataFrame: matched by name.
    frame = frame[[c.name for c in cams[::-1]]]
    tri = DLTTriangulator(cams).fit(frame)
    assert tri.keypoints_ == keypoints
    poses = tri.set_output(transform="pandas").transform(frame)
    assert list(poses.columns[:3]) == ["EarL_x", "EarL_y", "EarL_z"]
    labelled = np.isfinite(labels3d).all(axis=-1)
    got = poses.to_numpy().reshape(labels3d.shape)
    assert_allclose(got[labelled], labels3d[labelled], atol=1e-6)


# ---------------------------------------------------------------- synthetic rigs


def test_triangulate_dlt_synthetic_exact_and_sub_mm(synthetic, rng):
    cams, points, det = synthetic
    assert_allclose(triangulate_dlt(det, cams).points, points, atol=1e-6)
    noisy = det.copy()
    noisy[..., :2] += rng.normal(size=noisy[..., :2].shape)
    for options in (PLAIN, {}):
        r = triangulate_dlt(noisy, cams, **options)
        assert np.linalg.norm(r.points - points, axis=-1).mean() < 1.0
        assert 0.5 < np.nanmean(r.reprojection_error) < 1.5


@pytest.mark.parametrize("loss", ["linear", "soft_l1", "huber", "cauchy"])
@pytest.mark.parametrize("solver", ["linear", "eigh", "svd"])
@pytest.mark.parametrize("refine", [True, False])
def test_triangulate_dlt_exact_projections_recovered(synthetic, loss, solver, refine):
    cams, points, det = synthetic
    r = triangulate_dlt(det, cams, loss=loss, solver=solver, refine=refine, f_scale=0.5)
    assert_allclose(r.points, points, atol=1e-6)
    assert r.views_used.all() and not r.views_rejected.any()


def test_triangulate_dlt_injected_outlier_view_is_rejected_and_reported(synthetic):
    cams, points, det = synthetic
    bad = det.copy()
    bad[:10, 2, 0, :2] += [40.0, -25.0]  # camera 2 confidently wrong on keypoint 0
    r = triangulate_dlt(bad, cams)
    assert_allclose(r.points, points, atol=1e-6)
    assert not r.views_used[:10, 2, 0].any()
    expected = np.zeros(det.shape[:3], dtype=bool)
    expected[:10, 2, 0] = True
    assert_array_equal(r.views_rejected, expected)
    assert_array_equal(r.views_used, ~expected)
    assert (r.n_cameras[:10, 0] == 4).all() and (r.n_cameras[10:] == 5).all()
    assert np.nanmax(r.reprojection_error) < 1e-6
    # Without the rejection the view stays in: the robust loss only limits its pull.
    kept = triangulate_dlt(bad, cams, outlier_threshold=None)
    assert kept.views_used.all() and not kept.views_rejected.any()
    e_kept = np.linalg.norm(kept.points[:10, 0] - points[:10, 0], axis=-1)
    e_plain = np.linalg.norm(
        triangulate_dlt(bad, cams, **PLAIN).points[:10, 0] - points[:10, 0], axis=-1
    )
    assert (e_kept > 1e-3).all() and (e_kept < e_plain).all()


def test_triangulate_dlt_two_outlier_views_rejected(rng):
    cams = ring_rig(6)
    points = rng.uniform(-30, 30, size=(20, 3, 3))
    det = project_all(cams, points)
    det[:, 1, 1, :2] += [50.0, 10.0]
    det[:, 4, 1, :2] += [-20.0, 45.0]
    for refine in (True, False):
        r = triangulate_dlt(det, cams, refine=refine)
        assert_allclose(r.points, points, atol=1e-6)
        assert r.views_rejected[:, [1, 4], 1].all()
        assert r.views_rejected.sum() == 2 * len(points)


def test_triangulate_dlt_robust_points_are_huber_fits_of_the_inlier_views(rng):
    """Outlier views rejected exactly, and each point the Huber fit in px of the views kept.

    An independent reference: scipy's least_squares on the Huber cost (f_scale=3) of the
    distances in px of the views the default kept, some of them 6 to 10 px off (kept, but
    down-weighted), from cameras at different distances. The refinement's fixed point differs
    from it by terms of second order in the residuals (up to 4 um here); without the depth
    weights or with the squared loss it is more than 0.5 mm off.
    """
    from scipy.optimize import least_squares

    K = [[1000.0, 0, 640], [0, 1000.0, 512], [0, 0, 1]]
    angles = np.linspace(0, 2 * np.pi, 6, endpoint=False)
    radii = [250.0, 450.0, 700.0, 300.0, 550.0, 400.0]
    cams = [
        datasets_look_at([d * np.cos(a), d * np.sin(a), 150], (0, 0, 0), name=f"c{i}", K=K)
        for i, (a, d) in enumerate(zip(angles, radii, strict=True))
    ]
    points = rng.uniform(-30, 30, size=(10, 4, 3))
    det = project_all(cams, points)
    det[..., :2] += rng.normal(scale=0.5, size=det[..., :2].shape)
    det[:, 3, :2, :2] += [6.0, -8.0]  # off, but within the outlier threshold
    bad = np.zeros(det.shape[:3], dtype=bool)
    bad[:, 1, 1] = bad[:, 2, 2] = bad[:, 4, 2] = True  # one and two outlier views
    bad[::2, 0, 3] = True
    angle = rng.uniform(-np.pi, np.pi, bad.sum())
    jump = rng.uniform(25.0, 60.0, bad.sum())[:, None]
    det[..., :2][bad] += jump * np.stack([np.cos(angle), np.sin(angle)], axis=1)
    r = triangulate_dlt(det, cams)
    assert_array_equal(r.views_rejected, bad)
    for f, k in np.ndindex(points.shape[:2]):
        kept = np.flatnonzero(r.views_used[f, :, k])

        def residuals(X, f=f, k=k, kept=kept):
            # Each view's 2-vector scaled so that its squared norm is 9 rho(|r|^2 / 9):
            # Huber on the view's distance in px (scipy's loss= would take x and y apart).
            r = np.stack([cams[c].project(X[None])[0] - det[f, c, k, :2] for c in kept])
            z = np.sum(r**2, axis=1) / 9.0
            scale = np.where(z > 1, np.sqrt((2 * np.sqrt(np.maximum(z, 1)) - 1) / z), 1.0)
            return (r * scale[:, None]).ravel()

        fit = least_squares(residuals, points[f, k], xtol=1e-12, ftol=1e-12, gtol=1e-12)
        assert_allclose(r.points[f, k], fit.x, atol=1e-2)


def test_triangulate_dlt_rejection_keeps_min_cameras(rng):
    cams = ring_rig(3)
    points = rng.uniform(-30, 30, size=(5, 2, 3))
    det = project_all(cams, points)
    det[:, 0, 0, :2] += 40.0
    r = triangulate_dlt(det, cams)
    assert r.views_rejected[:, 0, 0].all() and (r.n_cameras[:, 0] == 2).all()
    assert_allclose(r.points, points, atol=1e-6)
    # min_cameras=3 leaves no view to spare: the view stays in, and no more rejection with
    # two cameras only.
    for kept in (triangulate_dlt(det, cams, min_cameras=3), triangulate_dlt(det[:, :2], cams[:2])):
        assert not kept.views_rejected.any() and kept.views_used.all()


def test_triangulate_dlt_likelihood_below_threshold_excluded(synthetic):
    cams, points, det = synthetic
    bad = det.copy()
    bad[:, 0, :, :2] += 200.0  # camera 0 is badly wrong ...
    bad[:, 0, :, 2] = 0.3  # ... and says so
    with pytest.warns(UserWarning, match="cam0"):
        r = triangulate_dlt(bad, cams, likelihood_threshold=0.5)
    assert_allclose(r.points, points, atol=1e-6)
    assert (r.n_cameras == 4).all()
    assert not r.views_used[:, 0].any() and not r.views_rejected.any()
    # Below the threshold of 0.2 it counts again: the default rejects it as an outlier, the
    # plain DLT averages it into the points.
    r = triangulate_dlt(bad, cams, likelihood_threshold=0.2)
    assert r.views_rejected[:, 0].all() and (r.n_cameras == 4).all()
    assert_allclose(r.points, points, atol=1e-6)
    r = triangulate_dlt(bad, cams, likelihood_threshold=0.2, **PLAIN)
    assert (r.n_cameras == 5).all()
    assert np.abs(r.points - points).max() > 1.0


def test_triangulate_dlt_seeded_results_repeat(rng, monkeypatch):
    """The same detections give the same points, in any blocks, on any number of threads."""
    import sklift.triangulation.dlt._pipeline as dlt

    cams = ring_rig()
    points = rng.uniform(-40, 40, size=(50, 6, 3))
    det, _ = with_outliers(project_all(cams, points), np.random.default_rng(1))
    first = triangulate_dlt(det, cams)
    again = triangulate_dlt(det, cams)
    for key in ("points", "reprojection_error", "views_used", "n_cameras"):
        assert_array_equal(first[key], again[key])
    monkeypatch.setattr(dlt, "_BLOCK_VIEWS", 7 * 5 * 6)  # blocks of 7 frames
    for n_jobs in (None, 2):
        other = triangulate_dlt(det, cams, n_jobs=n_jobs)
        assert_allclose(other.points, first.points, atol=1e-9)
        assert_array_equal(other.views_used, first.views_used)


def test_triangulate_dlt_weights_replace_likelihood(synthetic):
    cams, points, det = synthetic
    bad = det.copy()
    bad[:, 1, :, :2] += 50.0
    weights = np.ones(det.shape[:-1])
    weights[:, 1] = 0.0
    with pytest.warns(UserWarning, match="cam1"):
        r = triangulate_dlt(bad, cams, weights=weights)
    assert_allclose(r.points, points, atol=1e-6)
    with pytest.raises(ValueError, match="weights must have shape"):
        triangulate_dlt(bad, cams, weights=weights[:, :2])


def test_triangulate_dlt_min_cameras_and_nan(synthetic):
    cams, points, det = synthetic
    partial = det.copy()
    partial[:10, :3, 0, :2] = np.nan  # keypoint 0 of frames 0-9 seen by 2 cameras only
    partial[10:20, :4, 0, 2] = 0.0  # ... of frames 10-19 by 1 camera only
    r = triangulate_dlt(partial, cams, min_cameras=3)
    assert np.isnan(r.points[:20, 0]).all()
    assert (r.n_cameras[:10, 0] == 2).all() and (r.n_cameras[10:20, 0] == 1).all()
    assert np.isnan(r.reprojection_error[:20, 0]).all()
    assert_allclose(r.points[20:], points[20:], atol=1e-6)
    r = triangulate_dlt(partial, cams, min_cameras=2)
    assert_allclose(r.points[:10, 0], points[:10, 0], atol=1e-6)
    assert np.isnan(r.points[10:20, 0]).all()


def test_triangulate_dlt_projection_matrices_and_toml(tmp_path, rng):
    cams = ring_rig(4, distortion=False)
    points = rng.uniform(-30, 30, size=(5, 3, 3))
    det = project_all(cams, points)
    Ps = [c.P * (i + 1.0) for i, c in enumerate(cams)]  # any scale
    assert_allclose(triangulate_dlt(det, Ps).points, points, atol=1e-6)
    named = cameras_from_projection_matrices(Ps, names=[c.name for c in cams])
    assert [c.name for c in named] == [c.name for c in cams]
    path = tmp_path / "calibration.toml"
    write_anipose_calibration(ring_rig(4), path)
    distorted = project_all(ring_rig(4), points)
    tri = DLTTriangulator(str(path)).fit(distorted)
    assert_allclose(tri.transform(distorted).reshape(points.shape), points, atol=1e-6)
    assert tri.camera_names_ == ["cam0", "cam1", "cam2", "cam3"]


def test_triangulate_dlt_shared_centre_is_degenerate(rng):
    a = look_at("a", [400, 0, 100])
    b = look_at("b", [400, 0, 100], target=[0, 20, 0])  # same centre, other direction
    c = look_at("c", [0, 400, 100])
    points = rng.uniform(-20, 20, size=(4, 2, 3))
    det = project_all([a, b, c], points)
    det[:2, 2, :, 2] = 0.0  # the first frames seen by a and b only
    with pytest.warns(UserWarning, match="share an optical centre"):
        r = triangulate_dlt(det, [a, b, c])
    assert r.degenerate[:2].all() and np.isnan(r.points[:2]).all()
    assert (r.n_cameras[:2] == 2).all()
    assert not r.degenerate[2:].any()
    assert_allclose(r.points[2:], points[2:], atol=1e-6)
    with pytest.raises(ValueError, match="share one optical centre"):
        triangulate_dlt(det[:, :2], [a, b])


def test_triangulate_dlt_camera_without_detections_warns(synthetic):
    cams, points, det = synthetic
    det = det.copy()
    det[:, 2, :, 2] = 0.0
    with pytest.warns(UserWarning, match=r"\['cam2'\] have no detection"):
        r = triangulate_dlt(det, cams)
    assert r.cameras_without_detections == ["cam2"]
    assert_allclose(r.points, points, atol=1e-6)


def test_triangulate_dlt_bad_arguments(synthetic):
    cams, _, det = synthetic
    for kw, match in [
        ({"min_cameras": 1}, "'min_cameras' parameter of triangulate_dlt must be an int"),
        ({"loss": "l2"}, "'loss' parameter of triangulate_dlt must be a str among"),
        ({"outlier_threshold": 0.0}, "'outlier_threshold' parameter of triangulate_dlt"),
        ({"outlier_threshold": "high"}, "'outlier_threshold' parameter of triangulate_dlt"),
        ({"f_scale": -1.0}, "'f_scale' parameter of triangulate_dlt must be a float"),
        ({"max_iter": 0}, "'max_iter' parameter of triangulate_dlt must be an int"),
        ({"refine": "yes"}, "'refine' parameter of triangulate_dlt must be an instance of"),
        ({"n_jobs": 0}, "n_jobs must be None or a non-zero integer"),
    ]:
        with pytest.raises(ValueError, match=match):
            triangulate_dlt(det, cams, **kw)
    with pytest.raises(ValueError, match="at least 2 cameras"):
        triangulate_dlt(det[:, :1], cams[:1])
    with pytest.raises(ValueError, match="single Camera"):
        triangulate_dlt(det, cams[0])
    with pytest.raises(ValueError, match="5 camera names for an array with 4 cameras"):
        triangulate_dlt(det[:, :4], cams)
    with pytest.raises(ValueError, match="got an array of shape"):
        triangulate_dlt(det[0], cams)
    with pytest.raises(ValueError, match="got an array of dtype"):
        triangulate_dlt(det.astype(str), cams)
    weights = np.ones(det.shape[:-1])
    weights[3, 1, 2] = -1.0
    with pytest.raises(ValueError, match="weights must be non-negative"):
        triangulate_dlt(det, cams, weights=weights)
    weights[3, 1, 2] = np.inf
    with pytest.raises(ValueError, match="weights contain inf"):
        triangulate_dlt(det, cams, weights=weights)
    inf_lik = det.copy()
    inf_lik[0, 0, 0, 2] = np.inf
    with pytest.raises(ValueError, match="likelihood inf at frame"):
        triangulate_dlt(inf_lik, cams)


# ---------------------------------------------------------------- the settings object


def test_triangulate_dlt_settings_object_gives_the_keywords_points(synthetic, rng):
    """``settings=DLTSettings(...)``, the same keywords and the estimator agree."""
    cams, _, det = synthetic
    noisy, _ = with_outliers(det, rng)
    chosen = {"loss": "cauchy", "f_scale": 2.0, "outlier_threshold": 10.0, "max_iter": 5}
    by_keyword = triangulate_dlt(noisy, cams, **chosen)
    by_object = triangulate_dlt(noisy, cams, settings=DLTSettings(**chosen))
    assert_allclose(by_object.points, by_keyword.points, rtol=1e-12, atol=1e-9)
    assert_array_equal(by_object.views_used, by_keyword.views_used)
    tri = DLTTriangulator(cams, **chosen).fit(noisy)
    assert_allclose(tri.triangulate(noisy).points, by_object.points, rtol=1e-12, atol=1e-9)
    # The default robust fit is another result: the settings did reach the pipeline.
    assert not np.allclose(triangulate_dlt(noisy, cams).points, by_object.points)


def test_triangulate_dlt_keyword_overrides_settings(synthetic):
    cams, _, det = synthetic
    det = det.copy()
    det[::2, 3, :, 2] = 0.1  # camera 3 unreliable in half the frames
    settings = DLTSettings(min_cameras=5, refine=False)
    five = triangulate_dlt(det, cams, settings=settings)
    assert np.isnan(five.points[::2]).all() and not np.isnan(five.points[1::2]).any()
    two = triangulate_dlt(det, cams, settings=settings, min_cameras=2)
    assert not np.isnan(two.points).any()
    plain = triangulate_dlt(det, cams, refine=False, min_cameras=2)
    assert_allclose(two.points, plain.points, rtol=1e-12, atol=1e-9)
    assert settings.min_cameras == 5  # the user's object is left as it is


def test_triangulate_dlt_unknown_keyword_names_the_settings(synthetic):
    cams, _, det = synthetic
    with pytest.raises(TypeError, match=r"triangulate_dlt got unexpected keyword argument\(s\)"):
        triangulate_dlt(det, cams, min_camera=3)
    with pytest.raises(TypeError) as info:
        triangulate_dlt(det, cams, min_camera=3)
    message = str(info.value)
    assert "did you mean 'min_cameras'" in message
    for name in DLTSettings.names():
        assert repr(name) in message
    with pytest.raises(ValueError, match="'settings' parameter of triangulate_dlt must be"):
        triangulate_dlt(det, cams, settings={"min_cameras": 3})


@pytest.mark.parametrize(
    "bad", [{"min_cameras": 1}, {"loss": "bogus"}, {"outlier_threshold": 0.0}], ids=str
)
def test_triangulate_dlt_bad_setting_is_the_estimators_error(synthetic, bad):
    """A bad setting is the same ValueError, by keyword, on a settings object, in the estimator;
    each names the function or class the user called."""
    cams, _, det = synthetic
    with pytest.raises(ValueError) as estimator:
        DLTTriangulator(cams, **bad).fit(det)
    with pytest.raises(ValueError) as function:
        triangulate_dlt(det, cams, **bad)
    with pytest.raises(ValueError) as over_settings:
        triangulate_dlt(det, cams, settings=DLTSettings(max_iter=3), **bad)
    with pytest.raises(ValueError) as settings:
        DLTSettings(**bad)
    with pytest.raises(ValueError) as replaced:
        DLTSettings().replace(**bad)
    (name,) = bad
    expected = str(estimator.value)
    assert f"The {name!r} parameter of DLTTriangulator must be" in expected
    for info, caller in [
        (function, "triangulate_dlt"),
        (over_settings, "triangulate_dlt"),
        (settings, "DLTSettings"),
        (replaced, "DLTSettings.replace"),
    ]:
        assert str(info.value) == expected.replace("DLTTriangulator", caller)


def test_dlt_settings_are_spelled_once_frozen_and_checked():
    import dataclasses
    import inspect

    defaults = DLTSettings().as_params()
    signature = inspect.signature(DLTTriangulator).parameters
    assert {k: signature[k].default for k in defaults} == defaults
    for name, constraint in DLTSettings._parameter_constraints.items():
        assert DLTTriangulator._parameter_constraints[name] is constraint
    settings = DLTSettings(solver="svd", refine=False)
    with pytest.raises(dataclasses.FrozenInstanceError):
        settings.refine = True
    changed = settings.replace(max_iter=3)
    assert (changed.max_iter, changed.solver, settings.max_iter) == (3, "svd", 20)
    with pytest.raises(TypeError, match=r"DLTSettings.replace got unexpected.*\['maxiter'\]"):
        settings.replace(maxiter=3)
    assert DLTSettings.from_params(DLTTriangulator(None, loss="soft_l1").get_params()) == (
        DLTSettings(loss="soft_l1")
    )


# ---------------------------------------------------------------- the transformer


def test_dlt_triangulator_input_layouts_agree(synthetic, rng):
    """4D, flat (C or F order), DataFrame and float32 detections give the same poses: the
    float32 ones those of their float64 cast, to rounding."""
    cams, points, det = synthetic
    det, _ = with_outliers(det, rng)
    names = [c.name for c in cams]
    kps = [f"k{i}" for i in range(points.shape[1])]
    flat = det.reshape(det.shape[0], -1)
    frame = multiview_to_frame(det, names, kps)
    shuffled = frame[
        [(c, k, q) for c in names[::-1] for k in kps[::-1] for q in ("likelihood", "y", "x")]
    ]
    reference = DLTTriangulator(cams).fit(flat).transform(flat)
    for X in (det, np.asfortranarray(flat), frame, shuffled, pd.DataFrame(flat)):
        tri = DLTTriangulator(cams).fit(X)
        out = tri.transform(X)
        if X is shuffled:
            out = out.reshape(len(out), -1, 3)[:, ::-1].reshape(len(out), -1)
        # Another layout or order puts points elsewhere in the BLAS products: rounding differs.
        assert_allclose(out, reference, rtol=1e-12, atol=1e-10)
    det32 = det.astype(np.float32)
    reference32 = DLTTriangulator(cams).fit(det32.astype(float)).transform(det32.astype(float))
    frame32 = multiview_to_frame(det32, names, kps).astype(np.float32)
    for X in (det32, det32.reshape(len(det32), -1), frame32):
        # Another layout: rounding may differ (compiled loops and BLAS vectorise by layout).
        out = DLTTriangulator(cams).fit(X).transform(X)
        assert_allclose(out, reference32, rtol=1e-12, atol=1e-10)
    assert mean_error(reference.reshape(points.shape), points) < 1.0
    tri = DLTTriangulator(cams, keypoints=kps).fit(flat)
    assert tri.get_feature_names_out()[:3].tolist() == ["k0_x", "k0_y", "k0_z"]
    with pytest.raises(ValueError, match="not a multiple of 15"):
        DLTTriangulator(cams).fit(flat[:, :-1])
    with pytest.raises(ValueError, match="3 keypoint names for X with 8 keypoints"):
        DLTTriangulator(cams, keypoints=["a", "b", "c"]).fit(flat)


@pytest.mark.parametrize("kind", ["4d", "4d float32", "flat float32", "frame", "frame float32"])
def test_dlt_triangulator_transform_does_not_copy_its_input(rng, kind):
    """transform reads the detections block by block: beyond its output and one block's scratch
    it allocates a small fraction of the input, whatever its layout or dtype."""
    import sklift.triangulation.dlt._pipeline as dlt

    cams = ring_rig()
    det = project_all(cams, rng.uniform(-40, 40, size=(20_000, 8, 3)))
    dtype = np.float32 if "float32" in kind else np.float64
    if kind.startswith("frame"):
        X = multiview_to_frame(det, [c.name for c in cams], [f"k{i}" for i in range(8)])
        X = X.astype(dtype)
    elif kind.startswith("flat"):
        X = det.reshape(len(det), -1).astype(dtype)
    else:
        X = det.astype(dtype)
    tri = DLTTriangulator(cams).fit(X)
    scratch = block_scratch(5, (dlt._BLOCK_VIEWS // 40) * 8)._arena.nbytes
    tracemalloc.start()
    try:
        out = tri.transform(X)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < out.nbytes + scratch + 0.2 * det.nbytes
    # float32 pixels are rounded to about 3e-5 px: 1e-5 mm here.
    assert_allclose(out[:5], tri.transform(det[:5]), atol=1e-3)


def test_dlt_triangulator_checks_camera_names(synthetic):
    cams, points, det = synthetic
    kps = [f"k{i}" for i in range(points.shape[1])]
    names = [c.name for c in cams]
    frame = multiview_to_frame(det, names[:4] + ["side9"], kps)
    with pytest.raises(
        ValueError,
        match=r"missing from the detections: \['cam4'\]; not in the calibration: \['side9'\]",
    ):
        DLTTriangulator(cams).fit(frame)
    frame = multiview_to_frame(det, names, kps)
    tri = DLTTriangulator(cams).fit(frame)
    with pytest.raises(ValueError, match="missing from the detections"):
        tri.transform(frame.drop(columns="cam3", level=0))
    extra = pd.concat([frame, multiview_to_frame(det[:, :, :1], names, ["tail"])], axis=1)
    with pytest.raises(ValueError, match=r"keypoint\(s\) \['tail'\] that were not seen in fit"):
        tri.transform(extra)
    sub = DLTTriangulator(cams, keypoints=["k3", "k1"]).fit(frame)
    assert_allclose(sub.transform(frame).reshape(-1, 2, 3), points[:, [3, 1]], atol=1e-6)


def test_dlt_triangulator_report_and_no_mutation(synthetic, rng):
    cams, points, det = synthetic
    tri = DLTTriangulator(cams).fit(det)
    before = pickle.dumps(tri)
    result = tri.triangulate(det)
    assert result.points.shape == points.shape
    assert result.reprojection_error.shape == points.shape[:2]
    assert result.n_cameras.shape == points.shape[:2]
    assert result.views_used.shape == result.views_rejected.shape == det.shape[:3]
    assert np.nanmax(result.reprojection_error) < 1e-6
    assert result.keypoints == tri.keypoints_
    tri.transform(det)
    assert pickle.dumps(tri) == before
    noisy, _ = with_outliers(det, rng)
    names, kps = [c.name for c in cams], list(tri.keypoints_)
    for X in (noisy, noisy.astype(np.float32), multiview_to_frame(noisy, names, kps)):
        copy = X.copy()
        result = tri.triangulate(X)
        assert result.views_rejected.any()
        if isinstance(X, pd.DataFrame):
            pd.testing.assert_frame_equal(X, copy)
        else:
            assert_array_equal(X, copy)


def test_dlt_triangulator_parameter_validation(synthetic):
    cams, _, det = synthetic
    with pytest.raises(ValueError, match="min_cameras"):
        DLTTriangulator(cams, min_cameras=1).fit(det)
    with pytest.raises(ValueError, match="likelihood_threshold"):
        DLTTriangulator(cams, likelihood_threshold=2.0).fit(det)
    with pytest.raises(ValueError, match="outlier_threshold"):
        DLTTriangulator(cams, outlier_threshold=-5.0).fit(det)
    with pytest.raises(ValueError, match="loss"):
        DLTTriangulator(cams, loss="tukey").fit(det)
    with pytest.raises(ValueError, match="n_jobs must be None or a non-zero integer"):
        DLTTriangulator(cams, n_jobs=0).fit(det)
    with pytest.raises(ValueError, match="cameras mixes Camera objects"):
        DLTTriangulator([cams[0], np.eye(3, 4)]).fit(det)


def test_triangulate_dlt_threads_give_same_points(synthetic, monkeypatch):
    import sklift.triangulation.dlt._pipeline as dlt

    cams, points, det = synthetic
    monkeypatch.setattr(dlt, "_BLOCK_VIEWS", 64)  # several blocks for the threads to share
    one = triangulate_dlt(det, cams)
    two = triangulate_dlt(det, cams, n_jobs=2)
    # Threads take larger blocks, so a point sits elsewhere in the BLAS products: rounding.
    assert_allclose(two.points, one.points, rtol=1e-12, atol=1e-10)
    assert_allclose(two.reprojection_error, one.reprojection_error, rtol=1e-12, atol=1e-12)
    assert_array_equal(two.views_used, one.views_used)


def test_triangulate_dlt_rejects_inf_pixels(synthetic):
    cams, _, det = synthetic
    bad = det.copy()
    bad[2, 1, 3, 0] = np.inf
    with pytest.raises(ValueError, match=r"[xy] = inf at frame"):
        triangulate_dlt(bad, cams)
    tri = DLTTriangulator(cams).fit(det)
    for X in (bad, bad.reshape(len(bad), -1)):
        with pytest.raises(ValueError, match=r"[xy] = inf at frame"):
            tri.transform(X)
        with pytest.raises(ValueError, match=r"[xy] = inf at frame 2, camera 'cam1'"):
            DLTTriangulator(cams).fit(X)


def test_dlt_refuses_corrupt_pixels_and_likelihoods_naming_where(synthetic):
    cams, _, det = synthetic
    names = [c.name for c in cams]
    frame = multiview_to_frame(det, names, [f"kp{i}" for i in range(det.shape[2])])
    cases = [
        (("cam2", "kp1", "x"), 1e12, r"x = 1e\+12 \(beyond \+-1e\+06 px: corrupt\) at frame 4, "),
        (("cam0", "kp0", "likelihood"), 1.5, r"likelihood 1.5 at frame 4, camera 'cam0'.*Divide"),
        (("cam0", "kp0", "likelihood"), -0.5, r"a probability in \[0, 1\]"),
    ]
    for column, value, match in cases:
        bad = frame.copy()
        bad.loc[4, column] = value
        before = bad.copy()
        with pytest.raises(ValueError, match=match):
            DLTTriangulator(cams).fit_transform(bad)
        pd.testing.assert_frame_equal(bad, before)  # nothing the user passed is modified
    # SLEAP's point scores may exceed 1 (they are no probabilities): files that say so pass.
    scores = frame.copy()
    scores.loc[4, ("cam0", "kp0", "likelihood")] = 1.2
    scores.attrs["source"] = {c: "sleap" for c in names}
    assert np.isfinite(DLTTriangulator(cams).fit_transform(scores)).all()
    # A text cell is no missing point.
    text = frame.astype(object)
    text.loc[7, ("cam1", "kp2", "y")] = "n/a"
    with pytest.raises(ValueError, match=r"'n/a' at row 7, which is not a number"):
        DLTTriangulator(cams).fit_transform(text)
    # A confidence under another coord name would silently weigh every view 1.
    renamed = frame.rename(columns={"likelihood": "prob"}, level=2)
    with pytest.raises(ValueError, match=r"coord\(s\) \['prob'\].*rename"):
        DLTTriangulator(cams).fit(renamed)


def test_dlt_triangulator_clone_pickle_pipeline(synthetic):
    cams, points, det = synthetic
    tri = DLTTriangulator(cams, refine=True, loss="huber")
    assert clone(tri).get_params()["loss"] == "huber"
    flat = det.reshape(det.shape[0], -1)
    fitted = tri.fit(flat)
    again = pickle.loads(pickle.dumps(fitted))
    assert_allclose(again.transform(flat), fitted.transform(flat))
    # Sample order, subsets and a second fit change nothing.
    order = np.random.default_rng(1).permutation(flat.shape[0])
    assert_allclose(fitted.transform(flat[order]), fitted.transform(flat)[order])
    assert_allclose(fitted.transform(flat[:7]), fitted.transform(flat)[:7])
    assert_allclose(clone(tri).fit(flat).fit(flat).transform(flat), fitted.transform(flat))
    pipe = make_pipeline(DLTTriangulator(cams), FunctionTransformer(lambda p: p - p.mean(0)))
    assert pipe.fit_transform(flat).shape == (flat.shape[0], points.shape[1] * 3)


def test_blocks_and_skew_give_the_same_report(rng, monkeypatch):
    """Many small blocks (the last one partial) give what one block gives, and the report's
    reprojection error is the mean over the used views of |Camera.project(X) - detection|."""
    import sklift.triangulation.dlt._pipeline as dlt

    cams = [c.replace(K=np.array(c.K) + [[0, 3.0, 0], [0, 0, 0], [0, 0, 0]]) for c in ring_rig()]
    points = rng.uniform(-40, 40, size=(37, 5, 3))
    det = project_all(cams, points)
    det[..., :2] += rng.normal(scale=1.0, size=det[..., :2].shape)
    det[3, 1, 2, :2] = np.nan  # a missing view
    det[4, :, 0, 2] = 0.1  # a point below the threshold in every camera
    det[5, 2:, 1, 2] = 0.2  # seen by two cameras only
    det[..., 2] = np.where(rng.random(det.shape[:-1]) < 0.1, 0.3, det[..., 2])
    before = det.copy()
    whole = triangulate_dlt(det, cams)
    monkeypatch.setattr(dlt, "_BLOCK_VIEWS", 7 * 5 * 5)  # blocks of 7 frames: 6 of them
    blocks = triangulate_dlt(det, cams)
    assert_allclose(blocks.points, whole.points)
    assert_allclose(blocks.reprojection_error, whole.reprojection_error)
    np.testing.assert_array_equal(blocks.n_cameras, whole.n_cameras)
    np.testing.assert_array_equal(det, before)  # read, never written
    used = np.isfinite(det[..., :2]).all(axis=-1) & (det[..., 2] >= 0.5)
    proj = np.stack([c.project(whole.points) for c in cams], axis=1)
    dist = np.linalg.norm(proj - det[..., :2], axis=-1)
    with np.errstate(invalid="ignore"):
        expected = np.where(used, dist, 0.0).sum(axis=1) / used.sum(axis=1)
    expected[used.sum(axis=1) < 2] = np.nan
    assert_allclose(whole.reprojection_error, expected, rtol=1e-9)
    np.testing.assert_array_equal(whole.n_cameras, used.sum(axis=1))
    assert np.isnan(whole.points[4, 0]).all() and np.isfinite(whole.points[5, 1]).all()


def test_warnings_point_at_the_callers_line(synthetic):
    """A warning names the user's line, not a line inside sklift or scikit-learn."""
    cams, _, det = synthetic
    det = det.copy()
    det[:, 2, :, 2] = 0.0
    tri = DLTTriangulator(cams).set_output(transform="pandas").fit(det)
    a = look_at("a", [400, 0, 100])
    b = look_at("b", [400, 0, 100], target=[0, 20, 0])
    for call in (
        lambda: triangulate_dlt(det, cams),
        lambda: tri.transform(det.reshape(len(det), -1)),
        lambda: triangulate_dlt(det[:, :3], [a, b, cams[2]]),
    ):
        with pytest.warns(UserWarning) as record:
            call()
        assert {Path(r.filename).name for r in record} == {Path(__file__).name}


def test_triangulate_dlt_points_do_not_depend_on_their_block(rng, monkeypatch):
    """Points that need the robust stage are finished with other blocks' (or in their own
    block when many do): the same points either way."""
    import sklift.triangulation.dlt._pipeline as dlt

    cams = ring_rig()
    points = rng.uniform(-40, 40, size=(300, 6, 3))
    det, bad = with_outliers(project_all(cams, points), np.random.default_rng(2), fraction=0.01)
    whole = triangulate_dlt(det, cams)
    monkeypatch.setattr(dlt, "_BLOCK_VIEWS", 7 * 5 * 6)  # blocks of 7 frames, 42 points
    blocks = triangulate_dlt(det, cams)
    assert_allclose(blocks.points, whole.points, atol=1e-9)
    assert_allclose(blocks.reprojection_error, whole.reprojection_error, atol=1e-9)
    for key in ("views_used", "views_rejected", "n_cameras"):
        assert_array_equal(blocks[key], whole[key])
    assert whole.views_rejected[bad].mean() > 0.9
    assert mean_error(whole.points, points) < 0.5


def test_zero_frames_is_a_clear_error(synthetic):
    cams, _, det = synthetic
    with pytest.raises(ValueError, match="0 frames"):
        triangulate_dlt(det[:0], cams)
    with pytest.raises(ValueError, match="0 frames"):
        DLTTriangulator(cams).fit(det).transform(det[:0])


def test_rejection_skips_only_candidates_that_cannot_win(rng, monkeypatch):
    """Candidates held beside a Huber candidate get no iterations, and the answer is the same.

    The reference iterates every candidate that is not a Huber point after its first step, as
    the rejection did before it skipped those of points that have a Huber candidate.
    """
    from dataclasses import replace

    import sklift.triangulation.dlt._robust as robust

    cams = ring_rig(6)
    points = rng.uniform(-40, 40, size=(150, 6, 3))
    det, bad = with_outliers(project_all(cams, points), rng, fraction=0.1)
    assert (bad.sum(axis=1) >= 2).any()  # points without a Huber candidate in the first round
    skipped = []
    finish_held = robust._finish_held

    def counting(fit, views, candidates, refits, steps):
        held = refits[3].copy()
        finish_held(fit, views, candidates, refits, steps)
        skipped.append(np.count_nonzero(held & np.isinf(refits[1])))

    monkeypatch.setattr(robust, "_finish_held", counting)
    fast = triangulate_dlt(det, cams)
    assert sum(skipped) > 0

    def iterate_all(fit, views, candidates, refits, steps):
        rows, _, cams_out = candidates
        go = np.flatnonzero(refits[3])
        robust._refine(
            fit,
            refits[0],
            views,
            rows[go],
            replace(steps, linear_first=False, split=False),
            drop=cams_out[go],
            out=go,
            result=refits[:3],
            start=go,
        )

    monkeypatch.setattr(robust, "_finish_held", iterate_all)
    full = triangulate_dlt(det, cams)
    assert_array_equal(fast.views_rejected, full.views_rejected)
    assert_allclose(fast.points, full.points, rtol=0, atol=1e-9)
    assert fast.views_rejected[bad].mean() > 0.95
