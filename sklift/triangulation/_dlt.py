"""Likelihood-weighted DLT triangulation with optional robust reprojection refinement."""

from __future__ import annotations

import math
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

from sklift.cameras._camera import distortion_coefficients, distortion_terms, undistort_normalized
from sklift.triangulation._common import check_cameras, flat_to_multiview, resolve_keypoints
from sklift.utils._threads import one_blas_thread
from sklift.utils._validation import check_multiview, make_feature_names, to_flat

__all__ = ["DLTTriangulator", "triangulate_dlt"]

_LOSSES = ("linear", "soft_l1", "huber", "cauchy")
_SOLVERS = ("linear", "eigh", "svd")
# Views (cameras x points) per block: large enough that numpy's cost per call is small against
# the arithmetic, small enough that a block's ~30 scratch arrays (about 12 MB) stay in cache.
# Threads take blocks twice as large: every numpy call hands the GIL over, and larger
# blocks make fewer calls per point.
_BLOCK_VIEWS = 6 << 13
_THREAD_BLOCK_FACTOR = 2
_DEGENERATE_TOL = 1e-10
_FTOL = 1e-12  # refinement stops when an accepted step lowers the cost by less than this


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


def _normal_entries(x, y, w, basis, coef=None, out=None, tmp=None):
    """Normal-matrix entries of every point, ``(m, n_points)``, from camera-major views.

    ``x, y, w`` have shape ``(n_cameras, n_points)``; the result's rows are the entries kept in
    ``basis`` (9 or 16), each a contiguous row over the points. ``coef`` (4 n_cameras, n),
    ``out`` (m, n) and ``tmp`` (n_cameras, n) are optional scratch arrays.
    """
    n_cams, n = w.shape
    if coef is None:
        coef = np.empty((4 * n_cams, n))
    if tmp is None:
        tmp = np.empty((n_cams, n))
    np.copyto(coef[:n_cams], w)
    np.multiply(w, x, out=coef[n_cams : 2 * n_cams])
    np.multiply(w, y, out=coef[2 * n_cams : 3 * n_cams])
    np.multiply(coef[n_cams : 2 * n_cams], x, out=coef[3 * n_cams :])
    np.multiply(coef[2 * n_cams : 3 * n_cams], y, out=tmp)
    coef[3 * n_cams :] += tmp
    return np.matmul(basis.T, coef, out=out)


def _solve_sym3(entries, out=None, singular=None, work=None):
    """Solve ``H x = -g`` for symmetric 3x3 ``H``, in closed form for every row at once.

    ``entries`` (9, n) holds the rows ``H00, H01, H02, H11, H12, H22, g0, g1, g2``; returns the
    solutions (3, n) and a mask of (numerically) singular ``H``. ``out``, ``singular`` and
    ``work`` (8, n) are optional scratch arrays; ``entries`` is left as it was.
    """
    a, b, c, d, e, f, g0, g1, g2 = entries
    n = a.shape[0]
    out = np.empty((3, n)) if out is None else out
    singular = np.empty(n, dtype=bool) if singular is None else singular
    caa, cab, cac, cbb, cbc, ccc, det, t = np.empty((8, n)) if work is None else work
    mul = np.multiply
    # Cofactors of [[a, b, c], [b, d, e], [c, e, f]].
    for cof, (p, q, r, s) in (
        (caa, (d, f, e, e)),
        (cab, (c, e, b, f)),
        (cac, (b, e, c, d)),
        (cbb, (a, f, c, c)),
        (cbc, (b, c, a, e)),
        (ccc, (a, d, b, b)),
    ):
        mul(p, q, out=cof)
        mul(r, s, out=t)
        cof -= t
    mul(a, caa, out=det)
    mul(b, cab, out=t)
    det += t
    mul(c, cac, out=t)
    det += t
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        # Singular unless det > tol * (trace / 3)^3; out[0] is free scratch until the solve.
        np.add(a, d, out=t)
        t += f
        t *= 1 / 3
        mul(t, t, out=out[0])
        out[0] *= t
        out[0] *= _DEGENERATE_TOL
        np.greater(det, out[0], out=singular)
        np.logical_not(singular, out=singular)
        np.negative(det, out=det)
        for row, (p, q, r) in zip(
            out, ((caa, cab, cac), (cab, cbb, cbc), (cac, cbc, ccc)), strict=True
        ):
            mul(p, g0, out=row)
            mul(q, g1, out=t)
            row += t
            mul(r, g2, out=t)
            row += t
            row /= det
    return out, singular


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


