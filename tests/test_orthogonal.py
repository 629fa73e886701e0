import pickle
import warnings

import numpy as np
import pandas as pd
import pytest
import sklearn
from numpy.testing import assert_allclose, assert_array_equal
from sklearn.base import clone
from sklearn.pipeline import Pipeline
from sklearn.utils.estimator_checks import parametrize_with_checks

from sklift.cameras import HeightCalibrator, fit_floor_homography
from sklift.datasets import (
    coverage_report,
    load_mouse3d,
    simulate_calibration_session,
    simulate_session,
)
from sklift.triangulation import OrthogonalTriangulator, triangulate_orthogonal
from sklift.triangulation._common import EXPECTED_FAILED_CHECKS
from sklift.utils import to_flat


@pytest.fixture(scope="module")
def calib():
    return simulate_calibration_session(random_state=0)


@pytest.fixture(scope="module")
def session():
    return simulate_session(n_frames=1000, random_state=0)


@pytest.fixture(scope="module")
def results(calib, session):
    """Triangulation without and with the parallax correction."""
    out = {}
    for parallax in (False, True):
        tri = OrthogonalTriangulator.from_calibration(
            calib,
            parallax_correction=parallax,
            bottom_camera=calib.rig["bottom"] if parallax else None,
        )
        out[parallax] = tri.fit(session.detections).triangulate(session.detections)
    return out


def _errors(result, session):
    return np.linalg.norm(result.poses - session.poses, axis=-1)


def _likelihoods(session):
    lik = session.detections.xs("likelihood", axis=1, level=2).to_numpy()
    return lik.reshape(len(lik), len(session.camera_names), len(session.keypoints))


# ----------------------------------------------------------------------------------------------
# Accuracy on the simulator
# ----------------------------------------------------------------------------------------------

# Budgets in mm on measured points (x, y from a reliable bottom view, z from a reliable side
# view), 1 px detection noise, default motion, 1000 frames, seed 0.  Measured: without the
# correction median 1.34, p95 5.4; with it median 0.71, p95 1.8 (the parallax, r z / 600 mm,
# dominates the error of points high up and far from the bottom camera's axis).
_BUDGET = {False: (2.0, 7.0), True: (1.0, 3.0)}


@pytest.mark.parametrize("parallax", [False, True])
def test_orthogonal_measured_points_within_budget(results, session, parallax):
    result = results[parallax]
    err = _errors(result, session)[result.measured]
    median, p95 = _BUDGET[parallax]
    assert np.median(err) < median
    assert np.percentile(err, 95) < p95
    # z alone: a side camera's 1 px is about 0.4 mm.
    ez = np.abs(result.poses[..., 2] - session.poses[..., 2])[result.measured]
    assert np.median(ez) < 0.3
    assert np.percentile(ez, 95) < 1.0


def test_orthogonal_parallax_correction_helps(results, session):
    rear = (session.behaviour == "rear")[:, None]
    stats = {}
    for parallax, result in results.items():
        err = _errors(result, session)
        m = result.measured
        stats[parallax] = (
            np.median(err[m]),
            np.percentile(err[m], 95),
            np.percentile(err[m & rear], 95),
        )
    off, on = stats[False], stats[True]
    assert on[0] < 0.8 * off[0]
    assert on[1] < 0.5 * off[1]
    assert on[2] < 0.4 * off[2]  # rearing: the head is high up
    assert results[True].n_parallax_iterations <= 6


def test_orthogonal_noise_free_error_is_the_model_error():
    # No detection noise, no outliers, noise-free calibration: what remains on points that the
    # bottom camera sees (occluded guesses can pass 0.6) is the floor map and the polynomial.
    calib = simulate_calibration_session(noise_px=0.0, random_state=0)
    session = simulate_session(n_frames=300, noise_px=0.0, outlier_fraction=0.0, random_state=0)
    visible = session.visible[:, 0]
    for bottom_camera, budget in ((calib.rig["bottom"], 0.15), (calib.rig["bottom"].center, 0.4)):
        # A Camera also undistorts the floor marks; a centre alone leaves the homography's
        # distortion error (0.2 mm).
        tri = OrthogonalTriangulator.from_calibration(
            calib, parallax_correction=True, bottom_camera=bottom_camera
        )
        result = tri.fit(session.detections).triangulate(session.detections)
        err = _errors(result, session)[result.measured & visible]
        assert err.max() < budget
    assert np.median(err) < 0.3


def test_orthogonal_filled_points_error_is_larger_but_bounded(results, session):
    for result in results.values():
        err = _errors(result, session)
        filled, measured = err[result.filled], err[result.measured]
        assert filled.size > 100
        assert np.median(filled) > 2 * np.median(measured)
        assert np.median(filled) < 6.0
        assert np.percentile(filled, 95) < 25.0
        assert np.isfinite(result.poses).all()


