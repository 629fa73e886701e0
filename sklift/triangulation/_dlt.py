"""Likelihood-weighted DLT triangulation with optional robust reprojection refinement."""

from __future__ import annotations

import numbers
import os
import warnings
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pandas as pd
from joblib import effective_n_jobs
from sklearn.base import BaseEstimator, TransformerMixin, _fit_context
from sklearn.utils import Bunch
from sklearn.utils._param_validation import Interval, StrOptions
from sklearn.utils.validation import _check_feature_names_in, check_is_fitted, validate_data
from threadpoolctl import threadpool_limits

from sklift.triangulation._common import check_cameras, flat_to_multiview, resolve_keypoints
from sklift.utils._validation import check_multiview, make_feature_names, to_flat

__all__ = ["DLTTriangulator", "triangulate_dlt"]

_LOSSES = ("linear", "soft_l1", "huber", "cauchy")
_SOLVERS = ("linear", "eigh", "svd")
_CHUNK = 1 << 14  # points per block: small temporaries (a few MB), and work to share
_DEGENERATE_TOL = 1e-10


# --------------------------------------------------------------------------------------------
# Geometry on flat point sets: xn (n_points, n_cameras, 2), w (n_points, n_cameras).
# --------------------------------------------------------------------------------------------


def _world_normalization(cameras):
    """Centre and scale of a world frame in which the cameras sit at unit distance."""
    centers = np.stack([c.center for c in cameras])
    c0 = centers.mean(axis=0)
    s = np.sqrt(np.mean(np.sum((centers - c0) ** 2, axis=1)))
    return c0, s


def _normalized_projections(cameras, c0, s):
    """``[R | (R c0 + t) / s]`` per camera: projection of normalized world points ``(X - c0) / s``."""
    return np.stack([np.hstack([c.R, ((c.R @ c0 + c.t) / s)[:, None]]) for c in cameras])


def _normal_basis(P, full):
    """Basis that turns per-view coefficients into the DLT normal matrices by one product.

    Camera ``c`` adds the rows ``a = x P2 - P0`` and ``b = y P2 - P1`` (``Pi`` its rows), so
    ``a a^T + b b^T = (P0 P0^T + P1 P1^T) - x (P0 P2^T + P2 P0^T) - y (P1 P2^T + P2 P1^T)
    + (x^2 + y^2) P2 P2^T``: with the coefficients ``w * [1, x, y, x^2 + y^2]`` of every camera
    in one row, ``coef @ basis`` gives every point's normal matrix ``sum_c w_c A_c^T A_c`` with
    a single matrix product. ``full=False`` keeps the 9 entries the inhomogeneous solve needs.
    """
    blocks = []
    for Pc in P:
        p0, p1, p2 = Pc
        blocks.append(
            [
                np.outer(p0, p0) + np.outer(p1, p1),
                -(np.outer(p0, p2) + np.outer(p2, p0)),
                -(np.outer(p1, p2) + np.outer(p2, p1)),
                np.outer(p2, p2),
            ]
        )
    # Rows ordered term-major (all cameras' constant terms, then all x terms, ...).
    basis = np.stack([blocks[c][k] for k in range(4) for c in range(len(P))]).reshape(-1, 16)
    if full:
        return basis
    # H = M[:3, :3] upper triangle (00, 01, 02, 11, 12, 22) and g = M[:3, 3].
    return basis[:, [0, 1, 2, 5, 6, 10, 3, 7, 11]]


def _normal_entries(x, y, w, basis):
    """Normal-matrix entries of every point, ``(m, n_points)``, from camera-major views.

    ``x, y, w`` have shape ``(n_cameras, n_points)``; the result's rows are the entries kept in
    ``basis`` (9 or 16), each a contiguous row over the points.
    """
    n_cams, n = w.shape
    coef = np.empty((4 * n_cams, n))
    coef[:n_cams] = w
    np.multiply(w, x, out=coef[n_cams : 2 * n_cams])
    np.multiply(w, y, out=coef[2 * n_cams : 3 * n_cams])
    np.multiply(coef[n_cams : 2 * n_cams], x, out=coef[3 * n_cams :])
    coef[3 * n_cams :] += coef[2 * n_cams : 3 * n_cams] * y
    return basis.T @ coef


