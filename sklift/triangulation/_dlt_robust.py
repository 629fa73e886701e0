"""Robust refinement of DLT points and camera-subset outlier rejection, batched over points.

Both work on the camera-major blocks of :mod:`sklift.triangulation._dlt_linear`: points are
columns of a homogeneous ``(4, n)`` array in the normalized world frame, views are ``(C, n)``
arrays, and every step is a few numpy calls over all the block's points at once.

The refinement minimises ``sum_c w_c rho(r_c^2 / f_scale^2)`` over each point, where ``r_c`` is
camera ``c``'s reprojection error in px (measured in the undistorted image, where a px is a
focal length's ``1 / f``) and ``rho`` one of :func:`scipy.optimize.least_squares`' losses, by
iteratively reweighted least squares: each iteration solves the weighted linear DLT whose
weights are ``w_c rho'(r_c^2 / f_scale^2) / d_c^2`` at the current point (``d_c`` its depth in
camera ``c``). Dividing a camera's two DLT equations by the depth turns them into its pixel
residuals (Hartley & Sturm's iterative linear method); ``rho'`` down-weights the views that
disagree. At a fixed point the gradient of the robust cost vanishes up to terms of second order
in the residuals, and each iteration costs one 3x3 solve per point.
"""

from __future__ import annotations

import numpy as np

from sklift.triangulation._dlt_linear import block_scratch, normal_entries, solve_sym3

__all__ = []

LOSSES = ("linear", "soft_l1", "huber", "cauchy")


def loss_weight(z, loss):
    """``rho'(z)`` of scipy.optimize.least_squares' losses, in place on ``z = (r / f_scale)^2``.

    ``soft_l1``: ``rho = 2 (sqrt(1 + z) - 1)``; ``huber``: ``z`` up to 1, ``2 sqrt(z) - 1``
    beyond; ``cauchy``: ``log(1 + z)``; ``linear``: ``z``.
    """
    if loss == "soft_l1":
        z += 1.0
        np.sqrt(z, out=z)
        np.divide(1.0, z, out=z)
    elif loss == "huber":
        np.maximum(z, 1.0, out=z)
        np.sqrt(z, out=z)
        np.divide(1.0, z, out=z)
    elif loss == "cauchy":
        z += 1.0
        np.divide(1.0, z, out=z)
    else:
        z.fill(1.0)
    return z


class RobustFit:
    """A rig's constants for the refinement: projections, normal basis, pixel scales, loss.

    Parameters
    ----------
    P : ndarray of shape (n_cameras, 3, 4)
        Normalized projections (:func:`normalized_projections`).
    basis : ndarray of shape (4 n_cameras, 9)
        :func:`normal_basis` with ``full=False``.
    f2 : ndarray of shape (n_cameras, 1)
        Squared px per normalized image unit of each camera.
    loss, f_scale, max_iter : see :func:`triangulate_dlt`.
    xtol : float
        A point is done once its step is below this (normalized world units).
    """

    def __init__(self, P, basis, f2, loss, f_scale, max_iter, xtol):
        n_cams = P.shape[0]
        # Rows coordinate-major: every camera's x row, then y, then depth.
        self.P_rows = np.ascontiguousarray(P.transpose(1, 0, 2).reshape(3 * n_cams, 4))
        self.basis = basis
        self.f2 = f2
        self.P_rows32 = self.P_rows.astype(np.float32)
        self.f2_32 = f2.astype(np.float32)
        self.zscale = f2 / f_scale**2
        self.f_scale2 = float(f_scale) ** 2
        self.loss = loss
        self.max_iter = max_iter
        self.xtol2 = xtol**2


