"""The DLT's block pipeline: detections read block by block, solved, refined and reported."""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import TYPE_CHECKING, Any

import numpy as np
from sklearn.utils import Bunch

from sklift.cameras._projection import CameraStack
from sklift.triangulation._common import user_stacklevel
from sklift.triangulation.dlt._linear import (
    block_scratch,
    linear_start,
    normal_basis,
    normalized_projections,
    world_normalization,
)
from sklift.triangulation.dlt._robust import (
    Rejection,
    RobustFit,
    finish_points,
    irls,
    robust_points,
    view_worst,
)
from sklift.utils._threads import effective_n_jobs, one_blas_thread

if TYPE_CHECKING:
    from sklift.cameras._camera import Camera
    from sklift.cameras._projection import Scratch
    from sklift.triangulation._blocks import DetectionBlocks
    from sklift.triangulation.dlt._settings import DLTSettings

__all__ = []

# Views (cameras x points) per block: large enough that numpy's cost per call is small against
# the arithmetic, small enough that a block's scratch arrays stay in cache. Threads take blocks
# twice as large: every numpy call hands the GIL over, and larger blocks make fewer calls per
# point.
_BLOCK_VIEWS = 6 << 13
_THREAD_BLOCK_FACTOR = 2
# A refinement step below 1e-5 of the rig's size (10 um for a 1 m rig) ends a point.
_XTOL = 1e-5


class _Stash:
    """Points of several blocks gathered for the robust stage, up to ``capacity`` of them.

    ``add`` copies the chosen points' arrays (views and points side by side, one column
    each); when they would not fit, ``flush`` (a callable) empties the stash first.
    """

    def __init__(self, capacity: int, flush: Callable[[], None]) -> None:
        self.capacity = capacity
        self._flush = flush
        self._parts: list[tuple[np.ndarray, ...]] = []
        self.size = 0

    def add(self, offset: int, todo: np.ndarray, X: np.ndarray, *arrays: np.ndarray) -> None:
        """Gather the points ``todo`` of a block whose first point is ``offset``."""
        keep = np.flatnonzero(todo)
        if self.size + keep.size > self.capacity:
            self._flush()
        worst = arrays[-1]
        views = [a[:, keep] for a in (X, *arrays[:-1])]
        self._parts.append((offset + keep, *views, worst[keep]))
        self.size += keep.size

    def take(self) -> list[np.ndarray]:
        """All gathered points' arrays, concatenated, and an empty stash."""
        parts, self._parts, self.size = self._parts, [], 0
        return [np.concatenate(a, axis=-1) for a in zip(*parts, strict=True)]


def check_weights(weights: Any, shape: tuple[int, ...]) -> np.ndarray:
    """User weights (n_frames, n_cameras, n_keypoints), as given: read block by block."""
    weights = np.asarray(weights)
    if weights.dtype.kind not in "biuf":
        raise ValueError(f"weights must be numbers, got an array of dtype {weights.dtype}.")
    if weights.shape != shape:
        raise ValueError(
            f"weights must have shape (n_frames, n_cameras, n_keypoints) = {shape}, got "
            f"{weights.shape}."
        )
    return weights


def triangulate_blocks(
    blocks: DetectionBlocks,
    cameras: Sequence[Camera],
    options: DLTSettings,
    *,
    weights: np.ndarray | None = None,
    report: bool = True,
    n_jobs: int | None = None,
) -> Bunch:
    """Core on :class:`DetectionBlocks`: the Bunch of (n_frames, n_keypoints, ...) arrays.

    The detections are only read, in blocks of whole frames with about ``_BLOCK_VIEWS`` views
    each: each block is turned camera-major and cast to float64, its weights computed (the
    likelihood, or ``weights``; zero below the threshold or for NaN pixels), its pixels
    undistorted for all cameras at once, its points solved, refined and checked for outlier
    views, in scratch arrays that stay in cache (:class:`_Pipeline`). ``options`` is a
    :class:`DLTSettings`; ``report=False`` returns the points only.
    """
    run = _Pipeline(blocks, cameras, options, weights, report, effective_n_jobs(n_jobs))
    # Blocks are independent and numpy releases the GIL inside its loops, so threads share
    # them. BLAS stays on one thread: its only work here is thin products, which more threads
    # do not speed up but which stall when the cores are shared.
    n_threads = min(run.jobs, len(run.starts))
    with one_blas_thread():
        if n_threads <= 1:
            run.task(0, 1)
        else:
            with ThreadPoolExecutor(max_workers=n_threads) as pool:
                list(pool.map(run.task, range(n_threads), [n_threads] * n_threads))
    return run.result()