def _solve_sym3(entries):
    """Solve ``H x = -g`` for symmetric 3x3 ``H``, in closed form for every row at once.

    ``entries`` (9, n) holds the rows ``H00, H01, H02, H11, H12, H22, g0, g1, g2``; returns the
    solutions (3, n) and a mask of (numerically) singular ``H``.
    """
    a, b, c, d, e, f, g0, g1, g2 = entries
    # Cofactors of [[a, b, c], [b, d, e], [c, e, f]].
    caa = d * f - e * e
    cab = c * e - b * f
    cac = b * e - c * d
    cbb = a * f - c * c
    cbc = b * c - a * e
    ccc = a * d - b * b
    det = a * caa + b * cab + c * cac
    trace = a + d + f
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        singular = ~(det > _DEGENERATE_TOL * (trace / 3) ** 3)
        x = -(caa * g0 + cab * g1 + cac * g2) / det
        y = -(cab * g0 + cbb * g1 + cbc * g2) / det
        z = -(cac * g0 + cbc * g1 + ccc * g2) / det
    return np.stack([x, y, z]), singular


def _solve_homogeneous(M, solver):
    """Minimise ``|A v|`` over unit ``v``: the classic DLT by eigh of ``A^T A`` or SVD."""
    if solver == "eigh":
        vals, vecs = np.linalg.eigh(M)
        v = vecs[:, :, 0]
        # A null space of dimension two (shared centre, parallel rays) leaves no unique point.
        degenerate = ~(vals[:, 1] > _DEGENERATE_TOL * vals[:, 3])
    else:
        # SVD of the 4x4 normal matrix has the singular vectors of A with squared values.
        _, sv, vt = np.linalg.svd(M)
        v = vt[:, 3, :]
        degenerate = ~(sv[:, 2] > _DEGENERATE_TOL * sv[:, 0])
    with np.errstate(divide="ignore", invalid="ignore"):
        X = v[:, :3] / v[:, 3:4]
    degenerate |= ~(np.abs(v[:, 3]) > 1e-12)
    return X, degenerate


def _depths(Xn, P):
    """Depth (n_cameras, n_points) of normalized points ``Xn`` (3, n_points) in each camera."""
    return P[:, 2, :3] @ Xn + P[:, 2, 3:4]


def _dlt_block(x, y, w, P, basis, focal, solver):
    """Triangulate one block of points in the normalized world frame.

    ``x, y, w`` (n_cameras, n) are the normalized image coordinates and weights (zero for
    unused views, whose ``x, y`` must be finite); returns points (n, 3) and a degenerate mask.
    """
    # Scale each camera's rows by its focal length so residuals are in px (times depth).
    wf = w * (focal**2)[:, None]
    if solver == "linear":
        Xn, degenerate = _solve_sym3(_normal_entries(x, y, wf, basis))
        # One reweighting by 1 / depth^2 turns the algebraic residuals into px (Hartley & Sturm's
        # iterative linear method): far cameras no longer dominate.
        depth = _depths(np.where(degenerate, 0.0, Xn), P)
        ok = np.all((depth > 0) | (w == 0), axis=0) & ~degenerate
        wd = np.where(ok, wf / np.where(depth > 0, depth, 1.0) ** 2, wf)
        Xn2, degenerate2 = _solve_sym3(_normal_entries(x, y, wd, basis))
        Xn = np.where(ok, Xn2, Xn).T
        degenerate = degenerate | (ok & degenerate2)
    else:
        M = _normal_entries(x, y, wf, basis).T.reshape(-1, 4, 4)
        # Scale the matrix so that the eigenvalue tolerance is relative.
        scale = np.trace(M, axis1=1, axis2=2)
        M = M / np.where(scale > 0, scale, 1.0)[:, None, None]
        Xn, degenerate = _solve_homogeneous(M, solver)
    return Xn, degenerate


# --------------------------------------------------------------------------------------------
# Reprojection with its Jacobian, and the robust Levenberg-Marquardt refinement.
# --------------------------------------------------------------------------------------------


