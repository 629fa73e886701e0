"""Gap filling over time on an array in memory, a chunk of frames at a time.

The fill of :func:`sklift.preprocessing.fill_gaps` (a gap with observations on both sides gets
the blend from the EWMA of the values up to it to the backward EWMA of the values after it; an
edge gap the one-sided value; ``max_gap``; never across a sequence boundary) with a working
set of one chunk, whatever the length of the recording:

- a forward sweep per sequence runs the EWMA (its weighted sum and total weight, both
  first-order recursions, :func:`scipy.signal.lfilter`) with the filter state carried from
  chunk to chunk, and writes into the first missing entry of each run of them (a gap, or its
  part in the chunk) the EWMA at the last observation before it;
- a backward sweep does the same from the end and writes the blend into every missing entry,
  or NaN beyond ``max_gap``.

The work beyond the two filters is per run of missing entries: a run's ends are found from the
positions of the missing entries alone (no pass of index arithmetic over every frame), and its
entries get their values in one gather and one scatter.  A recursion carried across chunks
computes what it computes in one go, so the result does not depend on the chunk size, to the
bit (the tests check it).  Against pandas' EWMA, which ``fill_gaps`` uses, it differs by
rounding.
"""

from __future__ import annotations

import numpy as np
from scipy.signal import lfilter

__all__ = ["fill_over_time"]

CHUNK = 1 << 14  # frames per chunk of a sweep


class _Ewma:
    """An EWMA over chunks (``adjust=True`` and ``ignore_na=False``, as pandas).

    Its input is zero where nothing is observed, so the filters run on the values as they are.
    """

    def __init__(self, n_kp, n_dims, beta):
        self.a = [1.0, -beta]
        self.num = np.zeros((n_kp, n_dims, 1))
        self.den = np.zeros((n_kp, 1))

    def __call__(self, x, ok):
        """Running sums of the chunk ``x`` (K, D, L) with observations ``ok`` (K, L).

        Returns ``num`` (K, D, L) and ``den`` (K, L); the EWMA is ``num / den``.
        """
        num, self.num = lfilter([1.0], self.a, x, axis=-1, zi=self.num)
        den, self.den = lfilter([1.0], self.a, ok.astype(float), axis=-1, zi=self.den)
        return num, den


class _Runs:
    """The runs of missing entries of a chunk ``ok`` (K, L), keypoint by keypoint.

    ``k``, ``first``, ``last``: keypoint and first and last frame (in the chunk) of each run;
    ``entries``: the missing entries' flat positions in the chunk; ``run``: each one's run.
    """

    def __init__(self, ok):
        n_kp, length = ok.shape
        self.length = length
        at = np.flatnonzero(~ok)
        self.entries = at
        starts = np.ones(at.size, dtype=bool)
        # A run goes on while the next missing entry is the next frame of the same keypoint:
        # a keypoint's first frame starts a run even after the last frame of the one before.
        np.not_equal(at[1:], at[:-1] + 1, out=starts[1:])
        row_starts = np.arange(1, n_kp) * length
        starts[np.searchsorted(at, row_starts)[~ok[1:, 0]]] = True
        first = np.flatnonzero(starts)
        self.run = np.cumsum(starts) - 1
        self.k, self.first = np.divmod(at[first], length)
        ends = np.append(first[1:], at.size) - 1 if at.size else first
        self.last = at[ends] - self.k * length

    def last_observed(self, ok, carried):
        """Per keypoint, the chunk's last observed frame, or ``carried`` (< 0) without one."""
        out = np.full(ok.shape[0], self.length - 1)
        tail = ~ok[:, -1]  # the row ends in a run: the one that ends at the last frame
        if tail.any():
            r = self._run_at(np.flatnonzero(tail), self.length - 1)
            out[tail] = np.where(self.first[r] > 0, self.first[r] - 1, carried[tail])
        return out

    def first_observed(self, ok, carried):
        """Per keypoint, the chunk's first observed frame, or ``carried`` (>= length)."""
        out = np.zeros(ok.shape[0], dtype=np.int64)
        head = ~ok[:, 0]
        if head.any():
            r = self._run_at(np.flatnonzero(head), 0)
            out[head] = np.where(self.last[r] < self.length - 1, self.last[r] + 1, carried[head])
        return out

    def _run_at(self, kps, frame):
        """The runs that hold frame ``frame`` of keypoints ``kps`` (all missing there)."""
        return self.run[np.searchsorted(self.entries, kps * self.length + frame)]


class _Sums:
    """The EWMA's running sums of a chunk, read at single frames by flat position.

    Forward, or backward (``reverse``: the sums of the reversed chunk).
    """

    def __init__(self, num, den, reverse):
        self.num = num.reshape(-1)  # (K, D, L), contiguous, from lfilter
        self.den = den.reshape(-1)
        self.n_dims, self.length = num.shape[1], num.shape[2]
        self.reverse = reverse

    def level(self, kps, cols, d):
        """The EWMA of coordinate ``d`` at keypoints ``kps``, frames ``cols`` of the chunk."""
        if self.reverse:
            cols = self.length - 1 - cols
        num = self.num[(kps * self.n_dims + d) * self.length + cols]
        return num / self.den[kps * self.length + cols]


