"""Gap filling over time on an array in memory, a chunk of frames at a time.

The fill of :func:`sklift.preprocessing.fill_gaps` (a gap with observations on both sides gets
the blend from the EWMA of the values up to it to the backward EWMA of the values after it; an
edge gap the one-sided value; ``max_gap``; never across a sequence boundary) with a working
set of one chunk, whatever the length of the recording:

- a forward sweep per sequence runs the EWMA, with its state carried from chunk to chunk:
  its weighted sum of the values is a first-order recursion frame by frame
  (:func:`scipy.signal.lfilter`), its total weight, which depends on the observations
  alone, a recursion over bytes of the packed mask (:class:`_Weights`, a table look-up per
  byte: an eighth of the frames); it writes into the first missing entry of each run of them
  (a gap, or its part in the chunk) the EWMA at the last observation before it;
- a backward sweep does the same from the end and writes the blend into every missing entry,
  or NaN beyond ``max_gap``.

The work beyond the recursions is per run of missing entries: a run's ends are found from the
positions of the missing entries alone (no pass of index arithmetic over every frame), the
EWMA is read at its two neighbours only, and its entries get the line between them (a value
and a slope per run) in one gather and one scatter.  A recursion carried across chunks
computes what it computes in one go and the bytes are aligned on the sequence start (a
chunk is whole bytes), so the result does not depend on the chunk size, to the bit (the
tests check it).  Against pandas' EWMA, which ``fill_gaps`` uses, it differs by rounding.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy.signal import lfilter

__all__ = ["fill_over_time"]

CHUNK = 1 << 14  # frames per chunk of a sweep (a multiple of BITS)
BITS = 8  # frames per byte of a packed observation mask (the code shifts by 3)


@lru_cache(maxsize=16)
def _byte_table(beta, reverse):
    """Per byte pattern, the weight of its frames up to (or from) each one; the edge factors.

    ``table[p, i] = sum_j beta**|i - j| bit_j(p)`` over ``j <= i`` (``j >= i``: reverse),
    and ``beta**(i + 1)`` (``beta**(BITS - i)``): from the edge before (after) the byte.
    """
    i, j = np.arange(BITS)[:, None], np.arange(BITS)[None, :]
    near = (j >= i) if reverse else (j <= i)
    weight = np.where(near, beta ** np.abs(j - i).astype(float), 0.0)  # (frame, frame)
    bits = (np.arange(256)[:, None] >> np.arange(BITS)) & 1  # pattern, frame (little)
    table = bits.astype(float) @ weight.T
    edge = beta ** ((BITS - i[:, 0]) if reverse else (i[:, 0] + 1)).astype(float)
    table.flags.writeable = edge.flags.writeable = False
    return table, edge


class _Weights:
    """The EWMA's total weight ``den_t = sum_j beta**|t - j| ok_j`` over chunks, by bytes.

    Forward (``j <= t``, from the sequence start) or ``reverse`` (``j >= t``, from its end).
    The observations of a chunk are packed eight frames to a byte (:func:`numpy.packbits`,
    aligned on the sequence start, the last byte padded with unobserved frames), and a table
    over the 256 patterns of a byte holds the weight of its frames up to (or from) each of
    its eight: a byte's total is one look-up, the totals at the bytes' edges are a
    first-order recursion over the bytes (:func:`scipy.signal.lfilter`, ``beta**8``, its
    state carried from chunk to chunk), and the weight at a frame is the look-up for its
    place in its byte plus the decayed total at the byte's edge.  Every byte's weights do
    not depend on the chunks, so neither does the result, to the bit.
    """

    def __init__(self, n_kp, beta, reverse):
        self.table, self.edge = _byte_table(beta, reverse)
        self.total = self.table[:, 0 if reverse else BITS - 1]
        self.reverse = reverse
        self.a = [1.0, -(beta**BITS)]
        self.state = np.zeros((n_kp, 1))  # lfilter's, over bytes
        self.carry = np.zeros(n_kp)  # the weight just outside the chunk

    def __call__(self, ok):
        """The chunk's observations ``ok`` (K, L), in time order."""
        packed = np.packbits(ok, axis=-1, bitorder="little")  # (K, ceil(L / 8))
        totals = self.total[packed]
        self.n_bytes = packed.shape[1]
        self.rows = packed.reshape(-1).astype(np.intp)  # each byte's row of the table, flat
        self.rows <<= 3  # times BITS
        if self.reverse:  # the weights at each byte's first frame, from the last byte back
            at, self.state = lfilter([1.0], self.a, totals[:, ::-1], axis=-1, zi=self.state)
            at = at[:, ::-1]
            self.edges = np.concatenate([at[:, 1:], self.carry[:, None]], axis=-1)
            self.carry = at[:, 0]
        else:  # the weights at each byte's last frame
            at, self.state = lfilter([1.0], self.a, totals, axis=-1, zi=self.state)
            self.edges = np.concatenate([self.carry[:, None], at[:, :-1]], axis=-1)
            self.carry = at[:, -1]

    def at(self, kps, cols):
        """The weights at keypoints ``kps``, chunk frames ``cols`` (time order)."""
        at = kps * self.n_bytes
        at += cols >> 3  # the byte (BITS = 8)
        i = cols & 7  # the frame in it
        out = self.table.reshape(-1)[self.rows[at] + i]
        edge = self.edges.reshape(-1)[at]
        edge *= self.edge[i]
        out += edge
        return out