def irls(fit, X, xyq, w2, active, scratch, loss=None, max_iter=None):
    """Iteratively reweighted DLT on the robust pixel reprojection error, in place on ``X``.

    Parameters
    ----------
    fit : RobustFit
    X : ndarray of shape (4, n)
        Homogeneous normalized world points (last row 1): the start, then the result.
    xyq : ndarray of shape (3 n_cameras, n)
        Undistorted normalized detections ``x, y`` and ``x^2 + y^2``.
    w2 : ndarray of shape (n_cameras, n)
        View weights times ``fit.f2``; zero for a view that is not used.
    active : ndarray of bool of shape (n,)
        The points to refine; the others are left alone.
    scratch : Scratch
    loss, max_iter : default=None
        Override ``fit``'s (``"linear"`` with one iteration is the plain reweighted DLT).

    Notes
    -----
    Every point takes one step per iteration until its step is below ``fit.xtol``; a point
    that is done keeps its value, so a point's result does not depend on the others in its
    block. Once a fifth of the points are done the rest are gathered into smaller arrays. A point
    that lies behind a camera that sees it, or whose system turns singular, keeps its last
    value.
    """
    loss = fit.loss if loss is None else loss
    max_iter = fit.max_iter if max_iter is None else max_iter
    n_cams = w2.shape[0]
    idx = np.flatnonzero(active)
    if idx.size == 0:
        return
    gathered = idx.size < X.shape[1]
    Xc, xyqc, w2c = (X[:, idx], xyq[:, idx], w2[:, idx]) if gathered else (X, xyq, w2)
    live = np.ones(idx.size, dtype=bool)
    get = scratch.get
    for it in range(max_iter):
        m = Xc.shape[1]
        proj = np.matmul(fit.P_rows, Xc, out=get("proj", (3 * n_cams, m)))
        ex, ey, iz = proj[:n_cams], proj[n_cams : 2 * n_cams], proj[2 * n_cams :]
        if it == 0:
            behind = np.less_equal(iz, 0.0, out=get("behind", (n_cams, m), bool))
            behind &= w2c > 0
            live &= ~np.logical_or.reduce(behind, axis=0)
        coef = get("coef", (4 * n_cams, m))
        W = coef[:n_cams]
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            np.divide(1.0, iz, out=iz)
            if loss == "linear":
                np.copyto(W, w2c)
            else:
                # Residuals in the undistorted normalized image, then (r / f_scale)^2 in px.
                ex *= iz
                ex -= xyqc[:n_cams]
                ey *= iz
                ey -= xyqc[n_cams : 2 * n_cams]
                np.multiply(ex, ex, out=W)
                ey *= ey
                W += ey
                W *= fit.zscale
                loss_weight(W, loss)
                W *= w2c
            iz *= iz
            W *= iz
            entries = normal_entries(xyqc, coef, fit.basis, get("entries", (9, m)))
            Xnew, singular = solve_sym3(entries, get("Xnew", (3, m)), get("singular", (m,), bool))
            step = np.subtract(Xnew, Xc[:3], out=get("step", (3, m)))
            step *= step
            step2 = np.add.reduce(step, axis=0, out=get("step2", (m,)))
            ok = np.isfinite(step2)
        ok &= ~singular
        take = live & ok
        np.copyto(Xc[:3], Xnew, where=take)
        live &= ok
        live &= step2 > fit.xtol2
        n_live = np.count_nonzero(live)
        if n_live == 0:
            break
        if 5 * n_live <= 4 * m and it + 1 < max_iter:
            if gathered:
                X[:, idx] = Xc
            keep = np.flatnonzero(live)
            idx = idx[keep]
            Xc, xyqc, w2c = Xc[:, keep], xyqc[:, keep], w2c[:, keep]
            live = np.ones(keep.size, dtype=bool)
            gathered = True
    if gathered:
        X[:, idx] = Xc


def view_worst(fit, X, xy32, used, scratch, t2=None):
    """Largest squared px residual over each point's used views (m,); ``inf`` if undefined.

    Measured in the undistorted image, as the refinement does, in float32 (``xy32`` (2 C, m)
    holds the detections' ``x, y``; float32 rounding moves a residual by about 1e-4 px, far
    below any threshold in px). A point in the focal plane of one of its cameras gets
    ``inf``. With ``t2``, also the number of views whose squared residual exceeds it.
    """
    n_cams, m = used.shape
    r2 = scratch.get("res32", (n_cams, m), np.float32)
    # (Points that were not solved are NaN.)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        proj = np.matmul(
            fit.P_rows32,
            X.astype(np.float32),
            out=scratch.get("proj32", (3 * n_cams, m), np.float32),
        )
        ex, ey, z = proj[:n_cams], proj[n_cams : 2 * n_cams], proj[2 * n_cams :]
        ex /= z
        ex -= xy32[:n_cams]
        ey /= z
        ey -= xy32[n_cams:]
        np.multiply(ex, ex, out=r2)
        ey *= ey
        r2 += ey
        r2 *= fit.f2_32
        r2 *= used  # (ten times faster than a reduction with where=)
    worst = np.max(r2, axis=0).astype(np.float64)
    worst[np.isnan(worst)] = np.inf
    if t2 is None:
        return worst
    return worst, np.count_nonzero(r2 > t2, axis=0)


def robust_points(fit, worst, active, refine, threshold):
    """The points of ``active`` that the robust stage (:func:`finish_points`) can change.

    With the Huber loss, a point whose views are all within ``f_scale`` of its least-squares
    point (``worst``, squared px) has that point as its Huber point, and with none further
    than ``threshold`` no view to reject: only the others need the robust stage. The other
    losses change every point.
    """
    if refine and fit.loss != "huber":
        return active.copy()
    cut = min(fit.f_scale2 if refine else np.inf, np.inf if threshold is None else threshold**2)
    return active & (worst > cut)