def fill_over_time(
    values, valid, bounds, *, method, span, max_gap, chunk=CHUNK, dims=None, zeroed=False
):
    """Fill the entries of ``values`` that are not ``valid``, in place, per sequence.

    Parameters
    ----------
    values : ndarray of shape (n_keypoints, n_dims, n_frames)
        Observed where ``valid``; anything elsewhere (overwritten).  C-contiguous (time the
        last axis).
    valid : ndarray of shape (n_keypoints, n_frames), bool
        The observations (both or neither coordinate of a point).
    bounds : tuple of ndarray
        ``(starts, stops)`` of the sequences (:func:`sklift.utils.sequence_bounds`).
    method : {"ewma", "linear"}
    span : float
    max_gap : int or None
    chunk : int, default=CHUNK
        Frames per chunk.
    dims : tuple of int, default=None
        ``(start, stop)``: fill only those coordinates (the others are left alone); default
        all.
    zeroed : bool, default=False
        The entries that are not ``valid`` hold 0 already (else they are set to 0 first).

    Returns
    -------
    values : ndarray
        The same array.
    """
    if not values.flags.c_contiguous:
        raise ValueError("fill_over_time needs a C-contiguous array (time the last axis).")
    n_kp, n_all, n_frames = values.shape
    d0, d1 = (0, n_all) if dims is None else dims
    n_dims = d1 - d0
    flat = values.reshape(-1)
    beta = 1.0 - 2.0 / (span + 1.0)
    ewma = method == "ewma" and beta > 0.0
    kp = np.arange(n_kp)

    def at(kps, d, frames):
        """Flat positions in ``values`` of coordinate ``d0 + d`` at ``kps``, ``frames``."""
        return (kps * n_all + (d0 + d)) * n_frames + frames

    def level(sums, kps, cols, d, a):
        """The EWMA (or, without ``sums``, the value) at ``kps``, chunk frames ``cols``."""
        if sums is None:
            return flat[at(kps, d, cols + a)]
        return sums.level(kps, cols, d)

    for lo, hi in zip(*bounds, strict=True):  # a loop over sequences, not frames
        lo, hi = int(lo), int(hi)
        if hi <= lo or valid[:, lo:hi].all():
            continue
        starts = list(range(lo, hi, chunk))
        # Forward: the EWMA at the last observation before each run of missing entries.
        state = _Ewma(n_kp, n_dims, beta) if ewma else None
        last = np.full(n_kp, lo - 1, dtype=np.int64)
        last_value = np.full((n_dims, n_kp), np.nan)
        entry_last = []
        for a in starts:  # chunks of frames
            b = min(a + chunk, hi)
            ok = valid[:, a:b]
            x = values[:, d0:d1, a:b]
            if not zeroed:
                np.copyto(x, 0.0, where=~ok[:, None, :])
            sums = _Sums(*state(x, ok), reverse=False) if ewma else None
            entry_last.append(last)
            runs = _Runs(ok)
            if runs.k.size:
                inside = runs.first > 0
                k_in, col_in = runs.k[inside], runs.first[inside] - 1
                for d in range(n_dims):  # coordinates, one to three
                    left = last_value[d][runs.k]
                    left[inside] = level(sums, k_in, col_in, d, a)
                    flat[at(runs.k, d, runs.first + a)] = left
            new_last = runs.last_observed(ok, last - a) + a
            seen = new_last >= a
            last_value = last_value.copy()
            for d in range(n_dims):  # coordinates
                last_value[d][seen] = level(sums, kp[seen], new_last[seen] - a, d, a)
            last = new_last
        # Backward: the EWMA at the next observation, the blend, max_gap.  The forward sweep
        # ends on the last chunk, whose runs it has found already.
        state = _Ewma(n_kp, n_dims, beta) if ewma else None
        nxt_row = np.full(n_kp, hi, dtype=np.int64)
        next_value = np.full((n_dims, n_kp), np.nan)
        for i in range(len(starts) - 1, -1, -1):  # chunks of frames, from the end
            a = starts[i]
            b = min(a + chunk, hi)
            ok = valid[:, a:b]
            x = values[:, d0:d1, a:b]
            if i < len(starts) - 1:
                runs = _Runs(ok)
            first_at = [at(runs.k, d, runs.first + a) for d in range(n_dims)]
            lv = [flat[pos] for pos in first_at]  # the forward sweep's values
            for pos in first_at:
                flat[pos] = 0.0  # back to 0 for the filters
            sums = None
            if ewma:
                num, den = state(x[:, :, ::-1], ok[:, ::-1])
                sums = _Sums(num, den, reverse=True)
            # The runs' neighbours: the observations before and after them.
            p = np.where(runs.first > 0, runs.first - 1 + a, entry_last[i][runs.k])
            inside = runs.last < b - a - 1
            q = np.where(inside, runs.last + 1 + a, nxt_row[runs.k])
            has_prev, has_next = p >= lo, q < hi
            fill = has_prev | has_next
            if max_gap is not None:
                fill &= (q - p - 1) <= max_gap  # the run's length (edges included)
            both = has_prev & has_next
            # Per missing entry: its run's values, and its place in the gap.
            r = runs.run
            k_e = runs.k[r]
            tt = runs.entries - k_e * (b - a) + a
            both_e = both[r]
            with np.errstate(invalid="ignore", divide="ignore"):
                w = np.where(both_e, (tt - p[r]) / np.where(both_e, (q - p)[r], 1), 0.0)
            k_in, col_in = runs.k[inside], runs.last[inside] + 1
            for d in range(n_dims):  # coordinates
                rv = next_value[d][runs.k]
                rv[inside] = level(sums, k_in, col_in, d, a)
                lv_e, rv_e = lv[d][r], rv[r]
                with np.errstate(invalid="ignore"):
                    value = np.where(
                        both_e, lv_e + w * (rv_e - lv_e), np.where(has_prev[r], lv_e, rv_e)
                    )
                flat[at(k_e, d, tt)] = np.where(fill[r], value, np.nan)
            new_next = runs.first_observed(ok, nxt_row - a) + a
            seen = new_next < b
            next_value = next_value.copy()
            for d in range(n_dims):  # coordinates
                next_value[d][seen] = level(sums, kp[seen], new_next[seen] - a, d, a)
            nxt_row = new_next
    return values
