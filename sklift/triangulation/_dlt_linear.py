"""The DLT's linear core: camera constants, undistortion, normal equations and their solution.

Everything works on camera-major blocks: an array ``(n_cameras, n)`` holds one value per view
of ``n`` points, each camera's views contiguous, so that a camera's constants are ``(n_cameras,
1)`` columns and every operation is one numpy call over the whole block. ``xyq`` is the block's
undistorted normalized image points stacked as ``(3 n_cameras, n)``: all ``x``, all ``y``, then
``q = x^2 + y^2``. Points are solved in a normalized world frame in which the cameras sit at
unit distance from their centroid (``(X - c0) / s``).
"""

from __future__ import annotations

import math

import numpy as np

from sklift.cameras._camera import (
    distortion_coefficients,
    distortion_terms,
    undistort_normalized,
)

__all__ = []

_DEGENERATE_TOL = 1e-10


def world_normalization(cameras):
    """Centre and scale of a world frame in which the cameras sit at unit distance."""
    centers = np.stack([c.center for c in cameras])
    c0 = centers.mean(axis=0)
    s = np.sqrt(np.mean(np.sum((centers - c0) ** 2, axis=1)))
    return c0, s


def normalized_projections(cameras, c0, s):
    """``[R | (R c0 + t) / s]`` per camera, (C, 3, 4): projection of ``(X - c0) / s``."""
    return np.stack([np.hstack([c.R, ((c.R @ c0 + c.t) / s)[:, None]]) for c in cameras])