def _project(cam, X, jacobian=False):
    """Pixels of world points ``X`` (n, 3), and their Jacobian (n, 2, 3) if asked, with distortion.

    Written out element by element (no BLAS call on 3-wide arrays): the same numbers as
    :meth:`Camera.project`, and steady speed when BLAS threads compete for cores.
    """
    R, t = cam.R, cam.t
    X0, X1, X2 = X[:, 0], X[:, 1], X[:, 2]
    xc = R[0, 0] * X0 + R[0, 1] * X1 + R[0, 2] * X2 + t[0]
    yc = R[1, 0] * X0 + R[1, 1] * X1 + R[1, 2] * X2 + t[1]
    z = R[2, 0] * X0 + R[2, 1] * X1 + R[2, 2] * X2 + t[2]
    with np.errstate(divide="ignore", invalid="ignore"):
        iz = 1.0 / z
    x, y = xc * iz, yc * iz
    k1, k2, p1, p2, k3 = cam.dist
    K = cam.K
    fx, s, fy = K[0, 0], K[0, 1], K[1, 1]
    xy = x * y
    r2 = x * x + y * y
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2 * p1 * xy + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * xy
    uv = np.empty((X.shape[0], 2))
    uv[:, 0] = fx * xd + s * yd + K[0, 2]
    uv[:, 1] = fy * yd + K[1, 2]
    if not jacobian:
        return uv, z
    # d(xd, yd) / d(x, y), then d(u, v) / d(x, y) = [[fx, s], [0, fy]] @ that.
    dradial = k1 + r2 * (2 * k2 + 3 * k3 * r2)
    dxx = radial + 2 * x * x * dradial + 2 * p1 * y + 6 * p2 * x
    dxy = 2 * xy * dradial + 2 * p1 * x + 2 * p2 * y
    dyy = radial + 2 * y * y * dradial + 6 * p1 * y + 2 * p2 * x
    j00 = (fx * dxx + s * dxy) * iz
    j01 = (fx * dxy + s * dyy) * iz
    j10 = fy * dxy * iz
    j11 = fy * dyy * iz
    # d(x, y) / d(xc) = [[1/z, 0, -x/z], [0, 1/z, -y/z]] (1/z taken above), d(xc) / dX = R.
    j02 = -(j00 * x + j01 * y)
    j12 = -(j10 * x + j11 * y)
    J = np.empty((X.shape[0], 2, 3))
    for i in range(3):
        J[:, 0, i] = j00 * R[0, i] + j01 * R[1, i] + j02 * R[2, i]
        J[:, 1, i] = j10 * R[0, i] + j11 * R[1, i] + j12 * R[2, i]
    return uv, z, J


def _rho(z, loss):
    """scipy.optimize.least_squares' losses: value and derivative in ``z = (r / f_scale)^2``."""
    if loss == "linear":
        return z, np.ones_like(z)
    if loss == "soft_l1":
        t = np.sqrt(1 + z)
        return 2 * (t - 1), 1 / t
    if loss == "huber":
        small = z <= 1
        sq = np.sqrt(np.where(small, 1.0, z))
        return np.where(small, z, 2 * sq - 1), np.where(small, 1.0, 1 / sq)
    # cauchy
    return np.log1p(z), 1 / (1 + z)


def _cost(X, obs, w, cameras, loss, f_scale):
    """Robust reprojection cost per point; inf where a used camera sees the point from behind."""
    cost = np.zeros(X.shape[0])
    for c, cam in enumerate(cameras):
        used = w[:, c] > 0
        uv, depth = _project(cam, X)
        e2 = np.sum((uv - obs[:, c]) ** 2, axis=1)
        r, _ = _rho(np.where(used, e2, 0.0) / f_scale**2, loss)
        cost += np.where(used, w[:, c] * f_scale**2 * r, 0.0)
        cost[used & ~(depth > 0)] = np.inf
    return cost


def _refine(X, obs, w, cameras, loss, f_scale, max_iter, xtol):
    """Batched Levenberg-Marquardt on the weighted robust reprojection error (px).

    Every point is its own 3-parameter problem; all of them take one step per iteration, and a
    point leaves the active set once its step is below ``xtol`` (mm) or its cost stops falling.
    """
    X = X.copy()
    active = np.flatnonzero(np.isfinite(X).all(axis=1))
    lam = np.full(active.size, 1e-4)
    cost = _cost(X[active], obs[active], w[active], cameras, loss, f_scale)
    n_cams = len(cameras)
    for _ in range(max_iter):
        if active.size == 0:
            break
        Xa, oa, wa = X[active], obs[active], w[active]
        J = np.empty((active.size, n_cams, 2, 3))
        e = np.empty((active.size, n_cams, 2))
        for c, cam in enumerate(cameras):
            uv, _, J[:, c] = _project(cam, Xa, jacobian=True)
            e[:, c] = uv - oa[:, c]
        used = wa > 0
        e[~used] = 0.0
        _, drho = _rho(np.sum(e * e, axis=2) / f_scale**2, loss)
        om = np.where(used, wa * drho, 0.0)
        J[~used] = 0.0
        J = J.reshape(active.size, 2 * n_cams, 3)
        Jw = J * np.repeat(om, 2, axis=1)[:, :, None]
        H = np.matmul(Jw.transpose(0, 2, 1), J)
        g = np.einsum("nki,nk->ni", Jw, e.reshape(active.size, -1))
        diag = H[:, [0, 1, 2], [0, 1, 2]]
        damp = lam[:, None] * np.maximum(diag, 1e-12 * diag.max(axis=1, keepdims=True))
        entries = np.column_stack(
            [
                H[:, 0, 0] + damp[:, 0],
                H[:, 0, 1],
                H[:, 0, 2],
                H[:, 1, 1] + damp[:, 1],
                H[:, 1, 2],
                H[:, 2, 2] + damp[:, 2],
                g,
            ]
        )
        step, singular = _solve_sym3(entries.T)
        step = step.T
        step[singular | ~np.isfinite(step).all(axis=1)] = 0.0
        Xn = Xa + step
        new_cost = _cost(Xn, oa, wa, cameras, loss, f_scale)
        better = new_cost < cost
        X[active[better]] = Xn[better]
        gain = cost - new_cost
        cost = np.where(better, new_cost, cost)
        lam = np.where(better, lam * 0.1, lam * 10.0)
        done = np.linalg.norm(step, axis=1) <= xtol
        done |= better & (gain <= 1e-12 * cost)
        done |= lam > 1e10
        keep = ~done
        active, lam, cost = active[keep], lam[keep], cost[keep]
    return X