class _Pipeline:
    """One call's rig constants, block layout and outputs; its blocks run through ``task``."""

    def __init__(
        self,
        blocks: DetectionBlocks,
        cameras: Sequence[Camera],
        options: DLTSettings,
        weights: np.ndarray | None,
        report: bool,
        jobs: int,
    ) -> None:
        self.blocks, self.options, self.weights = blocks, options, weights
        self.report, self.jobs = report, jobs
        n_frames, n_cams, n_kps = blocks.n_frames, blocks.n_cameras, blocks.n_keypoints
        self.c0, self.s = world_normalization(cameras)
        P = normalized_projections(cameras, self.c0, self.s)
        self.views = CameraStack(cameras)
        self.basis = normal_basis(P, full=False)
        self.basis_full = normal_basis(P, full=True) if options.solver != "linear" else None
        o = options
        self.fit = RobustFit(P, self.basis, self.views.f2, o.loss, o.f_scale, o.max_iter, _XTOL)
        self.rejection = Rejection(o.refine, max(2, o.min_cameras), o.outlier_threshold)
        self.with_lik = weights is not None or blocks.has_likelihood
        n_points = n_frames * n_kps
        self.points = np.empty((n_points, 3))
        if report:
            self.err = np.empty(n_points)
            self.n_used = np.empty(n_points, dtype=np.intp)
            self.degenerate = np.empty(n_points, dtype=bool)
            self.views_used = np.empty((n_frames, n_cams, n_kps), dtype=bool)
            self.views_rejected = np.empty((n_frames, n_cams, n_kps), dtype=bool)
        block_views = _BLOCK_VIEWS * (_THREAD_BLOCK_FACTOR if jobs > 1 else 1)
        self.frames = max(1, block_views // max(n_cams * n_kps, 1))
        self.starts = range(0, n_frames, self.frames)
        self.seen = np.zeros((len(self.starts), n_cams), dtype=bool)

    def task(self, first: int, step: int) -> None:
        """The blocks ``first, first + step, ...``, in one scratch and one stash."""
        n_frames, n_kps = self.blocks.n_frames, self.blocks.n_keypoints
        capacity = min(self.frames, n_frames) * n_kps
        scratch = block_scratch(self.blocks.n_cameras, capacity)
        stash = _Stash(capacity, lambda: self.flush(stash, scratch))
        for i in range(first, len(self.starts), step):
            self.block(i, scratch, stash)
        self.flush(stash, scratch)

    def read(
        self, f0: int, f1: int, scratch: Scratch
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
        """Block ``f0:f1``'s pixels ``u, v``, weights ``w`` and used views ``ok`` (C, n).

        Also ``missing``, the views without pixels (None if none). Raises for inf pixels,
        negative weights and inf likelihoods.
        """
        blocks, weights, get = self.blocks, self.weights, scratch.get
        n_cams, n_kps = blocks.n_cameras, blocks.n_keypoints
        cn, c3 = (n_cams, (f1 - f0) * n_kps), (n_cams, f1 - f0, n_kps)
        u, v, w = get("u", cn), get("v", cn), get("w", cn)
        ok, spare = get("ok_views", cn, bool), get("spare", cn, bool)
        lik = get("lik", cn) if self.with_lik else None
        # Camera-major: each camera's views contiguous, points frame-major.
        blocks.read(f0, f1, u.reshape(c3), v.reshape(c3), None if lik is None else lik.reshape(c3))
        if weights is not None:
            np.copyto(lik.reshape(c3), weights[f0:f1].transpose(1, 0, 2), casting="unsafe")  # type: ignore[union-attr]
        # Without inf, u + v is finite exactly where both are.
        tmp = get("tmp", cn)
        np.add(u, v, out=tmp)
        np.isfinite(tmp, out=ok)
        missing = None
        if not ok.all():
            missing = np.logical_not(ok, out=get("missing", cn, bool))
            if np.isinf(u[missing]).any() or np.isinf(v[missing]).any():
                raise ValueError(
                    "Detections contain inf pixel coordinates; use NaN for missing points."
                )
        if lik is None:
            np.copyto(w, ok)
            return u, v, w, ok, missing
        if weights is not None and (lik < 0).any():
            raise ValueError("weights must be non-negative.")
        # A used view needs likelihood >= threshold and > 0 (NaN compares False).
        threshold = self.options.likelihood_threshold
        if threshold > 0:
            ok &= np.greater_equal(lik, threshold, out=spare)
        else:
            ok &= np.greater(lik, 0.0, out=spare)
        # w = lik where ok, else 0: NaN * 0 is NaN, which fmax turns into 0.
        np.multiply(lik, ok, out=w)
        np.fmax(w, 0.0, out=w)
        if not np.isfinite(np.add.reduce(w, axis=None)):
            what = "weights" if weights is not None else "Detections' likelihoods"
            raise ValueError(f"{what} contain inf; use NaN or 0 for a missing point.")
        return u, v, w, ok, missing

    def block(self, i: int, scratch: Scratch, stash: _Stash) -> None:
        """Block ``i``: read, undistorted, solved; its robust stage now or in the stash."""
        o, get = self.options, scratch.get
        n_cams, n_kps = self.blocks.n_cameras, self.blocks.n_keypoints
        f0 = self.starts[i]
        f1 = min(f0 + self.frames, self.blocks.n_frames)
        n = (f1 - f0) * n_kps
        u, v, w, ok, missing = self.read(f0, f1, scratch)
        self.seen[i] = ok.any(axis=1)
        counts = np.count_nonzero(ok, axis=0)
        xyq = get("xyq", (3 * n_cams, n))
        x, y, q = xyq[:n_cams], xyq[n_cams : 2 * n_cams], xyq[2 * n_cams :]
        self.views.normalize(u, v, scratch, x, y, missing)
        tmp = get("tmp", (n_cams, n))
        np.multiply(x, x, out=q)
        np.multiply(y, y, out=tmp)
        q += tmp
        w2 = np.multiply(w, self.views.f2, out=get("w2", (n_cams, n)))
        X = get("X", (4, n))
        X[3] = 1.0
        _, deg = linear_start(xyq, w2, self.basis, self.basis_full, o.solver, scratch, X[:3])
        bad = np.less(counts, o.min_cameras, out=get("bad", (n,), bool))
        deg = deg & ~bad
        bad |= deg
        active = np.logical_not(bad, out=get("active", (n,), bool))
        # The homogeneous solvers' plain result is the textbook DLT, without reweighting.
        if o.refine or o.solver == "linear":
            irls(self.fit, X, xyq, w2, active, scratch, loss="linear", max_iter=1)
        if o.refine or o.outlier_threshold is not None:
            xy32 = get("xy32", (2 * n_cams, n), np.float32)
            np.copyto(xy32, xyq[: 2 * n_cams], casting="same_kind")
            used = np.greater(w2, 0.0, out=get("used", (n_cams, n), bool))
            worst = view_worst(self.fit, X, xy32, used, scratch)
            todo = robust_points(self.fit, worst, active, o.refine, o.outlier_threshold)
            n_todo = np.count_nonzero(todo)
            if n_todo > stash.capacity // 4:
                finish_points(self.fit, X, (xyq, w2), todo, worst, self.rejection)
            elif n_todo:
                # A few points: gathered with other blocks' and finished together, which
                # saves the robust stage's fixed cost per block.
                stash.add(f0 * n_kps, todo, X, xyq, w2, u, v, ok, worst)
        self.emit(slice(f0 * n_kps, f1 * n_kps), X, w2, ok, (bad, deg, u, v), scratch)

    def flush(self, stash: _Stash, scratch: Scratch) -> None:
        """Finish the gathered points and write their results over their blocks'."""
        if not stash.size:
            return
        idx, X, xyq, w2, u, v, ok, worst = stash.take()
        todo = np.ones(idx.size, dtype=bool)
        finish_points(self.fit, X, (xyq, w2), todo, worst, self.rejection)
        self.emit(idx, X, w2, ok, (None, None, u, v), scratch)

    def emit(
        self,
        idx: slice | np.ndarray,
        X: np.ndarray,
        w2: np.ndarray,
        ok: np.ndarray,
        checks: tuple[np.ndarray | None, np.ndarray | None, np.ndarray, np.ndarray],
        scratch: Scratch,
    ) -> None:
        """Write the points ``idx`` (a block's slice, or indices of gathered points).

        ``checks`` = ``bad, deg, u, v``: the points not solved and degenerate (None for
        gathered points), the pixels.
        """
        bad, deg, u, v = checks
        n_cams, n_kps = self.blocks.n_cameras, self.blocks.n_keypoints
        # World points (3, n), NaN where too few cameras or degenerate.
        Xw = X[:3]
        Xw *= self.s
        Xw += self.c0[:, None]
        if bad is not None and bad.any():
            Xw[:, bad] = np.nan
        if isinstance(idx, slice):
            np.copyto(self.points[idx], Xw.T)
        else:
            self.points[idx] = Xw.T
        if not self.report:
            return
        m = Xw.shape[1]
        frames: slice | np.ndarray
        used = np.greater(w2, 0.0, out=scratch.get("used", (n_cams, m), bool))
        rejected = np.greater(ok, used, out=scratch.get("spare", (n_cams, m), bool))
        if isinstance(idx, slice):
            c3 = (n_cams, m // n_kps, n_kps)
            frames = slice(idx.start // n_kps, idx.stop // n_kps)
            self.views_used[frames] = used.reshape(c3).transpose(1, 0, 2)
            self.views_rejected[frames] = rejected.reshape(c3).transpose(1, 0, 2)
            self.degenerate[idx] = deg
            self.views.reprojection_error(Xw, u, v, used, scratch, self.err[idx])
        else:
            frames, kps = np.divmod(idx, n_kps)
            self.views_used[frames, :, kps] = used.T
            self.views_rejected[frames, :, kps] = rejected.T
            out = np.empty(m)
            self.views.reprojection_error(Xw, u, v, used, scratch, out)
            self.err[idx] = out
        self.n_used[idx] = np.count_nonzero(used, axis=0)

    def result(self) -> Bunch:
        """The call's Bunch, once every block ran."""
        n_frames, n_kps = self.blocks.n_frames, self.blocks.n_keypoints
        n_points = n_frames * n_kps
        empty = np.flatnonzero(~self.seen.any(axis=0)) if n_points else np.array([], dtype=int)
        out = Bunch(points=self.points.reshape(n_frames, n_kps, 3), empty=empty)
        if self.report:
            out.reprojection_error = self.err.reshape(n_frames, n_kps)
            out.n_cameras = self.n_used.reshape(n_frames, n_kps)
            out.degenerate = self.degenerate.reshape(n_frames, n_kps)
            out.views_used = self.views_used
            out.views_rejected = self.views_rejected
        return out


def warn_no_detections(out: Bunch, names: Sequence[str]) -> list[str]:
    """The cameras with no usable view at all, with a warning that says so."""
    empty = [names[c] for c in out.pop("empty")]
    if empty:
        warnings.warn(
            f"Camera(s) {empty} have no detection at or above the likelihood threshold; they "
            "take no part in the triangulation.",
            UserWarning,
            stacklevel=user_stacklevel(),
        )
    return empty
