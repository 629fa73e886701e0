"""The pinhole camera with OpenCV's distortion model."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = ["Camera"]


def _frozen(a, shape, name, dtype=float):
    arr = np.array(a, dtype=dtype, copy=True)
    if arr.shape != shape:
        raise ValueError(f"Camera {name} must have shape {shape}, got {arr.shape}.")
    if not np.isfinite(arr).all():
        raise ValueError(f"Camera {name} contains NaN or inf: {arr.tolist()}.")
    arr.setflags(write=False)
    return arr


class Camera:
    """A calibrated camera in OpenCV's convention.

    A world point ``X`` (mm) maps to camera coordinates ``x_cam = R @ X + t``, is divided by its
    depth, distorted with ``dist = (k1, k2, p1, p2, k3)`` and mapped to pixels by ``K``.
    Cameras are immutable: their arrays are read-only copies.

    Parameters
    ----------
    name : str
        Camera name, as in the detections (``"bottom"``, ``"side1"``).
    K : array-like of shape (3, 3)
        Intrinsic matrix ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]``.
    dist : array-like of shape (5,) or None
        Distortion ``(k1, k2, p1, p2, k3)``; fewer coefficients are padded with zeros.
    R : array-like of shape (3, 3) or (3,)
        World-to-camera rotation matrix, or a Rodrigues vector.
    t : array-like of shape (3,)
        World-to-camera translation in mm.
    size : tuple of int (width, height), default=None
        Image size in px.

    Attributes
    ----------
    center : ndarray of shape (3,)
        The camera's optical centre in world coordinates, ``-R.T @ t``.
    rvec : ndarray of shape (3,)
        Rodrigues vector of ``R``.
    P : ndarray of shape (3, 4)
        Projection matrix ``K @ [R | t]`` (no distortion).

    Examples
    --------
    >>> import numpy as np
    >>> from sklift.cameras import Camera
    >>> cam = Camera("front", K=[[1000, 0, 320], [0, 1000, 240], [0, 0, 1]], dist=None,
    ...              R=np.eye(3), t=[0, 0, 500])
    >>> cam.project([[0.0, 0.0, 0.0], [50.0, 0.0, 0.0]])
    array([[320., 240.],
           [420., 240.]])
    """

    __slots__ = ("name", "K", "dist", "R", "t", "size")

    def __init__(self, name, K, dist, R, t, size=None):
        R = np.asarray(R, dtype=float)
        if R.shape == (3,) or R.shape == (3, 1):
            R = Rotation.from_rotvec(R.reshape(3)).as_matrix()
        R = _frozen(R, (3, 3), "R")
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise ValueError(f"Camera R must be a rotation matrix (orthonormal, det +1), got {R}.")
        dist = np.zeros(5) if dist is None else np.ravel(np.asarray(dist, dtype=float))
        if dist.size > 5:
            if np.any(dist[5:] != 0):
                raise ValueError(
                    "Only OpenCV's 5-coefficient model (k1, k2, p1, p2, k3) is supported; got "
                    f"{dist.size} coefficients with non-zero entries beyond the fifth."
                )
            dist = dist[:5]
        if dist.size not in (0, 4, 5):  # OpenCV's lengths: (k1, k2, p1, p2[, k3[, ...]])
            raise ValueError(
                f"Camera {name!r}: dist must hold OpenCV's 4 or 5 coefficients (k1, k2, p1, p2"
                f"[, k3]), got {dist.size}: {dist.tolist()}."
            )
        dist = np.pad(dist, (0, 5 - dist.size))
        K = _frozen(K, (3, 3), "K")
        if K[2, 0] != 0 or K[2, 1] != 0 or K[2, 2] != 1 or K[1, 0] != 0:
            raise ValueError(f"Camera K must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]], got {K}.")
        if not (K[0, 0] > 0 and K[1, 1] > 0):  # NaN fails too
            raise ValueError(
                f"Camera {name!r}: the focal lengths fx = K[0, 0] and fy = K[1, 1] must be "
                f"positive (px), got fx={K[0, 0]:g}, fy={K[1, 1]:g}."
            )
        object.__setattr__(self, "name", str(name))
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "dist", _frozen(dist, (5,), "dist"))
        object.__setattr__(self, "R", R)
        object.__setattr__(self, "t", _frozen(np.ravel(t), (3,), "t"))
        object.__setattr__(self, "size", None if size is None else tuple(int(s) for s in size))

    def __setattr__(self, key, value):
        raise AttributeError("Camera is immutable; use Camera.replace(...) for a changed copy.")

    def __repr__(self):
        f = self.K[0, 0], self.K[1, 1]
        c = np.round(self.center, 1).tolist()
        return (
            f"Camera(name={self.name!r}, f=({f[0]:.1f}, {f[1]:.1f}), center={c}, size={self.size})"
        )

    def __eq__(self, other):
        if not isinstance(other, Camera):
            return NotImplemented
        return (
            self.name == other.name
            and self.size == other.size
            and all(
                np.array_equal(getattr(self, a), getattr(other, a)) for a in ["K", "dist", "R", "t"]
            )
        )

    def __hash__(self):
        return hash((self.name, self.K.tobytes(), self.R.tobytes(), self.t.tobytes()))

    def __reduce__(self):
        return (Camera, (self.name, self.K, self.dist, self.R, self.t, self.size))

    def replace(self, **changes):
        """Return a copy with some of ``name, K, dist, R, t, size`` replaced.

        Parameters
        ----------
        **changes
            New values of any of ``name, K, dist, R, t, size``.

        Returns
        -------
        camera : Camera
            A new camera; this one is unchanged.

        Examples
        --------
        >>> import numpy as np
        >>> from sklift.cameras import Camera
        >>> cam = Camera("c", np.eye(3), None, np.eye(3), [0, 0, 500])
        >>> cam.replace(size=(640, 480)).size
        (640, 480)
        """
        kw = {a: getattr(self, a) for a in self.__slots__}
        unknown = set(changes) - set(kw)
        if unknown:
            raise TypeError(f"Unknown Camera field(s) {sorted(unknown)}; use {list(kw)}.")
        kw.update(changes)
        return Camera(**kw)

    @property
    def center(self):
        """Optical centre in world coordinates, shape (3,)."""
        return -self.R.T @ self.t

    @property
    def rvec(self):
        """Rodrigues vector of ``R``, shape (3,)."""
        return Rotation.from_matrix(np.asarray(self.R)).as_rotvec()

    @property
    def P(self):
        """Projection matrix ``K @ [R | t]``, shape (3, 4)."""
        return self.K @ np.hstack([self.R, self.t[:, None]])

    @property
    def has_distortion(self):
        """Whether any distortion coefficient is non-zero."""
        return bool(np.any(self.dist != 0))

    @classmethod
    def from_projection_matrix(cls, name, P, size=None):
        """Build a distortion-free camera from a projection matrix ``P = K [R | t]``.

        Parameters
        ----------
        name : str
            Camera name.
        P : array-like of shape (3, 4)
            Projection matrix, any scale.
        size : tuple of int, default=None
            Image size (width, height).

        Returns
        -------
        camera : Camera
            A camera with ``dist`` all zero, ``K`` scaled so that ``K[2, 2] == 1`` with a
            positive diagonal, and ``R`` a proper rotation; it projects like ``P``.
        """
        P = np.asarray(P, dtype=float)
        if P.shape != (3, 4) or not np.isfinite(P).all():
            raise ValueError(f"P must be a finite (3, 4) projection matrix, got shape {P.shape}.")
        M = P[:, :3]
        if abs(np.linalg.det(M)) < 1e-12 * np.abs(M).max() ** 3:
            raise ValueError("P's left 3x3 block is singular: not a finite camera.")
        # Scale so that the last row of K is (0, 0, 1) and det(R) = +1 (RQ decomposition).
        K, R = _rq(M)
        signs = np.diag(np.sign(np.diag(K)))
        K, R = K @ signs, signs @ R
        scale = K[2, 2]
        t = np.linalg.solve(K, P[:, 3])
        if np.linalg.det(R) < 0:
            R, t = -R, -t
        return cls(name, K / scale, None, R, t / 1.0, size=size)

    def to_camera_frame(self, points):
        """World points in camera coordinates ``R @ X + t``.

        Parameters
        ----------
        points : array-like of shape (..., 3)
            World points in mm.

        Returns
        -------
        points : ndarray of shape (..., 3)
            In mm; the third coordinate is the depth along the optical axis.
        """
        points = _check_points(points, 3)
        return points @ self.R.T + self.t

    def project(self, points):
        """Project world points to pixels with distortion.

        Parameters
        ----------
        points : array-like of shape (..., 3)
            World points in mm; NaN rows project to NaN.

        Returns
        -------
        pixels : ndarray of shape (..., 2)
            Pixel coordinates, identical to ``cv2.projectPoints``.
        """
        xc = self.to_camera_frame(points)
        with np.errstate(divide="ignore", invalid="ignore"):
            xn = xc[..., :2] / xc[..., 2:3]
        return self._distort_normalized(xn)

    def _distort_normalized(self, xn):
        k1, k2, p1, p2, k3 = self.dist
        x, y = xn[..., 0], xn[..., 1]
        r2 = x * x + y * y
        radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        K = self.K
        u = K[0, 0] * xd + K[0, 1] * yd + K[0, 2]
        v = K[1, 1] * yd + K[1, 2]
        return np.stack([u, v], axis=-1)

    def normalize(self, pixels):
        """Undistorted normalized image coordinates ``(x / z, y / z)`` of pixels.

        Parameters
        ----------
        pixels : array-like of shape (..., 2)
            Distorted pixel coordinates; NaN stays NaN.

        Returns
        -------
        xn : ndarray of shape (..., 2)
            ``(x / z, y / z)`` of the camera-frame rays through the pixels.
        """
        pixels = _check_points(pixels, 2)
        K = self.K
        yd = (pixels[..., 1] - K[1, 2]) / K[1, 1]
        xd = (pixels[..., 0] - K[0, 2] - K[0, 1] * yd) / K[0, 0]
        if not self.has_distortion:
            return np.stack([xd, yd], axis=-1)
        finite = np.isfinite(xd) & np.isfinite(yd)
        if not finite.all():
            xd, yd = np.where(finite, xd, 0.0), np.where(finite, yd, 0.0)
        x, y = undistort_normalized(xd, yd, self.dist)
        if not finite.all():
            x[~finite] = np.nan
            y[~finite] = np.nan
        return np.stack([x, y], axis=-1)

    def undistort(self, pixels):
        """Remove lens distortion: the pixels an ideal pinhole camera with ``K`` would see.

        Parameters
        ----------
        pixels : array-like of shape (..., 2)
            Distorted pixel coordinates.

        Returns
        -------
        pixels : ndarray of shape (..., 2)
            Undistorted pixel coordinates.
        """
        xn = self.normalize(pixels)
        K = self.K
        u = K[0, 0] * xn[..., 0] + K[0, 1] * xn[..., 1] + K[0, 2]
        v = K[1, 1] * xn[..., 1] + K[1, 2]
        return np.stack([u, v], axis=-1)

    def rays(self, pixels):
        """Unit viewing directions in world coordinates through the given pixels.

        Parameters
        ----------
        pixels : array-like of shape (..., 2)
            Distorted pixel coordinates.

        Returns
        -------
        directions : ndarray of shape (..., 3)
            A point on the ray is ``center + s * direction`` for ``s > 0``.
        """
        xn = self.normalize(pixels)
        d = np.concatenate([xn, np.ones(xn.shape[:-1] + (1,))], axis=-1) @ self.R
        return d / np.linalg.norm(d, axis=-1, keepdims=True)

    def to_dict(self):
        """The camera as plain Python types (for JSON or TOML).

        Returns
        -------
        d : dict
            ``name``, ``K``, ``dist``, ``R``, ``t`` (nested lists) and ``size`` (a list or None).
        """
        return {
            "name": self.name,
            "K": self.K.tolist(),
            "dist": self.dist.tolist(),
            "R": self.R.tolist(),
            "t": self.t.tolist(),
            "size": None if self.size is None else list(self.size),
        }

    @classmethod
    def from_dict(cls, d):
        """Inverse of :meth:`to_dict`.

        Parameters
        ----------
        d : dict
            With ``name``, ``K``, ``R``, ``t`` and optionally ``dist`` and ``size``.

        Returns
        -------
        camera : Camera
            The camera the dict describes (a missing ``dist`` means no distortion, a missing
            ``size`` no image size).

        Examples
        --------
        >>> import numpy as np
        >>> from sklift.cameras import Camera
        >>> cam = Camera("c", np.eye(3), None, np.eye(3), [0, 0, 500])
        >>> Camera.from_dict(cam.to_dict()) == cam
        True
        """
        return cls(d["name"], d["K"], d.get("dist"), d["R"], d["t"], size=d.get("size"))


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


def _residual(x, y, xd, yd, coefficients, work, jacobian=False):
    """The residual ``distort(x, y) - (xd, yd)``, into ``work[6], work[7]``.

    The terms of :func:`distortion_terms` are left in ``work`` as it says.
    """
    _, _, _, p1, p2, *_ = coefficients
    r2, fx, fy, t = work[3], work[6], work[7], work[11]
    g = distortion_terms(x, y, coefficients, work, jacobian)
    np.multiply(x, g, out=fx)
    np.multiply(p2, r2, out=t)
    fx += t
    fx -= xd
    np.multiply(y, g, out=fy)
    np.multiply(p1, r2, out=t)
    fy += t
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


def _rq(M):
    # RQ decomposition through QR of the flipped transpose.
    flip = np.flipud(np.eye(3))
    Q, R = np.linalg.qr((flip @ M).T)
    K = flip @ R.T @ flip
    Rot = flip @ Q.T
    return K, Rot


def _check_points(points, n):
    points = np.asarray(points, dtype=float)
    if points.ndim == 0 or points.shape[-1] != n:
        raise ValueError(f"Expected points of shape (..., {n}), got shape {points.shape}.")
    return points