def finish_points(fit, X, xyq, xy32, w2, used, todo, worst, scratch, refine, min_views, threshold):
    """The robust stage of the points ``todo``, in place: refinement, then outlier rejection.

    ``X`` holds their least-squares points and ``worst`` (px^2, :func:`view_worst`) their
    largest view errors, updated here; ``xy32`` is ``xyq[:2 C]`` in float32 and ``used`` is
    ``w2 > 0``. ``refine`` runs the robust iterations (:func:`irls`), ``threshold`` (px, or
    None) the rejection (:func:`reject_views`), whose rejected views get weight 0 in ``w2``.
    """
    if refine:
        irls(fit, X, xyq, w2, todo, scratch)
        idx = np.flatnonzero(todo)
        if idx.size:
            worst[idx] = view_worst(fit, X[:, idx], xy32[:, idx], used[:, idx], scratch)
    if threshold is not None:
        reject_views(fit, X, xyq, xy32, w2, todo, worst, min_views, threshold, scratch, refine)


def refine_points(fit, X, xyq, xy32, w2, used, active, scratch, refine):
    """The least-squares point and, with ``refine``, the robust one, in place on ``X``.

    One Hartley & Sturm step from the current value (one reweighting by ``1 / depth^2``,
    which turns the algebraic residuals into px and lands next to the least-squares point in
    px), then, with ``refine``, the robust iterations of the points :func:`robust_points`
    picks. Returns the largest squared view error of every point (px^2, :func:`view_worst`).
    """
    irls(fit, X, xyq, w2, active, scratch, loss="linear", max_iter=1)
    worst = view_worst(fit, X, xy32, used, scratch)
    if refine:
        todo = robust_points(fit, worst, active, refine, None)
        finish_points(fit, X, xyq, xy32, w2, used, todo, worst, scratch, refine, 2, None)
    return worst


def reject_views(fit, X, xyq, xy32, w2, active, worst, min_views, threshold, scratch, refine):
    """Camera-subset outlier rejection, in place: rejected views get weight 0 in ``w2``.

    A point of ``active`` seen by more than ``min_views`` cameras whose largest squared view
    error ``worst`` (px^2, :func:`refine_points`) exceeds ``threshold^2`` is refitted once
    without each of its views, all candidates of all such points in one batch. The best
    candidate leaves the fewest of its views further than ``threshold`` from it and, among
    those, has the smallest largest error; it is kept when it is better so than the point's
    fit. This repeats for the points with a view still further than the threshold while more
    than ``min_views`` views remain. ``refine`` chooses the fit of the candidates, as
    :func:`refine_points` (from the point's current value).

    Counting the views a candidate leaves out of reach, rather than its largest error alone,
    keeps a fit that compromises between inliers and outliers (small largest error, no view
    close) from beating one that explains every view but one.
    """
    n_cams, n = w2.shape
    used = w2 > 0
    n_views = np.count_nonzero(used, axis=0)
    t2 = float(threshold) ** 2
    todo = active & (n_views > min_views) & (worst > t2)
    if not todo.any():
        return
    idx = np.flatnonzero(todo)
    n_out = np.zeros(n, dtype=np.intp)
    n_out[idx] = view_worst(fit, X[:, idx], xy32[:, idx], used[:, idx], scratch, t2)[1]
    # The candidates of a chunk of points fit in the block's scratch (a block smaller than
    # its number of cameras gets one of its own).
    chunk = max(1, scratch.n_points // n_cams)
    if chunk * n_cams > scratch.n_points:
        scratch = block_scratch(n_cams, chunk * n_cams)
    cams = np.arange(n_cams)
    while todo.any():
        improved = np.zeros(n, dtype=bool)
        idx = np.flatnonzero(todo)
        for start in range(0, idx.size, chunk):
            p = idx[start : start + chunk]
            m = p.size
            # Candidate c leaves camera c out; it is column c * m + j.
            Xv = np.tile(X[:, p], n_cams)
            xyqv = np.tile(xyq[:, p], n_cams)
            xy32v = np.tile(xy32[:, p], n_cams)
            w2v = np.tile(w2[:, p], n_cams)
            w2v.reshape(n_cams, n_cams, m)[cams, cams] = 0.0
            usedv = w2v > 0
            valid = used[:, p].reshape(-1)
            refine_points(fit, Xv, xyqv, xy32v, w2v, usedv, valid, scratch, refine)
            errors, outside = view_worst(fit, Xv, xy32v, usedv, scratch, t2)
            errors[~valid] = np.inf
            outside[~valid] = n_cams
            errors, outside = errors.reshape(n_cams, m), outside.reshape(n_cams, m)
            # Fewest views out of reach first, then the smallest largest error.
            fewest = outside.min(axis=0)
            errors[outside > fewest] = np.inf
            best = errors.argmin(axis=0)
            best_error = errors[best, np.arange(m)]
            better = (fewest < n_out[p]) | ((fewest == n_out[p]) & (best_error < worst[p]))
            better = np.flatnonzero(better)
            q, c = p[better], best[better]
            w2[c, q] = 0.0
            used[c, q] = False
            n_views[q] -= 1
            X[:, q] = Xv[:, c * m + better]
            worst[q] = best_error[better]
            n_out[q] = fewest[better]
            improved[q] = True
        todo = improved & (n_views > min_views) & (worst > t2)