# ----------------------------------------------------------------------------------------------
# Coverage
# ----------------------------------------------------------------------------------------------


def test_orthogonal_coverage_matches_simulator_truth(results, session):
    result = results[False]
    lik = _likelihoods(session)
    assert_array_equal(result.xy_measured, lik[:, 0] > 0.6)
    assert_array_equal(result.z_measured, (lik[:, 1:] > 0.95).any(axis=1))
    assert_array_equal(result.n_side_cameras, (lik[:, 1:] > 0.95).sum(axis=1))
    cov = result.coverage
    truth = coverage_report(session)
    assert_allclose(cov["z_measured"].iloc[:-1], truth["any_side"].iloc[:-1])
    for cam in ("side1", "side2", "side3", "side4"):
        assert_allclose(cov[f"z_from_{cam}"].iloc[:-1], truth[cam].iloc[:-1])
    assert_allclose(cov[["measured", "filled", "missing"]].sum(axis=1), 1.0)
    # Measured points are the ones the simulator shows: visible in the bottom camera and in a
    # side camera used for z.
    assert session.visible[:, 0][result.measured].mean() > 0.98
    assert cov.index.tolist() == [*session.keypoints, "(all)"]


def test_orthogonal_silent_side_camera_warns_and_coverage_says_so(calib, session):
    det = session.detections.copy()
    det[("side2", "nose", "likelihood")] = 0.0
    for kp in session.keypoints:
        det[("side2", kp, "likelihood")] = 0.1
    tri = OrthogonalTriangulator.from_calibration(calib)
    with pytest.warns(UserWarning, match=r"Side camera\(s\) \['side2'\]"):
        tri.fit(det)
    cov = tri.triangulate(det).coverage
    assert (cov["z_from_side2"] == 0).all()
    assert (cov["z_from_side1"] > 0).all()


def test_orthogonal_fill_none_leaves_nan(calib, session):
    tri = OrthogonalTriangulator.from_calibration(calib, fill=None).fit(session.detections)
    result = tri.triangulate(session.detections)
    finite = np.isfinite(result.poses).all(axis=-1)
    assert_array_equal(finite, result.measured)
    assert not result.filled.any()
    assert_allclose(result.coverage["missing"], 1 - result.coverage["measured"])


# ----------------------------------------------------------------------------------------------
# Time and sequences
# ----------------------------------------------------------------------------------------------


def test_orthogonal_fill_respects_groups(calib, session):
    tri = OrthogonalTriangulator.from_calibration(calib).fit(session.detections)
    X = session.detections
    cut = 437
    groups = np.repeat([3, 8], [cut, len(X) - cut])
    whole = tri.transform(X, groups=groups)
    parts = np.vstack([tri.transform(X.iloc[:cut]), tri.transform(X.iloc[cut:])])
    assert_allclose(whole, parts)
    assert not np.allclose(tri.transform(X), whole, equal_nan=True)


def test_orthogonal_groups_routed_in_pipeline(calib, session):
    X = session.detections
    groups = np.repeat([0, 1], [500, 500])
    tri = OrthogonalTriangulator.from_calibration(calib).fit(X)
    expected = tri.transform(X, groups=groups)
    with sklearn.config_context(enable_metadata_routing=True):
        pipe = Pipeline([("tri", clone(tri))]).fit(X)
        assert_allclose(pipe.transform(X, groups=groups), expected)
    with pytest.raises(ValueError, match="one sequence id per row"):
        tri.transform(X, groups=groups[:10])


# ----------------------------------------------------------------------------------------------
# The estimator contract
# ----------------------------------------------------------------------------------------------


def test_orthogonal_input_layouts_agree(calib, session):
    tri = OrthogonalTriangulator.from_calibration(calib, keypoints=session.keypoints)
    X = session.detections
    values = X.to_numpy().reshape(len(X), 5, 8, 3)
    a = tri.fit(X).transform(X)
    b = clone(tri).fit(values).transform(values)
    c = clone(tri).fit(X.to_numpy()).transform(X.to_numpy())
    assert_allclose(a, b)
    assert_allclose(a, c)
    frozen = X.to_numpy(copy=True)
    frozen.setflags(write=False)  # read-only input, as a memmap
    fitted = clone(tri).fit(frozen)
    assert fitted.n_features_in_ == 120
    assert_allclose(fitted.transform(frozen), a)
    # Cameras found by name in a DataFrame, in any column order, extra cameras ignored.
    shuffled = X[["side3", "bottom", "side1", "side4", "side2"]].copy()
    shuffled = pd.concat([shuffled, X[["side1"]].rename(columns={"side1": "top"}, level=0)], axis=1)
    assert_allclose(clone(tri).fit(shuffled).transform(shuffled), a)
    # An array in another camera order, named by cameras=...
    order = [2, 0, 1, 4, 3]
    names = [session.camera_names[i] for i in order]
    d = clone(tri).set_params(cameras=names).fit(values[:, order]).transform(values[:, order])
    assert_allclose(d, a)


