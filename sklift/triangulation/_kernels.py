"""Compiled loops of the triangulators, where numpy's one pass per operation is the cost.

The closed-form solve of every point's 3x3 normal equations, the side cameras' test of a
bottom detection and the fills' recursions over time are a few dozen arithmetic operations per
point. As numpy operations over a block's points each of them is a pass over the block's
arrays, and the passes, not the arithmetic, set the time. With these loops and the camera
model's (:mod:`sklift.cameras._kernels`), ``DLTTriangulator.transform`` runs 2.0 times and
``OrthogonalTriangulator.transform`` 1.3 times as fast as with the numpy code they replaced
(one thread, ``python benchmarks/bench_projection.py --baseline``,
``benchmarks/results/projection.md``; the orthogonal method's stages in
``benchmarks/results/orthogonal.json``). numba compiles each loop on its first call in a
process and caches the machine code beside this file (``cache=True``).
"""

from __future__ import annotations

import numpy as np

from sklift.utils._compiled import compiled

__all__ = []

# The package's options (no GIL, numpy's float errors, a cache): sklift.utils._compiled.
_jit = compiled
_inline = compiled(inline=True)


@_inline
def _solve3(a, b, c, d, e, f, g0, g1, g2, tol):
    """``x = -H^-1 g`` for ``H = [[a, b, c], [b, d, e], [c, e, f]]``, by cofactors.

    Also whether ``H`` is singular: ``det H`` not above ``tol (trace H / 3)^3``.
    """
    caa = d * f - e * e
    cab = c * e - b * f
    cac = b * e - c * d
    cbb = a * f - c * c
    cbc = b * c - a * e
    ccc = a * d - b * b
    det = a * caa + b * cab + c * cac
    t = (a + d + f) * (1.0 / 3.0)
    singular = not (det > tol * (t * t * t))
    inv = -1.0 / det
    return (
        (caa * g0 + cab * g1 + cac * g2) * inv,
        (cab * g0 + cbb * g1 + cbc * g2) * inv,
        (cac * g0 + cbc * g1 + ccc * g2) * inv,
        singular,
    )


@_jit
def solve_sym3(entries, out, singular, tol):
    """Solve ``H x = -g`` for symmetric 3x3 ``H``, in closed form, point by point.

    Parameters
    ----------
    entries : ndarray of float64, shape (9, n)
        Rows ``H00, H01, H02, H11, H12, H22, g0, g1, g2``.
    out : ndarray of float64, shape (3, n)
        The solutions, written.
    singular : ndarray of bool, shape (n,)
        Written: True where ``det H`` is not above ``tol`` times ``(trace H / 3)^3``.
    tol : float
        Relative tolerance of the determinant.
    """
    for j in range(entries.shape[1]):
        x0, x1, x2, sing = _solve3(
            entries[0, j],
            entries[1, j],
            entries[2, j],
            entries[3, j],
            entries[4, j],
            entries[5, j],
            entries[6, j],
            entries[7, j],
            entries[8, j],
            tol,
        )
        out[0, j] = x0
        out[1, j] = x1
        out[2, j] = x2
        singular[j] = sing


@_inline
def _row_dot(row, x0, x1, x2):
    """``row @ (x0, x1, x2, 1)``: a projection row at a homogeneous point."""
    return row[0] * x0 + row[1] * x1 + row[2] * x2 + row[3]


# Codes of the losses of :func:`irls` (scipy.optimize.least_squares' names).
LOSS_CODES = {"linear": 0, "soft_l1": 1, "huber": 2, "cauchy": 3}


