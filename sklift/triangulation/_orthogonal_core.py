"""The orthogonal triangulation, streamed: two passes over the detections, two over time.

1. Floor pass (a block of frames and ``JUMP_WINDOW`` frames either side): ``x, y`` of every
   reliable bottom detection on the floor, less those the side cameras contradict or that jump
   beyond ``max_speed``; written into the output.
2. ``x, y`` filled over time in the output (:func:`fill_over_time`).
3. Height pass (a block of frames): ``z`` from the side cameras at those ``x, y``, the
   parallax correction per point, the side-view outliers.
4. ``z`` filled over time; 5. the points with a filled ``z`` moved along the bottom camera's
   ray to it.

The output is held as ``(n_keypoints, 3, n_frames)``, time last, so that the fills run along
contiguous memory; the poses are a view of it, ``(n_frames, n_keypoints, 3)``.  Besides the
output, the memory is two masks ``(n_keypoints, n_frames)`` and one block.  Every step is per
point or carries its state across blocks, so the result is the same for any block size, to
the bit (with the polynomial height calibrators; a floor map with a camera undistorts by
Newton iterations that stop on the block's largest step).
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pandas as pd
from sklearn.utils import Bunch

from sklift.triangulation._orthogonal_blocks import block_starts
from sklift.triangulation._orthogonal_fill import fill_over_time
from sklift.triangulation._orthogonal_heights import parallax_heights
from sklift.triangulation._orthogonal_outliers import (
    JUMP_WINDOW,
    jump_outliers,
    side_disagreement,
)
from sklift.utils import sequence_bounds

__all__ = ["coverage_table", "floor_positions", "reliable", "triangulate_blocks"]


def reliable(view, threshold):
    """Detections ``view = (x, y, likelihood)`` with finite pixels and a likelihood above."""
    x, y, lik = view[0], view[1], view[2]
    with np.errstate(invalid="ignore"):
        return (lik > threshold) & (lik < np.inf) & np.isfinite(x + y)


def floor_positions(floor_map, x, y):
    """Floor positions of bottom pixels ``x, y`` (any shape): ``fx, fy`` of that shape."""
    pts = np.stack([x.reshape(-1), y.reshape(-1)], axis=-1)
    floor = np.asarray(floor_map.transform(pts), dtype=float)
    return floor[:, 0].reshape(x.shape), floor[:, 1].reshape(x.shape)


def _map(fn, starts, n_workers):
    """``fn`` over the blocks, on ``n_workers`` threads (numpy lets go of the GIL)."""
    if n_workers <= 1:
        return [fn(a) for a in starts]
    with ThreadPoolExecutor(n_workers) as pool:
        return list(pool.map(fn, starts))


def _floor_pass(source, setup, groups, out, xy_measured, details, block_size, n_workers):
    n_frames = source.n_frames
    halo = JUMP_WINDOW if setup.max_speed is not None else 0
    coefs = setup.side_coefs
    check_side = setup.side_tolerance is not None and any(c is not None for c in coefs)

    def one(a):
        b = min(a + block_size, n_frames)
        a0, b0 = max(a - halo, 0), min(b + halo, n_frames)
        block = source.read(a0, b0)  # (C, 3, K, n)
        ok = reliable(block[0], setup.bottom_threshold)
        fx, fy = floor_positions(setup.floor_map, block[0, 0], block[0, 1])
        ok &= np.isfinite(fx + fy)
        by_side = np.zeros_like(ok)
        if check_side:
            side = block[1:].reshape(block.shape[0] - 1, 3, -1)  # (S, 3, K * n)
            side_ok = reliable(side.transpose(1, 0, 2), setup.likelihood_threshold)
            by_side = side_disagreement(
                coefs,
                fx.reshape(-1),
                fy.reshape(-1),
                side,
                side_ok,
                np.flatnonzero(ok),
                setup.side_tolerance,
            ).reshape(ok.shape)
            ok &= ~by_side
        by_speed = np.zeros_like(ok)
        if setup.max_speed is not None:
            by_speed = jump_outliers(fx, fy, ok, groups[a0:b0], setup.max_speed)
            ok &= ~by_speed
        c = slice(a - a0, b - a0)
        keep = ok[:, c]
        xy_measured[:, a:b] = keep
        out[:, 0, a:b] = np.where(keep, fx[:, c], np.nan)
        out[:, 1, a:b] = np.where(keep, fy[:, c], np.nan)
        if details is not None:
            details["bottom_rejected_side"][:, a:b] = by_side[:, c]
            details["bottom_rejected_speed"][:, a:b] = by_speed[:, c]

    _map(one, block_starts(n_frames, block_size), n_workers)


def _height_pass(source, setup, out, z_measured, details, block_size, n_workers):
    n_frames, n_kp = source.n_frames, source.n_keypoints

    def one(a):
        n_iter, counts = 0, 0
        b = min(a + block_size, n_frames)
        n = b - a
        block = source.read(a, b, check=False)
        side = block[1:].reshape(block.shape[0] - 1, 3, -1)  # (S, 3, K * n)
        fx = out[:, 0, a:b].reshape(-1)
        fy = out[:, 1, a:b].reshape(-1)
        used = reliable(side.transpose(1, 0, 2), setup.likelihood_threshold)
        used &= np.isfinite(fx)
        rows = np.flatnonzero(used.any(axis=0))
        z = np.full(n_kp * n, np.nan)
        if rows.size:
            x_r, y_r, z_r, used_r, rejected_r, it = parallax_heights(
                setup.heights,
                side[:, 1, rows],
                used[:, rows],
                fx[rows],
                fy[rows],
                center=setup.center,
                outlier_threshold=setup.outlier_threshold,
            )
            n_iter = it
            z[rows] = z_r
            if setup.center is not None:
                fx[rows], fy[rows] = x_r, y_r
                out[:, 0, a:b] = fx.reshape(n_kp, n)
                out[:, 1, a:b] = fy.reshape(n_kp, n)
        out[:, 2, a:b] = z.reshape(n_kp, n)
        z_measured[:, a:b] = np.isfinite(z).reshape(n_kp, n)
        if details is not None:
            final = np.zeros_like(used)
            rejected = np.zeros_like(used)
            if rows.size:
                final[:, rows] = used_r
                rejected[:, rows] = rejected_r
            details["n_side_cameras"][:, a:b] = final.sum(axis=0).reshape(n_kp, n)
            details["n_side_rejected"][:, a:b] = rejected.sum(axis=0).reshape(n_kp, n)
            counts = final.reshape(-1, n_kp, n).sum(axis=2)
        return n_iter, counts

    done = _map(one, block_starts(n_frames, block_size), n_workers)
    if details is not None:
        details["side_counts"] += sum(counts for _, counts in done)
    return max((it for it, _ in done), default=0)


def _parallax_pass(setup, out, z_measured, block_size, n_workers):
    """Move the points whose ``z`` was filled along the bottom camera's ray to it."""
    center = setup.center
    depth = -center[2]

    def one(a):
        b = min(a + block_size, out.shape[2])
        z = out[:, 2, a:b]
        k, t = np.nonzero(~z_measured[:, a:b] & np.isfinite(z))
        if k.size:
            scale = z[k, t] / depth  # along the ray: p + (p - c) z / depth
            for d in (0, 1):  # x, y
                p = out[k, d, a + t]
                out[k, d, a + t] = p + (p - center[d]) * scale

    _map(one, block_starts(out.shape[2], block_size), n_workers)


