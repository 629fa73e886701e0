"""The camera model of the package: a stack of cameras on camera-major blocks.

OpenCV's pinhole camera with its 5-coefficient distortion (``k1, k2, p1, p2, k3``) is written
here once: :func:`distort` is the polynomial, :func:`undistort_normalized` its inverse by Newton's
method with the polynomial's Jacobian, and :class:`CameraStack` applies ``[R | t]``, the
distortion and ``K`` to ``(n_cameras, n_points)`` blocks, each camera's constants a ``(n_cameras,
1)`` column, so that every operation is one numpy call over all cameras.  A
:class:`~sklift.cameras.Camera` is the one-camera stack; the DLT, the orthogonal method (through
the floor homography), the bundle adjustment and the floor homography all project and undistort
through this module.

Every operation writes into named scratch arrays (:class:`Scratch`): on blocks of ~10^5 values
a fresh temporary for each of the ~50 operations of an iteration costs more than the arithmetic.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = []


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


def undistort_normalized(xd, yd, dist, *, tol=1e-8, max_iter=20, work=None, coarse=None):
    """Invert OpenCV's distortion on normalized image coordinates by Newton's method.

    Solves ``distort(x, y) = (xd, yd)`` for all points at once. The coefficients may be
    scalars or arrays that broadcast against the points, so that several cameras are solved
    together: ``xd`` of shape ``(n_cameras, n)`` with ``dist`` of shape ``(5, n_cameras, 1)``.
    Every operation writes into scratch arrays, since a fresh temporary for each of the ~50
    operations of an iteration can cost more than the arithmetic.

    Parameters
    ----------
    xd, yd : ndarray of float64
        Distorted normalized coordinates of one shape, finite (callers mask NaN).
    dist : array-like of shape (5, ...)
        ``k1, k2, p1, p2, k3``, each a scalar or an array that broadcasts against ``xd``.
    tol : float, default=1e-8
        Newton converges quadratically: once the largest step is below ``tol`` the remaining
        error is of order ``tol**2`` times the curvature of the distortion (about 1 for real
        lenses).
    max_iter : int, default=20
        Most iterations.
    work : list of 14 ndarray, default=None
        Scratch arrays of ``xd``'s shape and dtype; the first two become ``x, y``.
    coarse : list of 16 ndarray of float32, default=None
        Scratch arrays of ``xd``'s shape: the iterations run in float32, at twice the speed,
        until the step is below 3e-4, which leaves them within about 1e-7 of the solution
        (float32's own precision). One step in float64 with the last float32 Jacobian
        (taken at most 3e-4 away) then leaves an error of about 1e-7 times 3e-4; that step is
        accepted when it is below ``tol`` and its product with the last float32 step below
        1e-10, and full float64 iterations follow otherwise.

    Returns
    -------
    x, y : ndarray
        Undistorted normalized coordinates (``work[0]``, ``work[1]`` when given).
    """
    if work is None:
        work = [np.empty_like(xd) for _ in range(14)]
    x, y = work[0], work[1]
    coef64 = distortion_coefficients(dist, np.float64)
    if coarse is not None:
        x32, y32, xd32, yd32 = coarse[:4]
        np.copyto(xd32, xd, casting="same_kind")
        np.copyto(yd32, yd, casting="same_kind")
        np.copyto(x32, xd32)
        np.copyto(y32, yd32)
        coef32 = distortion_coefficients(dist, np.float32)
        last = _newton(x32, y32, xd32, yd32, coef32, coarse[4:], 3e-4, max_iter)
        np.copyto(x, x32)
        np.copyto(y, y32)
        # One chord step in float64 with the last float32 Jacobian, taken at most `last` from
        # the root: its error is about the step times `last`. Newton goes on if that is large.
        step = _chord(x, y, xd, yd, coef64, coarse[4:], work[2:])
        if step < tol and step * last < 1e-10:
            return x, y
    else:
        np.copyto(x, xd)
        np.copyto(y, yd)
    _newton(x, y, xd, yd, coef64, work[2:], tol, max_iter)
    return x, y


def _max_abs(a, b):
    """``max(|a|, |b|)`` over all entries, by four reductions and no temporaries."""
    step = np.max([a.max(initial=0), -a.min(initial=0), b.max(initial=0), -b.min(initial=0)])
    if step != step:  # NaN: a singular Jacobian somewhere; judge the other points
        step = np.nanmax(np.abs(a) + np.abs(b), initial=0.0)
    return float(step)


def distortion_terms(x, y, coefficients, work, jacobian=False):
    """OpenCV's distortion at normalized ``(x, y)``, written into scratch arrays.

    The map is ``(x, y) g + r^2 (p2, p1)`` with ``g = radial + 2 p1 y + 2 p2 x``: this leaves
    ``x^2, y^2, r^2, g`` in ``work[0], work[1], work[3], work[4]`` and, if ``jacobian``, the
    symmetric Jacobian ``[[a, b], [b, d]]`` in ``work[8], work[9], work[10]`` (``a = g + x^2
    dr + 4 p2 x``, ``d = g + y^2 dr + 4 p1 y``, ``b = x y dr + 2 p1 x + 2 p2 y``, ``dr = 2 d
    radial / d r^2`` in ``work[5]``, ``x y`` in ``work[2]``). ``work[11]`` is scratch.

    Parameters
    ----------
    x, y : ndarray
        Undistorted normalized coordinates.
    coefficients : tuple
        :func:`distortion_coefficients` of the distortion, in the dtype of ``x``.
    work : list of 12 ndarray
        Scratch arrays of ``x``'s shape and dtype.
    jacobian : bool, default=False
        Whether to compute the Jacobian too.

    Returns
    -------
    g : ndarray
        ``work[4]``.
    """
    k1, k2, k3, p1, p2, dk1, dk2, dk3, tp1, tp2, fp1, fp2 = coefficients
    xx, yy, xy, r2, g, dr, _, _, a, b, d, t = work
    mul = np.multiply
    mul(x, x, out=xx)
    mul(y, y, out=yy)
    np.add(xx, yy, out=r2)
    # g = 1 + r2 (k1 + r2 (k2 + r2 k3)) + 2 p1 y + 2 p2 x
    mul(k3, r2, out=g)
    g += k2
    g *= r2
    g += k1
    g *= r2
    g += 1
    mul(tp1, y, out=t)
    g += t
    mul(tp2, x, out=t)
    g += t
    if jacobian:
        mul(x, y, out=xy)
        # dr = 2 k1 + r2 (4 k2 + 6 k3 r2)
        mul(dk3, r2, out=dr)
        dr += dk2
        dr *= r2
        dr += dk1
        mul(xx, dr, out=a)
        a += g
        mul(fp2, x, out=t)
        a += t
        mul(yy, dr, out=d)
        d += g
        mul(fp1, y, out=t)
        d += t
        mul(xy, dr, out=b)
        mul(tp1, x, out=t)
        b += t
        mul(tp2, y, out=t)
        b += t
    return g


def distort(x, y, coefficients, work, jacobian=False):
    """OpenCV's distortion of undistorted normalized ``(x, y)``: the model's one polynomial.

    ``(x, y) g + r^2 (p2, p1)`` (:func:`distortion_terms`), written into ``work[6]``,
    ``work[7]``; with ``jacobian`` the Jacobian of :func:`distortion_terms` is left in
    ``work`` too.

    Parameters
    ----------
    x, y : ndarray
        Undistorted normalized coordinates.
    coefficients : tuple
        :func:`distortion_coefficients`, broadcasting against ``x``.
    work : list of 12 ndarray
        Scratch arrays of ``x``'s shape and dtype.
    jacobian : bool, default=False
        Whether to leave the Jacobian in ``work``.

    Returns
    -------
    xd, yd : ndarray
        ``work[6]``, ``work[7]``: the distorted normalized coordinates.
    """
    p1, p2 = coefficients[3], coefficients[4]
    r2, xd, yd, t = work[3], work[6], work[7], work[11]
    g = distortion_terms(x, y, coefficients, work, jacobian)
    np.multiply(x, g, out=xd)
    np.multiply(p2, r2, out=t)
    xd += t
    np.multiply(y, g, out=yd)
    np.multiply(p1, r2, out=t)
    yd += t
    return xd, yd


def _residual(x, y, xd, yd, coefficients, work, jacobian=False):
    """The residual ``distort(x, y) - (xd, yd)``, into ``work[6], work[7]``.

    The terms of :func:`distortion_terms` are left in ``work`` as it says.
    """
    fx, fy = distort(x, y, coefficients, work, jacobian)
    fx -= xd
    fy -= yd
    return fx, fy


def _chord(x, y, xd, yd, coefficients, coarse_work, work):
    """A Newton step on float64 ``x, y`` with the Jacobian left in float32 ``coarse_work``."""
    fx, fy = _residual(x, y, xd, yd, coefficients, work)
    a32, b32, d32, det32 = coarse_work[8], coarse_work[9], coarse_work[10], coarse_work[5]
    with np.errstate(divide="ignore", invalid="ignore"):
        a32 /= det32
        b32 /= det32
        d32 /= det32
    ia, ib, id_, t = work[8], work[9], work[10], work[11]
    np.copyto(ia, a32)
    np.copyto(ib, b32)
    np.copyto(id_, d32)
    dx, dy = work[0], work[1]
    np.multiply(id_, fx, out=dx)
    np.multiply(ib, fy, out=t)
    dx -= t
    np.multiply(ia, fy, out=dy)
    np.multiply(ib, fx, out=t)
    dy -= t
    x -= dx
    y -= dy
    return _max_abs(dx, dy)


def distortion_coefficients(dist, dtype):
    """The constants of :func:`distortion_terms`, computed once, in ``dtype``.

    Parameters
    ----------
    dist : array-like of shape (5, ...)
        ``k1, k2, p1, p2, k3``, each a scalar or an array (per-camera columns).
    dtype : numpy dtype
        float32 or float64, that of the points they will meet.

    Returns
    -------
    coefficients : tuple of ndarray
        ``k1, k2, k3, p1, p2`` and ``2 k1, 4 k2, 6 k3, 2 p1, 2 p2, 4 p1, 4 p2``.
    """
    k1, k2, p1, p2, k3 = (np.asarray(k, dtype=np.float64) for k in dist)
    coef = (k1, k2, k3, p1, p2, 2 * k1, 4 * k2, 6 * k3, 2 * p1, 2 * p2, 4 * p1, 4 * p2)
    return tuple(c.astype(dtype) for c in coef)


def _newton(x, y, xd, yd, coefficients, work, tol, max_iter):
    """Newton iterations on ``x, y`` in place until the largest step is below ``tol``.

    Returns the last step. The last Jacobian ``[[a, b], [b, d]]`` and its determinant are
    left in ``work[8], work[9], work[10]`` and ``work[5]``.
    """
    g, dr, fx, fy, a, b, d, t = work[4:]
    mul = np.multiply
    step = np.inf
    for _ in range(max_iter):
        _residual(x, y, xd, yd, coefficients, work, jacobian=True)
        # Step (dx, dy) = J^-1 f into (g, t); det into dr; a, b, d are kept.
        with np.errstate(divide="ignore", invalid="ignore"):
            mul(a, d, out=dr)
            mul(b, b, out=t)
            dr -= t
            mul(d, fx, out=g)
            mul(b, fy, out=t)
            g -= t
            g /= dr
            mul(a, fy, out=t)
            mul(b, fx, out=fx)
            t -= fx
            t /= dr
        x -= g
        y -= t
        step = _max_abs(g, t)
        if not step > tol:
            break
    return step


class _Arrays:
    """:class:`Scratch`'s interface over fresh arrays, one per name, for a single call."""

    def __init__(self):
        self._arrays = {}

    def get(self, name, shape, dtype=np.float64):
        a = self._arrays.get(name)
        if a is None or a.shape != shape or a.dtype != dtype:
            a = self._arrays[name] = np.empty(shape, dtype)
        return a


# --------------------------------------------------------------------------------------------
# The stack of cameras
# --------------------------------------------------------------------------------------------


def projection_slots(n):
    """Scratch slots of :meth:`CameraStack.project` for blocks of ``n`` views.

    ``pxc`` (camera-frame points, ``3 n``) and ``p0`` ... ``p11`` (the distortion's terms).
    """
    slots = {"pxc": (3 * n, np.float64)}
    slots.update({f"p{i}": (n, np.float64) for i in range(12)})
    return slots


def normalization_slots(n):
    """Scratch slots of :meth:`CameraStack.normalize` for blocks of ``n`` views.

    ``xd``, ``yd``, ``tmp`` (the distorted normalized points), ``newton2`` ... ``newton13``
    (float64 Newton iterations) and ``coarse0`` ... ``coarse15`` (the float32 ones).
    """
    slots = {name: (n, np.float64) for name in ("xd", "yd", "tmp")}
    slots.update({f"newton{i}": (n, np.float64) for i in range(2, 14)})
    slots.update({f"coarse{i}": (n, np.float32) for i in range(16)})
    return slots


def pixels(x, y, coefficients, intrinsics, work):
    """Pixels of undistorted normalized points: the distortion, then ``K``.

    Parameters
    ----------
    x, y : ndarray
        Undistorted normalized image coordinates (``X / Z``, ``Y / Z`` in the camera frame).
    coefficients : tuple
        :func:`distortion_coefficients` of the distortion, broadcasting against ``x``.
    intrinsics : tuple of 5 (fx, fy, cx, cy, skew)
        ``K``'s entries, each a scalar or an array broadcasting against ``x`` (``skew``
        may be None for none).
    work : list of 12 ndarray
        Scratch arrays of ``x``'s shape (:func:`distortion_terms`).

    Returns
    -------
    u, v : ndarray
        ``work[6]``, ``work[7]``.
    """
    fx, fy, cx, cy, skew = intrinsics
    u, v = distort(x, y, coefficients, work)
    if skew is not None:
        t = work[11]
        np.multiply(skew, v, out=t)
    u *= fx
    if skew is not None:
        u += t
    u += cx
    v *= fy
    v += cy
    return u, v


class CameraStack:
    """The constants of ``n_cameras`` cameras as ``(n_cameras, 1)`` columns.

    Projection and normalisation of camera-major ``(n_cameras, n)`` blocks: row ``c`` holds
    ``n`` points seen by camera ``c``.  Scratch is a :class:`Scratch` with the slots of
    :func:`projection_slots` and :func:`normalization_slots`; without one, the methods
    allocate their own.

    Parameters
    ----------
    cameras : sequence of Camera
        The cameras, in the order of the blocks' rows.
    """

    def __init__(self, cameras):
        K = np.stack([c.K for c in cameras])
        self.n_cameras = len(cameras)
        # One camera's constants are scalars: numpy's scalar loops beat broadcasting a (1, 1)
        # column by about a fifth (Camera.normalize, benchmarks/bench_projection.py).
        shape = () if self.n_cameras == 1 else (self.n_cameras, 1)
        self.fx = K[:, 0, 0].reshape(shape)
        self.fy = K[:, 1, 1].reshape(shape)
        self.cx = K[:, 0, 2].reshape(shape)
        self.cy = K[:, 1, 2].reshape(shape)
        self.s = K[:, 0, 1].reshape(shape)
        self.ifx = 1.0 / self.fx
        self.ify = 1.0 / self.fy
        self.has_skew = bool(np.any(self.s != 0))
        # Pixels per normalized unit, squared: a residual in the undistorted normalized image
        # times this is px^2, up to the lens distortion's local scale.
        self.f2 = self.fx * self.fy
        self.dist = np.stack([c.dist for c in cameras]).T.reshape((5, *shape))  # (5, C, 1)
        # [R | t] rows ordered coordinate-major: all cameras' x rows, then y, then z.
        Rt = np.stack([np.hstack([c.R, c.t[:, None]]) for c in cameras])  # (C, 3, 4)
        self.Rt = np.ascontiguousarray(Rt.transpose(1, 0, 2).reshape(-1, 4))
        self.has_distortion = bool(np.any(self.dist != 0))
        self.coefficients = distortion_coefficients(self.dist, np.float64)

    @property
    def intrinsics(self):
        """``(fx, fy, cx, cy, skew)`` columns for :func:`pixels` (``skew`` None if all 0)."""
        return self.fx, self.fy, self.cx, self.cy, (self.s if self.has_skew else None)

    @staticmethod
    def _scratch(scratch):
        # One call on its own (a Camera's) takes fresh arrays: malloc recycles arrays of a few
        # MB without new pages, which one large arena, mapped afresh each call, would need.
        return _Arrays() if scratch is None else scratch

    def project(self, X, scratch=None):
        """Pixels ``u, v`` (C, m) of world points ``X`` (3, m) in every camera, with distortion.

        Both are scratch arrays (``p6``, ``p7``); NaN or inf where ``X`` is NaN or in a
        camera's focal plane.
        """
        scratch = self._scratch(scratch)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            n_cams, m = self.n_cameras, X.shape[1]
            xc = scratch.get("pxc", (3 * n_cams, m))
            np.matmul(self.Rt[:, :3], X, out=xc)
            xc += self.Rt[:, 3:]
            x, y, z = xc[:n_cams], xc[n_cams : 2 * n_cams], xc[2 * n_cams :]
            np.divide(x, z, out=x)
            np.divide(y, z, out=y)
            return self.pixels(x, y, scratch)

    def pixels(self, x, y, scratch=None):
        """Pixels ``u, v`` (C, m) of undistorted normalized points ``x, y`` (C, m).

        Scratch arrays ``p6``, ``p7``; NaN stays NaN.
        """
        scratch = self._scratch(scratch)
        work = [scratch.get(f"p{i}", x.shape) for i in range(12)]
        with np.errstate(invalid="ignore", over="ignore"):
            return pixels(x, y, self.coefficients, self.intrinsics, work)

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

    def ideal_normalized(self, u, v, xd, yd, scratch=None):
        """``K^-1`` of pixels ``u, v`` (C, n), written into ``xd, yd``: no undistortion."""
        np.subtract(v, self.cy, out=yd)
        yd *= self.ify
        np.subtract(u, self.cx, out=xd)
        if self.has_skew:
            scratch = self._scratch(scratch)
            tmp = scratch.get("tmp", u.shape)
            np.multiply(self.s, yd, out=tmp)
            xd -= tmp
        xd *= self.ifx
        return xd, yd

    def ideal_pixels(self, x, y, u, v):
        """``K`` of normalized points ``x, y`` (C, n), written into ``u, v``: no distortion."""
        np.multiply(self.fx, x, out=u)
        if self.has_skew:
            u += self.s * y
        u += self.cx
        np.multiply(self.fy, y, out=v)
        v += self.cy
        return u, v

    def normalize(self, u, v, scratch=None, x=None, y=None, missing=None, *, precise=False):
        """Undistorted normalized coordinates of pixels ``u, v`` (C, n), written into ``x, y``.

        Views in the mask ``missing`` (NaN pixels) come back as the principal point (0, 0);
        NaN views must be in it.  The Newton iterations start in float32 and end within 1e-7
        px, or with ``precise`` run in float64 to a step of 1e-8 (normalized).
        """
        shape = u.shape
        scratch = self._scratch(scratch)
        x = np.empty(shape) if x is None else x
        y = np.empty(shape) if y is None else y
        xd, yd = (
            (scratch.get("xd", shape), scratch.get("yd", shape)) if self.has_distortion else (x, y)
        )
        self.ideal_normalized(u, v, xd, yd, scratch)
        if missing is not None:
            xd[missing] = 0.0
            yd[missing] = 0.0
        if not self.has_distortion:
            return x, y
        work = [x, y] + [scratch.get(f"newton{i}", shape) for i in range(2, 14)]
        if precise:
            return undistort_normalized(xd, yd, self.dist, work=work)
        coarse = [scratch.get(f"coarse{i}", shape, np.float32) for i in range(16)]
        # tol=1e-5 after a float32 start: errors near 1e-10 (normalized), 1e-7 px.
        return undistort_normalized(xd, yd, self.dist, tol=1e-5, work=work, coarse=coarse)