class _Ewma:
    """An EWMA over chunks (``adjust=True`` and ``ignore_na=False``, as pandas).

    Its input is zero where nothing is observed, so the weighted sums run on the values as
    they are (:func:`scipy.signal.lfilter`, frame by frame); the total weights depend on the
    observations alone (:class:`_Weights`, byte by byte).
    """

    def __init__(self, n_kp, n_dims, beta, reverse):
        self.a = [1.0, -beta]
        self.reverse = reverse
        self.num = np.zeros((n_kp, n_dims, 1))
        self.den = _Weights(n_kp, beta, reverse)

    def __call__(self, x, ok):
        """The sums of the chunk ``x`` (K, D, L) with observations ``ok`` (K, L)."""
        if self.reverse:
            num, self.num = lfilter([1.0], self.a, x[:, :, ::-1], axis=-1, zi=self.num)
        else:
            num, self.num = lfilter([1.0], self.a, x, axis=-1, zi=self.num)
        self.den(ok)
        self.sums = num.reshape(-1)  # (K, D, L), contiguous, from lfilter
        self.n_dims, self.length = num.shape[1], num.shape[2]
        return self

    def level(self, kps, cols):
        """The EWMA (D, n) at keypoints ``kps``, frames ``cols`` of the chunk."""
        at = kps * (self.n_dims * self.length)
        at += self.length - 1 - cols if self.reverse else cols
        den = self.den.at(kps, cols)
        out = np.empty((self.n_dims, kps.size))
        for d in range(self.n_dims):  # coordinates, one to three
            np.divide(self.sums[at + d * self.length], den, out=out[d])
        return out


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
    chunk = -(-max(int(chunk), 1) // BITS) * BITS  # whole bytes of the mask
    kp = np.arange(n_kp)

    def at(kps, d, frames):
        """Flat positions in ``values`` of coordinate ``d0 + d`` at ``kps``, ``frames``."""
        return (kps * n_all + (d0 + d)) * n_frames + frames

    def level(sums, kps, cols, a):
        """The EWMA (or, without ``sums``, the value), (D, n), at ``kps``, chunk frames ``cols``."""
        if sums is not None:
            return sums.level(kps, cols)
        out = np.empty((n_dims, kps.size))
        for d in range(n_dims):  # coordinates
            np.take(flat, at(kps, d, cols + a), out=out[d])
        return out

    for lo, hi in zip(*bounds, strict=True):  # a loop over sequences, not frames
        lo, hi = int(lo), int(hi)
        if hi <= lo or valid[:, lo:hi].all():
            continue
        starts = list(range(lo, hi, chunk))
        # Forward: the EWMA at the last observation before each run of missing entries,
        # written into the run's first entry until the backward sweep reads it.
        state = _Ewma(n_kp, n_dims, beta, reverse=False) if ewma else None
        last = np.full(n_kp, lo - 1, dtype=np.int64)
        last_value = np.full((n_dims, n_kp), np.nan)
        entry_last = []
        for a in starts:  # chunks of frames
            b = min(a + chunk, hi)
            ok = valid[:, a:b]
            x = values[:, d0:d1, a:b]
            if not zeroed:
                np.copyto(x, 0.0, where=~ok[:, None, :])
            sums = state(x, ok) if ewma else None
            entry_last.append(last)
            runs = _Runs(ok)
            if runs.k.size:
                inside = runs.first > 0
                left = level(sums, runs.k[inside], runs.first[inside] - 1, a)
                for d in range(n_dims):  # coordinates, one to three
                    value = last_value[d][runs.k]
                    value[inside] = left[d]
                    flat[at(runs.k, d, runs.first + a)] = value
            new_last = runs.last_observed(ok, last - a) + a
            seen = new_last >= a
            last_value = last_value.copy()
            last_value[:, seen] = level(sums, kp[seen], new_last[seen] - a, a)
            last = new_last
        # Backward: the EWMA at the next observation, the blend, max_gap.  The forward sweep
        # ends on the last chunk, whose runs it has found already.
        state = _Ewma(n_kp, n_dims, beta, reverse=True) if ewma else None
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
            lv = np.stack([flat[pos] for pos in first_at])  # the forward sweep's values
            for pos in first_at:
                flat[pos] = 0.0  # back to 0 for the sums
            sums = state(x, ok) if ewma else None
            # The runs' neighbours: the observations before and after them.
            p = np.where(runs.first > 0, runs.first - 1 + a, entry_last[i][runs.k])
            inside = runs.last < b - a - 1
            q = np.where(inside, runs.last + 1 + a, nxt_row[runs.k])
            has_prev, has_next = p >= lo, q < hi
            fill = has_prev | has_next
            if max_gap is not None:
                fill &= (q - p - 1) <= max_gap  # the run's length (edges included)
            both = has_prev & has_next
            right = level(sums, runs.k[inside], runs.last[inside] + 1, a)
            rv = np.empty_like(lv)
            for d in range(n_dims):  # coordinates
                rv[d] = next_value[d][runs.k]
                rv[d][inside] = right[d]
            # Per run: the value at its previous observation and the slope to the next one
            # (a blend), or the one side it has (slope 0), or NaN (no fill).
            with np.errstate(invalid="ignore"):
                slope = np.where(both, (rv - lv) / np.where(both, q - p, 1), 0.0)
                base = np.where(fill, np.where(has_prev, lv, rv), np.nan)
            # Per missing entry: its run's line at its frame.
            r = runs.run
            k_e = runs.k[r]
            tt = runs.entries - k_e * (b - a) + a
            step = (tt - p[r]).astype(float)
            for d in range(n_dims):  # coordinates
                value = slope[d][r]
                value *= step
                value += base[d][r]
                flat[at(k_e, d, tt)] = value
            new_next = runs.first_observed(ok, nxt_row - a) + a
            seen = new_next < b
            next_value = next_value.copy()
            next_value[:, seen] = level(sums, kp[seen], new_next[seen] - a, a)
            nxt_row = new_next
    return values