@_jit
def irls(P_rows, basis, zscale, X, xyq, w2, active, loss, max_iter, xtol2, tol):
    """Iteratively reweighted DLT on the robust pixel reprojection error, point by point.

    Each point of ``active`` iterates on its own: at its current value ``X`` every used view
    ``c`` (``w2 > 0``) gets the weight ``w2_c rho'(r_c^2 zscale_c) / z_c^2`` (``r_c`` its
    residual in the undistorted normalized image, ``z_c`` its depth; ``rho'`` the loss's,
    :data:`LOSS_CODES`), the weighted DLT normal equations (``basis``, term-major rows ``1, x,
    y, x^2 + y^2`` of every camera) are solved in closed form, and the solution is taken. A
    point stops once its squared step is at most ``xtol2``, after ``max_iter`` steps, or when
    its system turns singular or not finite (it keeps its last value then). A point behind a
    camera that sees it is left alone.

    Parameters
    ----------
    P_rows : ndarray of float64, shape (3 n_cameras, 4)
        Every camera's first projection row, then every second, then every third.
    basis : ndarray of float64, shape (4 n_cameras, 9)
    zscale : ndarray of float64, shape (n_cameras,)
        Squared px per normalized image unit over ``f_scale^2``.
    X : ndarray of float64, shape (4, n)
        Homogeneous normalized world points (last row 1), updated in place.
    xyq : ndarray of float64, shape (3 n_cameras, n)
    w2 : ndarray of float64, shape (n_cameras, n)
    active : ndarray of bool, shape (n,)
    loss, max_iter : int
    xtol2, tol : float
        Squared step that ends a point; the singularity tolerance of :func:`solve_sym3`.
    """
    n_cams = w2.shape[0]
    for j in range(X.shape[1]):
        if not active[j]:
            continue
        X0 = X[0, j]
        X1 = X[1, j]
        X2 = X[2, j]
        behind = False
        for c in range(n_cams):
            if w2[c, j] > 0.0:
                behind |= _row_dot(P_rows[2 * n_cams + c], X0, X1, X2) <= 0.0
        if behind:
            continue
        for _ in range(max_iter):
            e0 = e1 = e2 = e3 = e4 = e5 = e6 = e7 = e8 = 0.0
            for c in range(n_cams):
                w = w2[c, j]
                if not w > 0.0:
                    continue
                iz = 1.0 / _row_dot(P_rows[2 * n_cams + c], X0, X1, X2)
                x = xyq[c, j]
                y = xyq[n_cams + c, j]
                if loss != 0:
                    ex = _row_dot(P_rows[c], X0, X1, X2) * iz - x
                    ey = _row_dot(P_rows[n_cams + c], X0, X1, X2) * iz - y
                    u = (ex * ex + ey * ey) * zscale[c]
                    if loss == 1:  # soft_l1
                        w /= np.sqrt(1.0 + u)
                    elif loss == 2:  # huber
                        w /= np.sqrt(max(u, 1.0))
                    else:  # cauchy
                        w /= 1.0 + u
                w *= iz * iz
                q = xyq[2 * n_cams + c, j]
                b0 = basis[c]
                b1 = basis[n_cams + c]
                b2 = basis[2 * n_cams + c]
                b3 = basis[3 * n_cams + c]
                wx = w * x
                wy = w * y
                wq = w * q
                e0 += w * b0[0] + wx * b1[0] + wy * b2[0] + wq * b3[0]
                e1 += w * b0[1] + wx * b1[1] + wy * b2[1] + wq * b3[1]
                e2 += w * b0[2] + wx * b1[2] + wy * b2[2] + wq * b3[2]
                e3 += w * b0[3] + wx * b1[3] + wy * b2[3] + wq * b3[3]
                e4 += w * b0[4] + wx * b1[4] + wy * b2[4] + wq * b3[4]
                e5 += w * b0[5] + wx * b1[5] + wy * b2[5] + wq * b3[5]
                e6 += w * b0[6] + wx * b1[6] + wy * b2[6] + wq * b3[6]
                e7 += w * b0[7] + wx * b1[7] + wy * b2[7] + wq * b3[7]
                e8 += w * b0[8] + wx * b1[8] + wy * b2[8] + wq * b3[8]
            n0, n1, n2, singular = _solve3(e0, e1, e2, e3, e4, e5, e6, e7, e8, tol)
            step2 = (n0 - X0) ** 2 + (n1 - X1) ** 2 + (n2 - X2) ** 2
            if singular or not np.isfinite(step2):
                break
            X0 = n0
            X1 = n1
            X2 = n2
            if not step2 > xtol2:
                break
        X[0, j] = X0
        X[1, j] = X1
        X[2, j] = X2


@_jit
def fill_series(values, valid, starts, stops, d0, d1, ewma, beta, max_gap):
    """Fill the entries of ``values`` that are not ``valid``, in place, series by series.

    For each keypoint and each sequence ``[starts[s], stops[s])``, a run of missing frames
    between the observations ``p`` and ``q`` gets the line from the forward EWMA at ``p``
    (``ewma``; else the value at ``p``) to the backward EWMA at ``q``; a run at a sequence's
    edge gets its one side's value; a run longer than ``max_gap`` (``max_gap < 0``: no limit)
    or with no observation on either side gets NaN. The EWMA (pandas' ``adjust=True``,
    ``ignore_na=False``) is ``sum_j beta**|t - j| x_j / sum_j beta**|t - j|`` over the
    observations ``j`` on its side of ``t``: two first-order recursions, the first run forward
    and the second backward over each series.

    Parameters
    ----------
    values : ndarray of float64, shape (n_keypoints, n_dims, n_frames)
        Read where ``valid``; the coordinates ``d0:d1`` are written everywhere else.
    valid : ndarray of bool, shape (n_keypoints, n_frames)
    starts, stops : ndarray of int64
        The sequences.
    d0, d1 : int
        The coordinates to fill.
    ewma : bool
        EWMA levels, or the values next to each run (``method="linear"``).
    beta : float
        The EWMA's decay per frame, ``1 - 2 / (span + 1)``.
    max_gap : int
        Longest run filled, or -1.
    """
    for k in range(values.shape[0]):
        for d in range(d0, d1):
            for s in range(starts.size):
                _fill_run_series(values[k, d], valid[k], starts[s], stops[s], ewma, beta, max_gap)