def test_orthogonal_transform_feature_names_and_set_output(calib, session):
    tri = OrthogonalTriangulator.from_calibration(calib).fit(session.detections)
    names = tri.get_feature_names_out()
    assert names.tolist()[:4] == ["nose_x", "nose_y", "nose_z", "ear_left_x"]
    out = tri.transform(session.detections)
    assert out.shape == (1000, 24)
    assert_allclose(out, to_flat(tri.triangulate(session.detections).poses))
    tri.set_output(transform="pandas")
    frame = tri.transform(session.detections)
    assert frame.columns.tolist() == names.tolist()
    assert_allclose(frame.to_numpy(), out)


def test_orthogonal_transform_does_not_change_state(calib, session):
    tri = OrthogonalTriangulator.from_calibration(calib).fit(session.detections)
    before = pickle.dumps(tri)
    X = session.detections.copy()
    tri.triangulate(X)
    tri.transform(X, groups=np.zeros(len(X)))
    assert pickle.dumps(tri) == before
    pd.testing.assert_frame_equal(X, session.detections)


def test_orthogonal_clone_and_pickle_keep_calibration(calib, session):
    tri = OrthogonalTriangulator.from_calibration(
        calib, parallax_correction=True, bottom_camera=calib.rig["bottom"]
    )
    X = session.detections.iloc[:200]
    expected = tri.fit(X).transform(X)
    assert_allclose(clone(tri).fit(X).transform(X), expected)
    assert_allclose(pickle.loads(pickle.dumps(tri)).transform(X), expected)
    assert_allclose(tri.fit(X).transform(X), expected)  # fit is idempotent


def test_orthogonal_function_twin_and_from_calibration_arguments(calib, session):
    floor = fit_floor_homography(calib.floor_pixels, calib.floor_points)
    tri = OrthogonalTriangulator.from_calibration(
        calib.detections, calib.heights, calib.floor_points, calib.floor_pixels
    )
    assert tri.floor_map == floor
    X = session.detections.iloc[:300]
    result = triangulate_orthogonal(X, floor, tri.height_calibrators)
    assert_allclose(result.poses, tri.fit(X).triangulate(X).poses)
    with pytest.raises(ValueError, match="needs heights, floor_points"):
        OrthogonalTriangulator.from_calibration(calib.detections)


def test_orthogonal_fit_errors(calib, session):
    tri = OrthogonalTriangulator.from_calibration(calib)
    X = session.detections
    with pytest.raises(ValueError, match=r"Camera\(s\) \['side4'\] of the calibration"):
        clone(tri).fit(X.drop(columns="side4", level=0))
    empty = X.copy()
    empty.loc[:, ("bottom", slice(None), ["x", "y"])] = np.nan
    with pytest.raises(ValueError, match="bottom camera 'bottom' has no detection"):
        clone(tri).fit(empty)
    with pytest.raises(ValueError, match="needs bottom_camera"):
        clone(tri).set_params(parallax_correction=True).fit(X)
    with pytest.raises(ValueError, match="below the floor"):
        clone(tri).set_params(parallax_correction=True, bottom_camera=[0, 0, 600]).fit(X)
    cals = dict(tri.height_calibrators)
    cals["side1"] = HeightCalibrator()
    with pytest.raises(ValueError, match=r"height_calibrators\['side1'\] is not fitted"):
        clone(tri).set_params(height_calibrators=cals).fit(X)
    with pytest.raises(ValueError, match="cannot also be a side camera"):
        clone(tri).set_params(bottom="side1").fit(X)
    with pytest.raises(ValueError, match="non-empty dict"):
        clone(tri).set_params(height_calibrators={}).fit(X)
    with pytest.raises(ValueError, match="multiple of 15"):
        clone(tri).fit(X.to_numpy()[:, :-3])
    fitted = clone(tri).fit(X)
    few = X.loc[:, (slice(None), ["nose", "tailbase"])]
    with pytest.raises(ValueError, match=r"keypoint\(s\) \['ear_left'.* not seen in fit"):
        clone(tri).fit(few).transform(X)
    selected = clone(tri).set_params(keypoints=["tailbase", "nose"]).fit(X)
    assert selected.get_feature_names_out().tolist()[:2] == ["tailbase_x", "tailbase_y"]
    assert_allclose(selected.transform(X)[:, 3:], clone(tri).fit(few).transform(few)[:, :3])
    with pytest.raises(ValueError, match="features"):
        fitted.transform(X.to_numpy()[:, :60])