def _dlt_block(x, y, w, P, basis, focal, solver, scratch):
    """Triangulate one block of points in the normalized world frame.

    ``x, y, w`` (n_cameras, n) are the normalized image coordinates and weights (zero for
    unused views, whose ``x, y`` must be finite); returns points (3, n) and a degenerate mask
    (n,). ``scratch`` (a :class:`_Scratch`) supplies the linear solver's arrays.
    """
    n_cams, n = w.shape
    get = scratch.get
    cn, coef, ent = (n_cams, n), get("coef", (4 * n_cams, n)), get("entries", (9, n))
    tmp, wf = get("tmp", cn), get("wf", cn)
    # Scale each camera's rows by its focal length so residuals are in px (times depth).
    np.multiply(w, (focal**2)[:, None], out=wf)
    if solver != "linear":
        M = _normal_entries(x, y, wf, basis).T.reshape(-1, 4, 4)
        # Scale the matrix so that the eigenvalue tolerance is relative.
        scale = np.trace(M, axis1=1, axis2=2)
        M = M / np.where(scale > 0, scale, 1.0)[:, None, None]
        Xn, degenerate = _solve_homogeneous(M, solver)
        return Xn.T, degenerate
    work = get("solve", (8, n))
    Xn, degenerate = _solve_sym3(
        _normal_entries(x, y, wf, basis, coef, ent, tmp),
        get("Xn", (3, n)),
        get("degenerate", (n,), bool),
        work,
    )
    # One reweighting by 1 / depth^2 turns the algebraic residuals into px (Hartley & Sturm's
    # iterative linear method): far cameras no longer dominate. A point is reweighted when it
    # lies in front of every camera that sees it.
    depth, positive, unused = get("depth", cn), get("positive", cn, bool), get("unused", cn, bool)
    np.matmul(P[:, 2, :3], np.where(degenerate, 0.0, Xn) if degenerate.any() else Xn, out=depth)
    depth += P[:, 2, 3:4]
    np.greater(depth, 0.0, out=positive)
    np.equal(w, 0.0, out=unused)
    positive |= unused
    ok = np.logical_and.reduce(positive, axis=0, out=get("ok", (n,), bool))
    ok &= ~degenerate
    # Every view's coefficients times 1 / depth^2 (unused views have zero coefficients; a
    # point with a view at depth <= 0 keeps its first solution).
    with np.errstate(divide="ignore", over="ignore"):
        np.multiply(depth, depth, out=depth)
        np.maximum(depth, 1e-300, out=depth)
        np.divide(1.0, depth, out=depth)
    coef.reshape(4, n_cams, n)[...] *= depth
    Xn2, degenerate2 = _solve_sym3(
        np.matmul(basis.T, coef, out=ent),
        get("Xn2", (3, n)),
        get("degenerate2", (n,), bool),
        work,
    )
    # Points that were not reweighted keep the first solution.
    keep = ~ok
    if keep.any():
        Xn2[:, keep] = Xn[:, keep]
    degenerate2 &= ok
    degenerate |= degenerate2
    return Xn2, degenerate