def _fill(values, valid, bounds, n_workers, **fill):
    """:func:`fill_over_time` on groups of keypoints, one per thread (they do not interact)."""
    n_kp = values.shape[0]
    cuts = np.linspace(0, n_kp, min(n_workers, n_kp) + 1).astype(int)

    def one(i):
        k0, k1 = cuts[i], cuts[i + 1]
        fill_over_time(values[k0:k1], valid[k0:k1], bounds, **fill)

    _map(one, range(len(cuts) - 1), n_workers)


def triangulate_blocks(source, setup, groups, *, block_size, n_workers=1, details=False):
    """Triangulate a detection source.

    Parameters
    ----------
    source : DetectionSource
    setup : Bunch
        ``floor_map, heights (SideHeights), side_coefs, likelihood_threshold,
        bottom_threshold, side_tolerance, max_speed, outlier_threshold, center, fill, span,
        max_gap``.
    groups : ndarray of shape (n_frames,)
        Sequence ids.
    block_size : int
        Frames per block.
    n_workers : int, default=1
        Threads, each on its own blocks.
    details : bool, default=False
        Also return what was measured, rejected and filled (``triangulate``); without, only
        ``poses`` (``transform``).

    Returns
    -------
    result : Bunch
        ``poses`` (n_frames, n_keypoints, 3), a view of the output held time last, and with
        ``details`` the masks, (n_frames, n_keypoints) views as well.
    """
    n_frames, n_kp, n_side = source.n_frames, source.n_keypoints, len(source.camera_index) - 1
    out = np.empty((n_kp, 3, n_frames))
    xy_measured = np.zeros((n_kp, n_frames), dtype=bool)
    z_measured = np.zeros((n_kp, n_frames), dtype=bool)
    info = None
    if details:
        info = {
            "bottom_rejected_side": np.zeros((n_kp, n_frames), dtype=bool),
            "bottom_rejected_speed": np.zeros((n_kp, n_frames), dtype=bool),
            "n_side_cameras": np.zeros((n_kp, n_frames), dtype=np.int16),
            "n_side_rejected": np.zeros((n_kp, n_frames), dtype=np.int16),
            "side_counts": np.zeros((n_side, n_kp), dtype=np.int64),
        }
    bounds = sequence_bounds(groups, n_frames)
    fill = dict(method=setup.fill, span=setup.span, max_gap=setup.max_gap)
    _floor_pass(source, setup, groups, out, xy_measured, info, block_size, n_workers)
    if setup.fill is not None:
        _fill(out[:, :2], xy_measured, bounds, n_workers, **fill)
    n_iter = _height_pass(source, setup, out, z_measured, info, block_size, n_workers)
    if setup.fill is not None:
        _fill(out[:, 2:], z_measured, bounds, n_workers, **fill)
        if setup.center is not None:
            _parallax_pass(setup, out, z_measured, block_size, n_workers)
    result = Bunch(poses=out.transpose(2, 0, 1), n_parallax_iterations=n_iter)
    if details:
        measured = (xy_measured & z_measured).T
        poses = result.poses
        result.update(
            measured=measured,
            xy_measured=xy_measured.T,
            z_measured=z_measured.T,
            filled=np.isfinite(poses).all(axis=-1) & ~measured,
            **{
                name: info[name].T
                for name in (
                    "n_side_cameras",
                    "n_side_rejected",
                    "bottom_rejected_side",
                    "bottom_rejected_speed",
                )
            },
            side_counts=info["side_counts"],
        )
    return result


def coverage_table(result, keypoints, side_cameras):
    """The coverage table of a triangulation result (fractions of frames per keypoint)."""
    columns = {
        "xy_measured": result.xy_measured,
        "z_measured": result.z_measured,
        "measured": result.measured,
        "filled": result.filled,
        "missing": ~np.isfinite(result.poses).all(axis=-1),
        "side_rejected": result.n_side_rejected > 0,
        "bottom_rejected_side": result.bottom_rejected_side,
        "bottom_rejected_speed": result.bottom_rejected_speed,
    }
    n_frames = result.poses.shape[0]
    data = {
        name: np.append(mask.mean(axis=0), mask.mean()) if n_frames else np.nan
        for name, mask in columns.items()
    }
    for s, cam in enumerate(side_cameras):
        counts = result.side_counts[s]
        data[f"z_from_{cam}"] = (
            np.append(counts / n_frames, counts.sum() / (n_frames * counts.size))
            if n_frames
            else np.nan
        )
    return pd.DataFrame(data, index=pd.Index([*keypoints, "(all)"], name="keypoint"))