@_inline
def _fill_run_series(x, ok, lo, hi, ewma, beta, max_gap):
    """:func:`fill_series` on one coordinate's series ``x`` of one sequence ``[lo, hi)``."""
    # Forward: the level at the observation before each run goes into the run's first
    # entry, where the backward sweep reads it.
    num = 0.0
    den = 0.0
    last = lo - 1
    for t in range(lo, hi):
        if ok[t]:
            num = x[t] + beta * num
            den = 1.0 + beta * den
            last = t
            continue
        if last == t - 1 and last >= lo:
            x[t] = num / den if ewma else x[last]
        num *= beta
        den *= beta
    # Backward: the level at the observation after each run, and the runs' lines.
    num = 0.0
    den = 0.0
    q = hi
    t = hi - 1
    while t >= lo:
        if ok[t]:
            num = x[t] + beta * num
            den = 1.0 + beta * den
            q = t
            t -= 1
            continue
        end = t
        while t >= lo and not ok[t]:
            t -= 1
        p = t  # the observation before the run, or lo - 1
        has_prev = p >= lo
        has_next = q < hi
        fill = (has_prev or has_next) and not (max_gap >= 0 and q - p - 1 > max_gap)
        left = x[p + 1] if has_prev else 0.0
        right = (num / den if ewma else x[q]) if has_next else 0.0
        for u in range(end, p, -1):
            if not fill:
                x[u] = np.nan
            elif has_prev and has_next:
                x[u] = left + (right - left) / (q - p) * (u - p)
            elif has_prev:
                x[u] = left
            else:
                x[u] = right
            num *= beta
            den *= beta


@_jit
def side_votes(coefficients, pixel, t2, x, y, u, v, look, against, within):
    """One side camera's votes on floor points: ``against`` or ``within``, added in place.

    The view contradicts a floor point ``(x, y)`` when the point is further than the tolerance
    ``t`` from its line of sight: ``|u - N / D| > t |grad (N / D)|`` with ``N`` and ``D`` the
    side model's forms ``a + v b`` (``a``, ``b`` affine in ``x, y``), tested without a division
    as ``(u D - N)^2 D^2 > t^2 |N_xy D - N D_xy|^2`` and ``|u D - N| > pixel |D|`` (``pixel``
    the tolerance times the model's smallest gradient). A view whose test is undefined (NaN)
    confirms. A loop without branches, which the compiler turns into vector instructions.

    Parameters
    ----------
    coefficients : ndarray of float64, shape (2, 6)
        ``N`` and ``D`` on ``1, x, y, v, v x, v y``.
    pixel : float
        ``t`` times the model's smallest gradient, px.
    t2 : float
        ``t^2``, mm^2.
    x, y : ndarray of float64, shape (n,)
        The floor points.
    u, v : ndarray of float64, shape (n,)
        The view's pixels.
    look : ndarray of bool, shape (n,)
        The views to count.
    against, within : ndarray of int8, shape (n,)
        The counts, added to.
    """
    n0, n1, n2, n3, n4, n5 = coefficients[0]
    d0, d1, d2, d3, d4, d5 = coefficients[1]
    for j in range(x.shape[0]):
        row = v[j]
        N = n0 + n1 * x[j] + n2 * y[j] + row * (n3 + n4 * x[j] + n5 * y[j])
        D = d0 + d1 * x[j] + d2 * y[j] + row * (d3 + d4 * x[j] + d5 * y[j])
        miss = u[j] * D - N
        gx = (n1 + n4 * row) * D - N * (d1 + d4 * row)
        gy = (n2 + n5 * row) * D - N * (d2 + d5 * row)
        far = (abs(miss) > pixel * abs(D)) & (miss * miss * (D * D) > t2 * (gx * gx + gy * gy))
        against[j] += look[j] & far
        within[j] += look[j] & (not far)