class _Scratch:
    """Named scratch arrays carved out of one allocation, reused by every block of a task.

    numpy makes a new array for each operation. On blocks of ~10^5 values those arrays are
    too large for malloc to recycle, and fresh pages for the ~150 operations of a block cost
    more than the arithmetic; one large allocation is cheap (numpy asks for huge pages). Each
    slot has the size of the first (largest) block; later blocks use its leading part.
    ``phases`` are groups of slots that are never live at the same time as another group's:
    they share one region, which keeps the block's memory (and cache) footprint small.
    """

    def __init__(self, slots, phases=()):
        self._slots = {}
        self._views = {}
        offset = self._lay_out(slots, 0)
        self._arena = np.empty(max([offset] + [self._lay_out(p, offset) for p in phases]), np.uint8)

    def _lay_out(self, slots, offset):
        for name, (size, dtype) in slots.items():
            dtype = np.dtype(dtype)
            self._slots[name] = (offset, size, dtype)
            offset += -(-size * dtype.itemsize // 64) * 64
        return offset

    def get(self, name, shape, dtype=np.float64):
        """A scratch array ``name`` of this shape (contents undefined)."""
        key = (name, shape)
        view = self._views.get(key)
        if view is None:
            offset, size, slot_dtype = self._slots[name]
            n = math.prod(shape)
            if n > size or np.dtype(dtype) != slot_dtype:
                raise RuntimeError(f"scratch slot {name!r} holds {size} {slot_dtype}, not {shape}")
            nbytes = n * slot_dtype.itemsize
            view = self._arena[offset : offset + nbytes].view(slot_dtype).reshape(shape)
            self._views[key] = view
        return view


def _block_scratch(n_cams, n, refine=False):
    """Scratch for blocks of up to ``n`` points seen by ``n_cams`` cameras."""
    cn = n_cams * n
    slots = {name: (cn, np.float64) for name in ("u", "v", "w", "xd", "yd", "tmp")}
    slots.update({f"newton{i}": (cn, np.float64) for i in range(14)})
    slots.update({"entries": (9 * n, np.float64), "solve": (8 * n, np.float64)})
    slots.update({"Xn": (3 * n, np.float64), "Xn2": (3 * n, np.float64)})
    if refine:
        slots.update({"jac_u": (3 * cn, np.float64), "jac_v": (3 * cn, np.float64)})
    for name in ("ok_views", "spare", "missing", "positive", "unused"):
        slots[name] = (cn, np.bool_)
    for name in ("degenerate", "degenerate2", "ok", "bad"):
        slots[name] = (n, np.bool_)
    # The likelihoods (read first) and the float32 Newton arrays are dead once the pixels are
    # undistorted; the solver's arrays (and the projections of refine and report) come after.
    undistort = {"lik": (cn, np.float64)}
    undistort.update({f"coarse{i}": (cn, np.float32) for i in range(16)})
    solve = {"wf": (cn, np.float64), "depth": (cn, np.float64), "coef": (4 * cn, np.float64)}
    return _Scratch(slots, [undistort, solve])


# --------------------------------------------------------------------------------------------
# Reprojection with its Jacobian, and the robust Levenberg-Marquardt refinement.
# --------------------------------------------------------------------------------------------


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


def _refine(X, u, v, w, views, scratch, loss, f_scale, max_iter, xtol):
    """Batched Levenberg-Marquardt on the weighted robust reprojection error (px), in place.

    ``X`` (3, n) world points (NaN ones are left alone); ``u, v, w`` (C, n) detections and
    weights. Every point is its own 3-parameter problem; all of them take one step per
    iteration, and a point leaves the active set once its step is below ``xtol`` (mm) or its
    cost stops falling.
    """
    active = np.flatnonzero(np.isfinite(X).all(axis=0))
    if active.size == 0:
        return
    Xa, wa = X[:, active], w[:, active]
    used = wa > 0
    # Unused views get pixel 0: finite, and weighted zero.
    ua, va = np.where(used, u[:, active], 0.0), np.where(used, v[:, active], 0.0)
    f2 = f_scale**2

    def residuals(Xp, jacobian):
        out = views.project(Xp, scratch, jacobian=jacobian)
        eu, ev = out[0], out[1]
        eu -= ua
        ev -= va
        e2 = eu * eu
        e2 += ev * ev
        return (e2, *out)

    def cost_of(Xp):
        e2, _, _, z = residuals(Xp, jacobian=False)
        r, _ = _rho(e2 / f2, loss)
        cost = np.where(used, wa * f2 * r, 0.0).sum(axis=0)
        cost[np.any(used & ~(z > 0), axis=0)] = np.inf  # a used camera sees it from behind
        return cost

    lam = np.full(active.size, 1e-4)
    cost = cost_of(Xa)
    for _ in range(max_iter):
        if active.size == 0:
            break
        e2, eu, ev, z, Ju, Jv = residuals(Xa, jacobian=True)
        _, drho = _rho(e2 / f2, loss)
        om = np.where(used, wa * drho, 0.0)
        bad = ~np.isfinite(z) | (z == 0)
        if bad.any():  # views in the focal plane: no finite Jacobian; weighted zero
            eu[bad] = ev[bad] = 0.0
            Ju[:, bad] = Jv[:, bad] = 0.0
        Wu, Wv = Ju * om, Jv * om
        entries = np.empty((9, active.size))
        for row, (i, k) in enumerate(((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))):
            np.add.reduce(Wu[i] * Ju[k] + Wv[i] * Jv[k], axis=0, out=entries[row])
        for i in range(3):
            np.add.reduce(Wu[i] * eu + Wv[i] * ev, axis=0, out=entries[6 + i])
        diag = entries[[0, 3, 5]]
        diag += lam * np.maximum(diag, 1e-12 * diag.max(axis=0))
        step, singular = _solve_sym3(entries)
        step[:, singular | ~np.isfinite(step).all(axis=0)] = 0.0
        Xn = Xa + step
        new_cost = cost_of(Xn)
        better = new_cost < cost
        Xa[:, better] = Xn[:, better]
        gain = cost - new_cost
        cost = np.where(better, new_cost, cost)
        lam = np.where(better, lam * 0.1, lam * 10.0)
        done = np.sqrt(np.sum(step * step, axis=0)) <= xtol
        done |= better & (gain <= _FTOL * cost)
        done |= lam > 1e10
        if done.any():
            X[:, active[done]] = Xa[:, done]
            keep = ~done
            active, lam, cost = active[keep], lam[keep], cost[keep]
            Xa, wa, used, ua, va = Xa[:, keep], wa[:, keep], used[:, keep], ua[:, keep], va[:, keep]
    X[:, active] = Xa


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
    """Detections as a float ``(n_frames, n_cameras, n_keypoints, 2 or 3)`` array, camera order.

    A DataFrame is read into a new, cleaned array (:func:`check_multiview`). An array is only
    checked for dtype and shape and may be the caller's own memory: the triangulation reads it
    block by block and never writes to it (NaN, inf and likelihood are handled per block).
    """
    if isinstance(pixels, pd.DataFrame):
        if isinstance(pixels.columns, pd.MultiIndex):
            cols = pixels.columns.remove_unused_levels()
            if cols.nlevels == 3:
                _check_camera_names(list(dict.fromkeys(cols.get_level_values(0))), names)
            return check_multiview(
                pixels, cameras=names, keypoints=keypoints, require_likelihood=False
            )
        return check_multiview(pixels, cameras=names, keypoints=keypoints)
    values = np.asarray(pixels)
    if values.dtype.kind not in "biuf" or values.ndim != 4 or values.shape[-1] not in (2, 3):
        # check_multiview words the error.
        return check_multiview(values, cameras=names, keypoints=keypoints)
    if values.shape[1] != len(names):
        raise ValueError(
            f"Got {len(names)} camera names for an array with {values.shape[1]} cameras: the "
            f"calibration has {names}, the detections have shape {values.shape} (axis 1 is the "
            "camera)."
        )
    n_kps = values.shape[2]
    kps = [f"kp{i}" for i in range(n_kps)] if keypoints is None else [str(k) for k in keypoints]
    return values.astype(np.float64, copy=False), list(names), kps


def _check_weights(weights, shape):
    """User weights (n_frames, n_cameras, n_keypoints): checked, NaN as zero."""
    weights = np.asarray(weights, dtype=float)
    if weights.shape != shape:
        raise ValueError(
            f"weights must have shape (n_frames, n_cameras, n_keypoints) = {shape}, got "
            f"{weights.shape}."
        )
    if np.any(weights < 0):
        raise ValueError("weights must be non-negative.")
    return np.where(np.isfinite(weights), weights, 0.0)


class _Views:
    """Per-camera constants as ``(n_cameras, 1)`` columns, for camera-major ``(C, n)`` blocks."""

    def __init__(self, cameras):
        K = np.stack([c.K for c in cameras])
        self.ifx = (1.0 / K[:, 0, 0])[:, None]
        self.ify = (1.0 / K[:, 1, 1])[:, None]
        self.cx = K[:, 0, 2][:, None]
        self.cy = K[:, 1, 2][:, None]
        self.s = K[:, 0, 1][:, None]
        self.has_skew = bool(np.any(self.s != 0))
        self.fx = K[:, 0, 0][:, None]
        self.fy = K[:, 1, 1][:, None]
        self.dist = np.stack([c.dist for c in cameras]).T[:, :, None]  # (5, C, 1)
        self.coefficients = distortion_coefficients(self.dist, np.float64)
        # [R | t] rows ordered coordinate-major: all cameras' x rows, then y, then z.
        Rt = np.stack([np.hstack([c.R, c.t[:, None]]) for c in cameras])  # (C, 3, 4)
        self.Rt = np.ascontiguousarray(Rt.transpose(1, 0, 2).reshape(-1, 4))
        self.R = Rt[:, :, :3]
        self.has_distortion = bool(np.any(self.dist != 0))

    def project(self, X, scratch, jacobian=False):
        """Pixels of world points ``X`` (3, m) in every camera, with distortion.

        Returns ``u, v, z`` (C, m) (``z`` the depth) and, if asked, the Jacobians ``Ju, Jv``
        (3, C, m) of ``u, v`` with respect to ``X``; all are scratch arrays.
        """
        n_cams, m = self.fx.shape[0], X.shape[1]
        cm = (n_cams, m)

        def get(name):
            return scratch.get(name, cm)

        xc = scratch.get("coef", (3 * n_cams, m))
        np.matmul(self.Rt[:, :3], X, out=xc)
        xc += self.Rt[:, 3:]
        x, y, z = xc[:n_cams], xc[n_cams : 2 * n_cams], xc[2 * n_cams :]
        iz = get("newton0")
        with np.errstate(divide="ignore", invalid="ignore"):
            np.divide(1.0, z, out=iz)
            x *= iz
            y *= iz
        work = [get(f"newton{i}") for i in range(1, 13)]
        g = distortion_terms(x, y, self.coefficients, work, jacobian=jacobian)
        r2, t = work[3], work[11]
        a, b, d = work[8], work[9], work[10]
        # Distorted (x, y) = (x, y) g + r2 (p2, p1), into u, v (free scratch after the terms).
        u, v = work[6], work[7]
        p1, p2 = self.dist[2], self.dist[3]
        np.multiply(x, g, out=u)
        np.multiply(p2, r2, out=t)
        u += t
        np.multiply(y, g, out=v)
        np.multiply(p1, r2, out=t)
        v += t
        # Pixels: (fx xd + s yd + cx, fy yd + cy).
        if self.has_skew:
            np.multiply(self.s, v, out=t)
        u *= self.fx
        if self.has_skew:
            u += t
        u += self.cx
        v *= self.fy
        v += self.cy
        if not jacobian:
            return u, v, z
        # d(u, v) / d(x, y) = [[fx a + s b, fx b + s d], [fy b, fy d]].
        Ju, Jv = scratch.get("jac_u", (3, *cm)), scratch.get("jac_v", (3, *cm))
        # (x, y) = (X_c, Y_c) / Z_c: d/dX_c = (j_x, j_y, -(j_x x + j_y y)) / z; X_c = R X + t.
        for J, jx, jy in (
            (Ju, self.fx * a + self.s * b, self.fx * b + self.s * d),
            (Jv, self.fy * b, self.fy * d),
        ):
            jx *= iz
            jy *= iz
            jz = jx * x
            jz += jy * y
            np.negative(jz, out=jz)
            for k in range(3):
                np.multiply(jx, self.R[:, 0, k : k + 1], out=J[k])
                J[k] += jy * self.R[:, 1, k : k + 1]
                J[k] += jz * self.R[:, 2, k : k + 1]
        return u, v, z, Ju, Jv

    def reprojection_error(self, X, u, v, w, scratch, out):
        """Mean px distance over the used views between projections and detections.

        ``X`` (3, n) world points, ``u, v, w`` (C, n) detections and weights; writes into
        ``out`` (n,): NaN where no view is used or the point is NaN.
        """
        pu, pv, _ = self.project(X, scratch)
        pu -= u
        pv -= v
        # (np.hypot is ten times slower.)
        pu *= pu
        pv *= pv
        pu += pv
        np.sqrt(pu, out=pu)
        used = scratch.get("positive", w.shape, bool)
        np.greater(w, 0.0, out=used)
        count = np.sum(used, axis=0)
        pu[~used] = 0.0
        total = np.sum(pu, axis=0)
        with np.errstate(divide="ignore", invalid="ignore"):
            np.divide(total, count, out=out)
        out[count == 0] = np.nan

    def normalize(self, u, v, scratch, missing=None):
        """Undistorted normalized coordinates of pixels ``u, v`` (C, n), in scratch.

        Views in the mask ``missing`` (NaN pixels) come back as the principal point (0, 0).
        """
        shape = u.shape
        xd, yd = scratch.get("xd", shape), scratch.get("yd", shape)
        np.subtract(v, self.cy, out=yd)
        yd *= self.ify
        np.subtract(u, self.cx, out=xd)
        if self.has_skew:
            tmp = scratch.get("tmp", shape)
            np.multiply(self.s, yd, out=tmp)
            xd -= tmp
        xd *= self.ifx
        if missing is not None:
            xd[missing] = 0.0
            yd[missing] = 0.0
        if not self.has_distortion:
            return xd, yd
        work = [scratch.get(f"newton{i}", shape) for i in range(14)]
        coarse = [scratch.get(f"coarse{i}", shape, np.float32) for i in range(16)]
        # tol=1e-5 after a float32 start: errors near 1e-10 (normalized), 1e-7 px.
        return undistort_normalized(xd, yd, self.dist, tol=1e-5, work=work, coarse=coarse)


def _triangulate(
    values,
    cameras,
    *,
    weights=None,
    likelihood_threshold,
    min_cameras,
    solver,
    refine,
    loss,
    f_scale,
    max_iter,
    report=True,
    n_jobs=None,
    check_inf=True,
):
    """Core on arrays: values (F, C, K, 2 or 3) -> Bunch of (F, K, ...) arrays.

    ``values`` is only read, in blocks of whole frames with about ``_BLOCK_VIEWS`` views each:
    each block is turned camera-major, its weights computed (the likelihood, or ``weights``;
    zero below the threshold or for NaN pixels), its pixels undistorted for all cameras at
    once and its points solved, in scratch arrays that stay in cache. ``report=False`` skips the
    reprojection errors; ``check_inf=False`` skips the check for inf pixels, for values that
    were validated already.
    """
    n_frames, n_cams, n_kps, n_coords = values.shape
    n_points = n_frames * n_kps
    c0, s = _world_normalization(cameras)
    P = _normalized_projections(cameras, c0, s)
    focal = np.array([np.sqrt(c.K[0, 0] * c.K[1, 1]) for c in cameras])
    basis = _normal_basis(P, full=solver != "linear")
    views = _Views(cameras)

    points = np.empty((n_points, 3))
    degenerate = np.empty(n_points, dtype=bool)
    n_used = np.empty(n_points, dtype=np.intp)
    err = np.full(n_points, np.nan)
    jobs = effective_n_jobs(n_jobs)
    block_views = _BLOCK_VIEWS * (_THREAD_BLOCK_FACTOR if jobs > 1 else 1)
    frames = max(1, block_views // max(n_cams * n_kps, 1))
    starts = range(0, n_frames, frames)
    seen = np.zeros((len(starts), n_cams), dtype=bool)

    def block(i, scratch):
        f0 = starts[i]
        f1 = min(f0 + frames, n_frames)
        blk = values[f0:f1]
        n = (f1 - f0) * n_kps
        cn = (n_cams, n)
        get = scratch.get
        u, v, w = get("u", cn), get("v", cn), get("w", cn)
        ok, spare = get("ok_views", cn, bool), get("spare", cn, bool)
        # Camera-major copies: each camera's views contiguous, points frame-major.
        np.copyto(u.reshape(n_cams, f1 - f0, n_kps), blk[..., 0].transpose(1, 0, 2))
        np.copyto(v.reshape(n_cams, f1 - f0, n_kps), blk[..., 1].transpose(1, 0, 2))
        if check_inf and (np.isinf(u, out=spare).any() or np.isinf(v, out=spare).any()):
            raise ValueError(
                "Detections contain inf pixel coordinates; use NaN for missing points."
            )
        # Without inf, u + v is finite exactly where both are.
        tmp = get("tmp", cn)
        np.add(u, v, out=tmp)
        np.isfinite(tmp, out=ok)
        missing = None if ok.all() else np.logical_not(ok, out=get("missing", cn, bool))
        source = weights[f0:f1] if weights is not None else blk[..., 2] if n_coords == 3 else None
        if source is not None:
            lik = get("lik", cn)
            np.copyto(lik.reshape(n_cams, f1 - f0, n_kps), source.transpose(1, 0, 2))
            # A used view needs likelihood >= threshold and > 0 (NaN compares False).
            if likelihood_threshold > 0:
                ok &= np.greater_equal(lik, likelihood_threshold, out=spare)
            else:
                ok &= np.greater(lik, 0.0, out=spare)
            # w = lik where ok, else 0: NaN * 0 is NaN, which fmax turns into 0.
            np.multiply(lik, ok, out=w)
            np.fmax(w, 0.0, out=w)
        else:
            np.copyto(w, ok)
        seen[i] = ok.any(axis=1)
        counts = n_used[f0 * n_kps : f1 * n_kps]
        np.sum(ok, axis=0, out=counts)
        x, y = views.normalize(u, v, scratch, missing)
        Xn, deg = _dlt_block(x, y, w, P, basis, focal, solver, scratch)
        # World points (3, n), NaN where too few cameras or degenerate.
        Xn *= s
        Xn += c0[:, None]
        bad = np.less(counts, min_cameras, out=get("bad", (n,), bool))
        deg &= ~bad
        bad |= deg
        if bad.any():
            Xn[:, bad] = np.nan
        X = points[f0 * n_kps : f1 * n_kps]
        np.copyto(X, Xn.T)
        degenerate[f0 * n_kps : f1 * n_kps] = deg
        if refine:
            # A step below a millionth of the rig size (1 um for a 1 m rig) ends a point.
            _refine(Xn, u, v, w, views, scratch, loss, f_scale, max_iter, 1e-6 * s)
            np.copyto(X, Xn.T)
        if report:
            views.reprojection_error(Xn, u, v, w, scratch, err[f0 * n_kps : f1 * n_kps])

    def task(first, step):
        scratch = _block_scratch(n_cams, min(frames, n_frames) * n_kps, refine)
        for i in range(first, len(starts), step):
            block(i, scratch)

    # Blocks are independent and numpy releases the GIL inside its loops, so threads share
    # them. BLAS stays on one thread: its only work here is thin products, which more threads
    # do not speed up but which stall when the cores are shared.
    n_threads = min(jobs, len(starts))
    with one_blas_thread():
        if n_threads <= 1:
            task(0, 1)
        else:
            with ThreadPoolExecutor(max_workers=n_threads) as pool:
                list(pool.map(task, range(n_threads), [n_threads] * n_threads))
    empty = np.flatnonzero(~seen.any(axis=0)) if n_points else np.array([], dtype=int)
    return Bunch(
        points=points.reshape(n_frames, n_kps, 3),
        reprojection_error=err.reshape(n_frames, n_kps),
        n_cameras=n_used.reshape(n_frames, n_kps),
        degenerate=degenerate.reshape(n_frames, n_kps),
        empty=empty,
    )


def _warn_no_detections(out, names):
    """The cameras with no usable view at all, with a warning that says so."""
    empty = [names[c] for c in out.pop("empty")]
    if empty:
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

    Every frame and keypoint is solved at once: pixels are undistorted for all cameras
    together (Newton's method on OpenCV's model, as :meth:`Camera.normalize`, to about 1e-10 in
    normalized coordinates), each camera that sees a point reliably adds two linear equations,
    weighted by the likelihood (views below ``likelihood_threshold`` or NaN get weight zero),
    and the stacked systems are solved together without a loop over points. The detections
    are read in blocks of whole frames and never copied whole nor written.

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
        Threads that share the blocks of points (numpy releases the GIL; two threads run about
        1.4 times as fast as one); None means 1 (unless in a :func:`joblib.parallel_config`
        context), -1 all cores.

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
    if weights is not None:
        weights = _check_weights(weights, values.shape[:3])
    out = _triangulate(
        values,
        cameras,
        weights=weights,
        likelihood_threshold=likelihood_threshold,
        min_cameras=min_cameras,
        solver=solver,
        refine=refine,
        loss=loss,
        f_scale=f_scale,
        max_iter=max_iter,
        n_jobs=n_jobs,
        check_inf=not isinstance(pixels, pd.DataFrame),
    )
    out.cameras_without_detections = _warn_no_detections(out, names)
    out.cameras = names
    out.keypoints = keypoints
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

    See Also
    --------
    triangulate_dlt : The function behind it.

    Notes
    -----
    ``X`` may be a DataFrame with column MultiIndex ``(camera, keypoint, coord)`` (from
    :func:`sklift.io.read_dlc`), an array ``(n_frames, n_cameras, n_keypoints, 3)``, or a flat
    array ``(n_frames, n_cameras * n_keypoints * 3)`` whose columns are camera-major, then
    keypoint, then ``x, y, likelihood`` (the DataFrame's column order).  The output is
    ``(n_frames, n_keypoints * 3)`` in mm, with feature names ``{keypoint}_x, _y, _z``.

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
            values = flat_to_multiview(flat, names, clean=False)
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
        out = _triangulate(
            values,
            self.cameras_,
            likelihood_threshold=self.likelihood_threshold,
            min_cameras=self.min_cameras,
            solver=self.solver,
            refine=self.refine,
            loss=self.loss,
            f_scale=self.f_scale,
            max_iter=self.max_iter,
            report=report,
            n_jobs=self.n_jobs,
            # validate_data and check_multiview reject inf.
            check_inf=False,
        )
        out.cameras_without_detections = _warn_no_detections(out, self.camera_names_)
        out.cameras = list(self.camera_names_)
        out.keypoints = list(kps)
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
            In mm, columns ``[kp_x, kp_y, kp_z, ...]`` keypoint-major; NaN where a keypoint
            had fewer than ``min_cameras`` reliable views.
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