def _reprojection_error(X, obs, w, cameras):
    """Mean px distance between the projections and the detections over the used cameras."""
    total = np.zeros(X.shape[0])
    for c, cam in enumerate(cameras):
        used = w[:, c] > 0
        d = np.linalg.norm(_project(cam, X)[0] - obs[:, c], axis=1)
        total += np.where(used, d, 0.0)
    n = np.sum(w > 0, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(n > 0, total / n, np.nan)


# --------------------------------------------------------------------------------------------
# Public function and transformer.
# --------------------------------------------------------------------------------------------


def _check_options(likelihood_threshold, min_cameras, solver, loss, f_scale, max_iter, n_jobs):
    if not isinstance(likelihood_threshold, numbers.Real) or not 0 <= likelihood_threshold <= 1:
        raise ValueError(
            f"likelihood_threshold must be a number in [0, 1], got {likelihood_threshold!r}."
        )
    if isinstance(min_cameras, bool) or not isinstance(min_cameras, numbers.Integral):
        raise ValueError(f"min_cameras must be an integer >= 2, got {min_cameras!r}.")
    if min_cameras < 2:
        raise ValueError(f"min_cameras must be >= 2 (a point needs two rays), got {min_cameras}.")
    if solver not in _SOLVERS:
        raise ValueError(f"solver must be one of {list(_SOLVERS)}, got {solver!r}.")
    if loss not in _LOSSES:
        raise ValueError(f"loss must be one of {list(_LOSSES)}, got {loss!r}.")
    if not isinstance(f_scale, numbers.Real) or not f_scale > 0:
        raise ValueError(f"f_scale must be a positive number (px), got {f_scale!r}.")
    if isinstance(max_iter, bool) or not isinstance(max_iter, numbers.Integral) or max_iter < 1:
        raise ValueError(f"max_iter must be a positive integer, got {max_iter!r}.")
    if n_jobs is not None and (
        isinstance(n_jobs, bool) or not isinstance(n_jobs, numbers.Integral) or n_jobs == 0
    ):
        raise ValueError(f"n_jobs must be None or a non-zero integer, got {n_jobs!r}.")


def _check_camera_names(detection_cameras, names):
    missing = [c for c in names if c not in detection_cameras]
    extra = [c for c in detection_cameras if c not in names]
    if missing or extra:
        raise ValueError(
            f"The detections' cameras {list(detection_cameras)} do not match the calibration's "
            f"{list(names)}: missing from the detections: {missing}; not in the calibration: "
            f"{extra}."
        )


def _detections_array(pixels, names, keypoints=None):
    """Detections as ``(n_frames, n_cameras, n_keypoints, 3)`` in the calibration's camera order."""
    if isinstance(pixels, pd.DataFrame) and isinstance(pixels.columns, pd.MultiIndex):
        cols = pixels.columns.remove_unused_levels()
        if cols.nlevels == 3:
            _check_camera_names(list(dict.fromkeys(cols.get_level_values(0))), names)
        return check_multiview(pixels, cameras=names, keypoints=keypoints, require_likelihood=False)
    return check_multiview(pixels, cameras=names, keypoints=keypoints)


def _weights(values, weights, likelihood_threshold):
    """Per-view weights: the likelihood (or ``weights``), zero below the threshold or for NaN."""
    lik = values[..., 2]
    if weights is not None:
        weights = np.asarray(weights, dtype=float)
        if weights.shape != lik.shape:
            raise ValueError(
                f"weights must have shape (n_frames, n_cameras, n_keypoints) = {lik.shape}, got "
                f"{weights.shape}."
            )
        if np.any(weights < 0):
            raise ValueError("weights must be non-negative.")
        lik = np.where(np.isfinite(weights), weights, 0.0)
    finite = np.isfinite(values[..., :2]).all(axis=-1)
    return np.where(finite & (lik >= likelihood_threshold) & (lik > 0), lik, 0.0)


def _triangulate(
    values,
    w,
    cameras,
    *,
    min_cameras,
    solver,
    refine,
    loss,
    f_scale,
    max_iter,
    report=True,
    n_jobs=None,
):
    """Core on arrays: values (F, C, K, 3) and weights (F, C, K) -> Bunch of (F, K, ...) arrays.

    Points are processed in blocks of ``_CHUNK`` (a loop over blocks, not over points) so that
    the temporaries stay small; ``report=False`` skips the reprojection errors.
    """
    n_frames, n_cams, n_kps, _ = values.shape
    # Camera-major views (C, F * K): each camera's pixels are contiguous, and the points are
    # frame-major so that results reshape back to (F, K).
    obs = values[..., :2].transpose(1, 0, 2, 3).reshape(n_cams, -1, 2)
    w = w.transpose(1, 0, 2).reshape(n_cams, -1)
    n_points = obs.shape[1]
    c0, s = _world_normalization(cameras)
    P = _normalized_projections(cameras, c0, s)
    focal = np.array([np.sqrt(c.K[0, 0] * c.K[1, 1]) for c in cameras])
    basis = _normal_basis(P, full=solver != "linear")

    used = w > 0
    n_used = np.count_nonzero(used, axis=0)
    points = np.full((n_points, 3), np.nan)
    degenerate = np.zeros(n_points, dtype=bool)
    err = np.full(n_points, np.nan)
    todo = np.flatnonzero(n_used >= min_cameras)
    # BLAS on one thread: its only work here is thin products, which more threads do not
    # speed up but which stall when the cores are shared.

    def block(idx):
        ob, wb = obs[:, idx], w[:, idx]
        x = np.empty(wb.shape)
        y = np.empty(wb.shape)
        for c, cam in enumerate(cameras):
            xn = cam.normalize(ob[c])
            x[c], y[c] = xn[:, 0], xn[:, 1]
        unused = wb == 0
        x[unused] = 0.0
        y[unused] = 0.0
        Xn, deg = _dlt_block(x, y, wb, P, basis, focal, solver)
        X = Xn * s + c0
        X[deg] = np.nan
        ob_pts, wb_pts = ob.transpose(1, 0, 2), wb.T
        if refine:
            X = _refine(X, ob_pts, wb_pts, cameras, loss, f_scale, max_iter, 1e-7 * s)
        points[idx] = X
        degenerate[idx] = deg
        if report:
            err[idx] = _reprojection_error(X, ob_pts, wb_pts, cameras)

    # Blocks are independent and numpy releases the GIL inside its loops, so threads share
    # them. BLAS stays on one thread: its only work here is thin products, which more threads
    # do not speed up but which stall when the cores are shared.
    blocks = [todo[i : i + _CHUNK] for i in range(0, todo.size, _CHUNK)]
    n_threads = min(effective_n_jobs(n_jobs), len(blocks))
    with threadpool_limits(limits=1, user_api="blas"):
        if n_threads <= 1:
            for idx in blocks:
                block(idx)
        else:
            with ThreadPoolExecutor(max_workers=n_threads) as pool:
                list(pool.map(block, blocks))
    return Bunch(
        points=points.reshape(n_frames, n_kps, 3),
        reprojection_error=err.reshape(n_frames, n_kps),
        n_cameras=n_used.reshape(n_frames, n_kps),
        degenerate=degenerate.reshape(n_frames, n_kps),
    )


def _no_detection_cameras(w, names):
    empty = [names[c] for c in range(w.shape[1]) if not np.any(w[:, c] > 0)]
    if empty and w.shape[0] * w.shape[2] > 0:
        warnings.warn(
            f"Camera(s) {empty} have no detection at or above the likelihood threshold; they "
            "take no part in the triangulation.",
            UserWarning,
            stacklevel=3,
        )
    return empty


def triangulate_dlt(
    pixels,
    cameras,
    weights=None,
    *,
    likelihood_threshold=0.5,
    min_cameras=2,
    solver="linear",
    refine=False,
    loss="soft_l1",
    f_scale=2.0,
    max_iter=20,
    n_jobs=None,
):
    """Triangulate multi-view detections by likelihood-weighted DLT.

    Every frame and keypoint is solved at once: pixels are undistorted with each camera
    (:meth:`Camera.normalize`), each camera that sees a point reliably adds two linear equations,
    weighted by the likelihood (views below ``likelihood_threshold`` or NaN get weight zero),
    and the stacked systems are solved together without a loop over points.

    Parameters
    ----------
    pixels : DataFrame or array-like of shape (n_frames, n_cameras, n_keypoints, 3)
        Detections ``x, y, likelihood`` in px (a last axis of 2 means likelihood 1). A DataFrame
        has column MultiIndex ``(camera, keypoint, coord)``; its cameras must be the
        calibration's, and are taken in the calibration's order. An array's cameras are in the
        order of ``cameras``.
    cameras : list of Camera, str or path-like, or array-like of shape (n_cameras, 3, 4)
        Calibrated cameras, an anipose calibration TOML, or projection matrices ``K [R | t]``.
    weights : array-like of shape (n_frames, n_cameras, n_keypoints), default=None
        Weights that replace the likelihoods (``likelihood_threshold`` applies to them).
    likelihood_threshold : float in [0, 1], default=0.5
        Views whose likelihood is below this are not used.
    min_cameras : int >= 2, default=2
        Points seen reliably by fewer cameras are NaN.
    solver : {"linear", "eigh", "svd"}, default="linear"
        ``"linear"``: least squares with the homogeneous coordinate fixed to 1, solved in closed
        form, then once more with each camera's rows divided by the point's depth so that the
        residuals are pixels (Hartley & Sturm's iterative linear method; the fastest and most
        accurate). ``"eigh"`` / ``"svd"``: the textbook homogeneous DLT, the smallest
        eigenvector of ``A^T A`` by ``np.linalg.eigh`` or ``np.linalg.svd``.
    refine : bool, default=False
        Refine each point by Levenberg-Marquardt on the weighted reprojection error in px, with
        distortion and the robust ``loss``, all points at once.
    loss : {"linear", "soft_l1", "huber", "cauchy"}, default="soft_l1"
        Robust loss of the refinement, as in :func:`scipy.optimize.least_squares`.
    f_scale : float, default=2.0
        Residual (px) where the robust loss starts to down-weight a view.
    max_iter : int, default=20
        Most Levenberg-Marquardt iterations.
    n_jobs : int, default=None
        Threads that share the blocks of points (numpy releases the GIL); None means 1
        (unless in a :func:`joblib.parallel_config` context), -1 all cores.

    Returns
    -------
    result : Bunch
        ``points`` ndarray of shape (n_frames, n_keypoints, 3), mm, NaN where not triangulated;
        ``reprojection_error`` ndarray of shape (n_frames, n_keypoints), px, the mean distance
        over the used cameras between the reprojected point and the detections;
        ``n_cameras`` ndarray of int of shape (n_frames, n_keypoints), cameras used (a NaN point
        with ``n_cameras < min_cameras`` had too few reliable views);
        ``degenerate`` ndarray of bool of shape (n_frames, n_keypoints), True where the views
        do not fix a point (cameras that share an optical centre); those points are NaN;
        ``cameras`` and ``keypoints``, lists of names; ``cameras_without_detections``, the
        cameras that had no usable view at all (a warning says so too).

    See Also
    --------
    DLTTriangulator : The same as a scikit-learn transformer.

    Examples
    --------
    >>> import numpy as np
    >>> from sklift.cameras import Camera
    >>> from sklift.triangulation import triangulate_dlt
    >>> K = [[800, 0, 320], [0, 800, 240], [0, 0, 1]]
    >>> cams = [Camera("left", K, None, [0, 0.3, 0], [0, 0, 500]),
    ...         Camera("right", K, None, [0, -0.3, 0], [0, 0, 500])]
    >>> X = np.array([[[10.0, 20.0, 30.0]]])                 # 1 frame, 1 keypoint
    >>> pixels = np.stack([c.project(X) for c in cams], axis=1)  # (1, 2, 1, 2)
    >>> result = triangulate_dlt(pixels, cams)
    >>> result.points.round(6)
    array([[[10., 20., 30.]]])
    >>> result.n_cameras
    array([[2]])
    """
    _check_options(likelihood_threshold, min_cameras, solver, loss, f_scale, max_iter, n_jobs)
    cameras = check_cameras(cameras)
    names = [c.name for c in cameras]
    values, _, keypoints = _detections_array(pixels, names)
    w = _weights(values, weights, likelihood_threshold)
    empty = _no_detection_cameras(w, names)
    out = _triangulate(
        values,
        w,
        cameras,
        min_cameras=min_cameras,
        solver=solver,
        refine=refine,
        loss=loss,
        f_scale=f_scale,
        max_iter=max_iter,
        n_jobs=n_jobs,
    )
    out.cameras = names
    out.keypoints = keypoints
    out.cameras_without_detections = empty
    return out


class DLTTriangulator(TransformerMixin, BaseEstimator):
    """Triangulate multi-view detections into 3D poses by likelihood-weighted DLT.

    ``fit`` resolves the calibration and checks the detections against it (camera names,
    keypoints); ``transform`` triangulates every frame and keypoint at once (see
    :func:`triangulate_dlt`). :meth:`triangulate` gives the per-point report
    (reprojection error, cameras used) as well; ``transform`` never changes the fitted state.

    Parameters
    ----------
    cameras : list of Camera, str or path-like, or array-like of shape (n_cameras, 3, 4)
        Calibrated cameras (:class:`sklift.cameras.Camera`), the path of an anipose
        calibration TOML, or projection matrices ``P = K [R | t]`` (named ``cam0, ...``).
    likelihood_threshold : float in [0, 1], default=0.5
        Views with a lower likelihood (or NaN pixels) are not used.
    min_cameras : int >= 2, default=2
        Points seen reliably by fewer cameras are NaN.
    refine : bool, default=False
        Refine each point by robust Levenberg-Marquardt on the reprojection error in px.
    loss : {"linear", "soft_l1", "huber", "cauchy"}, default="soft_l1"
        Robust loss of the refinement.
    f_scale : float, default=2.0
        Residual (px) where the robust loss starts to down-weight a view.
    max_iter : int, default=20
        Most refinement iterations.
    solver : {"linear", "eigh", "svd"}, default="linear"
        Linear solver, see :func:`triangulate_dlt`.
    n_jobs : int, default=None
        Threads that share the blocks of points; None means 1, -1 all cores.
    keypoints : sequence of str, default=None
        Keypoint names for an array ``X`` (default ``kp0, kp1, ...``), or the keypoints to use
        from a DataFrame, in this order (default all, in its order; then a DataFrame given to
        ``transform`` must have no other keypoints).

    Attributes
    ----------
    cameras_ : list of Camera
        The calibration, in the order of the detections' camera axis.
    camera_names_ : list of str
        Their names.
    keypoints_ : list of str
        Keypoint names of the output, in order.
    n_features_in_ : int
        ``n_cameras * n_keypoints * 3``.
    feature_names_in_ : ndarray of str
        Only when ``X`` was a DataFrame with string column names.

    Notes
    -----
    ``X`` may be a DataFrame with column MultiIndex ``(camera, keypoint, coord)`` (from
    :func:`sklift.io.read_dlc`), an array ``(n_frames, n_cameras, n_keypoints, 3)``, or a flat
    array ``(n_frames, n_cameras * n_keypoints * 3)`` whose columns are camera-major, then
    keypoint, then ``x, y, likelihood`` (the DataFrame's column order).  The output is
    ``(n_frames, n_keypoints * 3)`` in mm, with feature names ``{keypoint}_x, _y, _z``.

    See Also
    --------
    triangulate_dlt : The function behind it.

    Examples
    --------
    >>> import numpy as np
    >>> from sklift.cameras import Camera
    >>> from sklift.triangulation import DLTTriangulator
    >>> K = [[800, 0, 320], [0, 800, 240], [0, 0, 1]]
    >>> cams = [Camera("left", K, None, [0, 0.3, 0], [0, 0, 500]),
    ...         Camera("right", K, None, [0, -0.3, 0], [0, 0, 500])]
    >>> poses = np.array([[[0.0, 0, 0], [10, 20, 30]]])        # 1 frame, 2 keypoints
    >>> px = np.stack([c.project(poses) for c in cams], axis=1)  # (1, 2, 2, 2)
    >>> X = np.concatenate([px, np.ones(px.shape[:-1] + (1,))], axis=-1)
    >>> tri = DLTTriangulator(cams, keypoints=["nose", "tail"]).fit(X)
    >>> tri.transform(X).round(6) + 0.0                    # + 0.0: no "-0."
    array([[ 0.,  0.,  0., 10., 20., 30.]])
    >>> tri.get_feature_names_out().tolist()
    ['nose_x', 'nose_y', 'nose_z', 'tail_x', 'tail_y', 'tail_z']
    """

    _parameter_constraints: dict = {
        "cameras": ["array-like", str, os.PathLike],
        "likelihood_threshold": [Interval(numbers.Real, 0, 1, closed="both")],
        "min_cameras": [Interval(numbers.Integral, 2, None, closed="left")],
        "refine": ["boolean"],
        "loss": [StrOptions(set(_LOSSES))],
        "f_scale": [Interval(numbers.Real, 0, None, closed="neither")],
        "max_iter": [Interval(numbers.Integral, 1, None, closed="left")],
        "solver": [StrOptions(set(_SOLVERS))],
        "n_jobs": [numbers.Integral, None],
        "keypoints": ["array-like", None],
    }

    def __init__(
        self,
        cameras,
        *,
        likelihood_threshold=0.5,
        min_cameras=2,
        refine=False,
        loss="soft_l1",
        f_scale=2.0,
        max_iter=20,
        solver="linear",
        n_jobs=None,
        keypoints=None,
    ):
        self.cameras = cameras
        self.likelihood_threshold = likelihood_threshold
        self.min_cameras = min_cameras
        self.refine = refine
        self.loss = loss
        self.f_scale = f_scale
        self.max_iter = max_iter
        self.solver = solver
        self.n_jobs = n_jobs
        self.keypoints = keypoints

    @classmethod
    def _test_instance(cls):
        """A two-camera instance for scikit-learn's estimator checks."""
        from sklift.cameras._camera import Camera

        K = [[100.0, 0, 0], [0, 100, 0], [0, 0, 1]]
        return cls(
            [
                Camera("a", K, None, [0, 0.2, 0], [0, 0, 50]),
                Camera("b", K, None, [0, -0.2, 0], [0, 0, 50]),
            ]
        )

    def _validate(self, X, reset):
        """Detections -> (values (F, C, K, 3), keypoints); sets / checks n_features_in_."""
        names = [c.name for c in self.cameras_]
        if isinstance(X, pd.DataFrame) and isinstance(X.columns, pd.MultiIndex):
            kps = self.keypoints if reset else self.keypoints_
            kps = None if kps is None else [str(k) for k in kps]
            values, _, kps = _detections_array(X, names, keypoints=kps)
            flat = values.reshape(values.shape[0], -1)
            validate_data(self, flat, reset=reset, ensure_all_finite="allow-nan")
            return values, resolve_keypoints(self, X, values.shape[2], reset, kps)
        if isinstance(X, pd.DataFrame):
            ndim = 2
        else:
            ndim = X.ndim if hasattr(X, "ndim") else np.asarray(X).ndim
        if ndim == 4:
            values, _, _ = check_multiview(X, cameras=names)
            flat = values.reshape(values.shape[0], -1)
            validate_data(self, flat, reset=reset, ensure_all_finite="allow-nan")
        else:
            flat = validate_data(
                self, X, reset=reset, ensure_all_finite="allow-nan", dtype=np.float64
            )
            values = flat_to_multiview(flat, names)
        return values, resolve_keypoints(self, X, values.shape[2], reset)

    @_fit_context(prefer_skip_nested_validation=True)
    def fit(self, X, y=None):
        """Resolve the calibration and check the detections against it.

        Parameters
        ----------
        X : DataFrame or array-like of shape (n_frames, n_cameras * n_keypoints * 3)
            Detections, see the class notes; also an array
            ``(n_frames, n_cameras, n_keypoints, 3)``.
        y : None
            Ignored.

        Returns
        -------
        self : DLTTriangulator
            The fitted triangulator.
        """
        self.cameras_ = check_cameras(self.cameras)
        self.camera_names_ = [c.name for c in self.cameras_]
        _, self.keypoints_ = self._validate(X, reset=True)
        return self

    def triangulate(self, X):
        """Triangulate and report per point.

        Parameters
        ----------
        X : DataFrame or array-like of shape (n_frames, n_cameras * n_keypoints * 3)
            Detections as in :meth:`fit`.

        Returns
        -------
        result : Bunch
            ``points`` (n_frames, n_keypoints, 3) mm, ``reprojection_error`` (n_frames,
            n_keypoints) px, ``n_cameras`` (n_frames, n_keypoints), ``degenerate``,
            ``cameras``, ``keypoints``, ``cameras_without_detections``; see
            :func:`triangulate_dlt`.
        """
        return self._run(X, report=True)

    def _run(self, X, report):
        check_is_fitted(self)
        values, kps = self._validate(X, reset=False)
        w = _weights(values, None, self.likelihood_threshold)
        empty = _no_detection_cameras(w, self.camera_names_)
        out = _triangulate(
            values,
            w,
            self.cameras_,
            min_cameras=self.min_cameras,
            solver=self.solver,
            refine=self.refine,
            loss=self.loss,
            f_scale=self.f_scale,
            max_iter=self.max_iter,
            report=report,
            n_jobs=self.n_jobs,
        )
        out.cameras = list(self.camera_names_)
        out.keypoints = list(kps)
        out.cameras_without_detections = empty
        return out

    def transform(self, X):
        """Triangulate detections into flat 3D poses.

        Parameters
        ----------
        X : DataFrame or array-like of shape (n_frames, n_cameras * n_keypoints * 3)
            Detections as in :meth:`fit`.

        Returns
        -------
        poses : ndarray of shape (n_frames, n_keypoints * 3)
            mm; NaN where a keypoint had fewer than ``min_cameras`` reliable views.
        """
        return to_flat(self._run(X, report=False).points)

    def get_feature_names_out(self, input_features=None):
        """Output feature names ``{keypoint}_x, {keypoint}_y, {keypoint}_z``.

        Parameters
        ----------
        input_features : array-like of str, default=None
            Checked against ``feature_names_in_`` when given; not used otherwise.

        Returns
        -------
        names : ndarray of str of shape (n_keypoints * 3,)
            ``f"{keypoint}_{coord}"`` for coord in x, y, z.
        """
        check_is_fitted(self)
        _check_feature_names_in(self, input_features, generate_names=False)
        return make_feature_names(self.keypoints_)

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.input_tags.allow_nan = True
        tags.requires_fit = True
        return tags