@parametrize_with_checks(
    [OrthogonalTriangulator._test_instance()],
    expected_failed_checks=lambda est: EXPECTED_FAILED_CHECKS.get(type(est).__name__, {}),
)
def test_orthogonal_sklearn_compatible(estimator, check):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        check(estimator)


# ----------------------------------------------------------------------------------------------
# The real mouse
# ----------------------------------------------------------------------------------------------


def test_orthogonal_on_real_mouse_poses(calib):
    # Origin: github.com/talmolab/stac-mjx, tests/data/test_mouse_mocap_3600_frames.h5
    # (BSD-3-Clause), bundled as sklift.datasets.load_mouse3d.  The first 600 frames, 34
    # keypoints, filmed by the simulated rig.
    mouse = load_mouse3d()
    session = simulate_session(mouse.poses[:600], keypoints=mouse.keypoints, random_state=0)
    errors = {}
    for parallax in (False, True):
        tri = OrthogonalTriangulator.from_calibration(
            calib,
            parallax_correction=parallax,
            bottom_camera=calib.rig["bottom"] if parallax else None,
        )
        result = tri.fit(session.detections).triangulate(session.detections)
        err = _errors(result, session)
        errors[parallax] = err[result.measured]
        assert np.isfinite(result.poses).all()
    assert np.median(errors[True]) < 1.0
    assert np.percentile(errors[True], 95) < 4.0
    assert np.percentile(errors[True], 95) < 0.7 * np.percentile(errors[False], 95)


def test_orthogonal_outlier_threshold_leaves_out_disagreeing_side_views(calib):
    """A confident side outlier (40 px off, likelihood kept) moves z by many mm when averaged;
    outlier_threshold leaves it out when three or more side views see the point (z comes back)
    and leaves out both of two disagreeing views (z is then filled), and nothing on clean data."""
    session = simulate_session(n_frames=300, noise_px=0.0, outlier_fraction=0.0, random_state=2)
    clean = OrthogonalTriangulator.from_calibration(calib, outlier_threshold=5.0)
    base = clean.fit(session.detections).triangulate(session.detections)
    assert not base.n_side_rejected.any()
    assert base.coverage.loc["(all)", "side_rejected"] == 0
    side = clean.side_cameras_
    lik = _likelihoods(session)[:, 1:]  # the side cameras, in the rig's order
    assert list(session.camera_names[1:]) == side
    det = session.detections.copy()
    rng = np.random.default_rng(0)
    hit = {}
    for n_views in (2, 3):
        frames, kps = np.nonzero(base.measured & (base.n_side_cameras == n_views))
        pick = rng.choice(len(frames), size=20, replace=False)
        for f, k in zip(frames[pick], kps[pick], strict=True):
            if (f, k) in hit:
                continue
            s = int(np.flatnonzero(lik[f, :, k] > 0.95)[0])
            col = det.columns.get_loc((side[s], session.keypoints[k], "y"))
            det.iloc[f, col] += 40.0
            hit[(f, k)] = n_views
    f3 = np.array([f for (f, k), n in hit.items() if n == 3])
    k3 = np.array([k for (f, k), n in hit.items() if n == 3])
    f2 = np.array([f for (f, k), n in hit.items() if n == 2])
    k2 = np.array([k for (f, k), n in hit.items() if n == 2])
    paper = OrthogonalTriangulator.from_calibration(calib).fit(det).triangulate(det)
    robust = clean.fit(det).triangulate(det)
    assert not paper.n_side_rejected.any()
    dz_paper = np.abs(paper.poses[f3, k3, 2] - session.poses[f3, k3, 2])
    dz_robust = np.abs(robust.poses[f3, k3, 2] - session.poses[f3, k3, 2])
    assert np.median(dz_paper) > 3.0
    assert dz_robust.max() < 1.0
    assert_array_equal(robust.n_side_rejected[f3, k3], 1)
    assert_array_equal(robust.n_side_rejected[f2, k2], 2)
    assert not robust.z_measured[f2, k2].any() and np.isfinite(robust.poses[f2, k2]).all()
    assert robust.n_side_rejected.sum() == len(f3) + 2 * len(f2)
    assert robust.coverage.loc["(all)", "side_rejected"] > 0
    twin = triangulate_orthogonal(
        det, clean.floor_map, clean.height_calibrators, outlier_threshold=5.0
    )
    assert_allclose(twin.poses, robust.poses)
    with pytest.raises(ValueError, match="outlier_threshold"):
        OrthogonalTriangulator.from_calibration(calib, outlier_threshold=-1.0).fit(det)