def normal_basis(P, full):
    """Basis that turns per-view coefficients into the DLT normal matrices by one product.

    Camera ``c`` adds the rows ``a = x P2 - P0`` and ``b = y P2 - P1`` (``Pi`` its rows), so
    ``a a^T + b b^T = (P0 P0^T + P1 P1^T) - x (P0 P2^T + P2 P0^T) - y (P1 P2^T + P2 P1^T)
    + (x^2 + y^2) P2 P2^T``: with the coefficients ``W * [1, x, y, x^2 + y^2]`` of every camera
    in one column, ``basis.T @ coef`` gives every point's normal matrix ``sum_c W_c A_c^T A_c``
    with a single matrix product. Returns ``(4 C, 16)``, or with ``full=False`` ``(4 C, 9)``: the
    upper triangle of ``M[:3, :3]`` (00, 01, 02, 11, 12, 22) and ``M[:3, 3]``, what the
    inhomogeneous solve needs.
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
    return np.ascontiguousarray(basis[:, [0, 1, 2, 5, 6, 10, 3, 7, 11]])


def normal_entries(xyq, coef, basis, out):
    """Normal-matrix entries ``(m, n)`` of every point, for the view weights in ``coef[:C]``.

    ``coef`` (4 C, n) is scratch whose first ``C`` rows hold the weights ``W``; its other rows
    get ``W x, W y, W q``. ``out`` (m, n) receives the entries (``m``, 9 or 16, is the number of
    columns of ``basis``).
    """
    n_cams, n = xyq.shape[0] // 3, xyq.shape[1]
    W = coef[:n_cams]
    np.multiply(xyq.reshape(3, n_cams, n), W, out=coef[n_cams:].reshape(3, n_cams, n))
    return np.matmul(basis.T, coef, out=out)


def solve_sym3(entries, out, singular, work):
    """Solve ``H x = -g`` for symmetric 3x3 ``H``, in closed form for every column at once.

    ``entries`` (9, n) holds the rows ``H00, H01, H02, H11, H12, H22, g0, g1, g2``; writes the
    solutions into ``out`` (3, n) and a mask of (numerically) singular ``H`` into ``singular``
    (n,); ``work`` (8, n) is scratch and ``entries`` is left as it was.
    """
    a, b, c, d, e, f, g0, g1, g2 = entries
    caa, cab, cac, cbb, cbc, ccc, det, t = work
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


def linear_start(xyq, W, basis, basis_full, solver, scratch, out):
    """Weighted DLT of one block, in the normalized world frame.

    ``xyq`` (3 C, n) and weights ``W`` (C, n) (zero for unused views, whose ``x, y`` must be
    finite); the points go into ``out`` (3, n). Returns ``out`` and a degenerate mask (n,).
    ``solver="linear"`` fixes the homogeneous coordinate to 1 and solves the 3x3 normal
    equations in closed form; ``"eigh"`` / ``"svd"`` take the smallest eigenvector of the 4x4
    ``A^T A`` (the textbook homogeneous DLT).
    """
    n_cams, n = W.shape
    get = scratch.get
    coef = get("coef", (4 * n_cams, n))
    np.copyto(coef[:n_cams], W)
    if solver != "linear":
        M = normal_entries(xyq, coef, basis_full, get("entries16", (16, n))).T.reshape(-1, 4, 4)
        # Scale the matrix so that the eigenvalue tolerance is relative.
        scale = np.trace(M, axis1=1, axis2=2)
        M = M / np.where(scale > 0, scale, 1.0)[:, None, None]
        X, degenerate = _solve_homogeneous(M, solver)
        np.copyto(out, X.T)
        return out, degenerate
    entries = normal_entries(xyq, coef, basis, get("entries", (9, n)))
    return solve_sym3(entries, out, get("degenerate", (n,), bool), get("solve", (8, n)))


class Scratch:
    """Named scratch arrays carved out of one allocation, reused by every block of a task.

    numpy makes a new array for each operation. On blocks of ~10^5 values those arrays are
    too large for malloc to recycle, and fresh pages for the ~150 operations of a block cost
    more than the arithmetic; one large allocation is cheap (numpy asks for huge pages). Each
    slot has the size of the first (largest) block; later blocks use its leading part.
    ``phases`` are groups of slots that are never live at the same time as another group's:
    they share one region, which keeps the block's memory (and cache) footprint small.
    ``n_points`` is the most points a block may have.
    """

    _MAX_VIEWS = 512  # views kept for reuse; the robust stage asks for many smaller shapes

    def __init__(self, slots, phases=(), n_points=None):
        self.n_points = n_points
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
            if len(self._views) >= self._MAX_VIEWS:
                self._views.clear()
            self._views[key] = view
        return view


def block_scratch(n_cams, n):
    """Scratch for blocks of up to ``n`` points seen by ``n_cams`` cameras.

    Three groups: what lives through the whole block (pixels, weights, ``xyq``, the points
    and the report), the undistortion's arrays (dead once the pixels are undistorted) and the
    solver's (linear start, robust iterations, projections), which share one region.
    """
    cn = n_cams * n
    main = {name: (cn, np.float64) for name in ("u", "v", "w", "w2")}
    main.update({"xyq": (3 * cn, np.float64), "X": (4 * n, np.float64)})
    main["xy32"] = (2 * cn, np.float32)
    for name in ("ok_views", "spare", "missing", "used"):
        main[name] = (cn, np.bool_)
    for name in ("bad", "active"):
        main[name] = (n, np.bool_)
    undistort = {name: (cn, np.float64) for name in ("lik", "xd", "yd", "tmp")}
    undistort.update({f"newton{i}": (cn, np.float64) for i in range(2, 14)})
    undistort.update({f"coarse{i}": (cn, np.float32) for i in range(16)})
    solve = {"coef": (4 * cn, np.float64), "entries16": (16 * n, np.float64)}
    solve.update({"entries": (9 * n, np.float64), "solve": (8 * n, np.float64)})
    solve.update({"degenerate": (n, np.bool_), "singular": (n, np.bool_)})
    solve.update({"proj": (3 * cn, np.float64), "Xnew": (3 * n, np.float64)})
    solve.update({name: (cn, np.float64) for name in ("iz", "res")})
    solve.update({"step": (3 * n, np.float64), "step2": (n, np.float64)})
    solve.update({f"p{i}": (cn, np.float64) for i in range(12)})
    solve.update({"pxc": (3 * cn, np.float64), "behind": (cn, np.bool_)})
    solve.update({"proj32": (3 * cn, np.float32), "res32": (cn, np.float32)})
    return Scratch(main, [undistort, solve], n_points=n)


class Views:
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
        # Pixels per normalized unit, squared: a residual in the undistorted normalized image
        # times this is px^2, up to the lens distortion's local scale.
        self.f2 = self.fx * self.fy
        self.dist = np.stack([c.dist for c in cameras]).T[:, :, None]  # (5, C, 1)
        # [R | t] rows ordered coordinate-major: all cameras' x rows, then y, then z.
        Rt = np.stack([np.hstack([c.R, c.t[:, None]]) for c in cameras])  # (C, 3, 4)
        self.Rt = np.ascontiguousarray(Rt.transpose(1, 0, 2).reshape(-1, 4))
        self.has_distortion = bool(np.any(self.dist != 0))
        self.coefficients = distortion_coefficients(self.dist, np.float64)

    def project(self, X, scratch):
        """Pixels ``u, v`` (C, m) of world points ``X`` (3, m) in every camera, with distortion.

        Both are scratch arrays (``p6``, ``p7``); NaN or inf where ``X`` is NaN or in a
        camera's focal plane.
        """
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            return self._project(X, scratch)

    def _project(self, X, scratch):
        n_cams, m = self.fx.shape[0], X.shape[1]
        xc = scratch.get("pxc", (3 * n_cams, m))
        np.matmul(self.Rt[:, :3], X, out=xc)
        xc += self.Rt[:, 3:]
        x, y, z = xc[:n_cams], xc[n_cams : 2 * n_cams], xc[2 * n_cams :]
        np.divide(x, z, out=x)
        np.divide(y, z, out=y)
        work = [scratch.get(f"p{i}", (n_cams, m)) for i in range(12)]
        g = distortion_terms(x, y, self.coefficients, work)
        r2, t = work[3], work[11]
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
        return u, v

    def reprojection_error(self, X, u, v, used, scratch, out):
        """Mean px distance over the used views between projections and detections.

        ``X`` (3, n) world points, ``u, v`` (C, n) detections and ``used`` (C, n) the views
        that count; writes into ``out`` (n,): NaN where no view is used or the point is NaN.
        """
        pu, pv = self.project(X, scratch)
        pu -= u
        pv -= v
        # (np.hypot is ten times slower.)
        pu *= pu
        pv *= pv
        pu += pv
        np.sqrt(pu, out=pu)
        count = np.sum(used, axis=0)
        pu[~used] = 0.0
        total = np.sum(pu, axis=0)
        with np.errstate(divide="ignore", invalid="ignore"):
            np.divide(total, count, out=out)
        out[count == 0] = np.nan

    def normalize(self, u, v, scratch, x, y, missing=None):
        """Undistorted normalized coordinates of pixels ``u, v`` (C, n), written into ``x, y``.

        Views in the mask ``missing`` (NaN pixels) come back as the principal point (0, 0).
        """
        shape = u.shape
        xd, yd = (
            (scratch.get("xd", shape), scratch.get("yd", shape)) if self.has_distortion else (x, y)
        )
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
            return x, y
        work = [x, y] + [scratch.get(f"newton{i}", shape) for i in range(2, 14)]
        coarse = [scratch.get(f"coarse{i}", shape, np.float32) for i in range(16)]
        # tol=1e-5 after a float32 start: errors near 1e-10 (normalized), 1e-7 px.
        return undistort_normalized(xd, yd, self.dist, tol=1e-5, work=work, coarse=coarse)
