"""Gap filling over time on an array in memory, a chunk of frames at a time.

The fill of :func:`sklift.preprocessing.fill_gaps` (a gap with observations on both sides gets
the blend from the EWMA of the values up to it to the backward EWMA of the values after it; an
edge gap the one-sided value; ``max_gap``; never across a sequence boundary) with a working
set of one chunk, whatever the length of the recording:

- a forward sweep per sequence runs the EWMA (its weighted sum and total weight, both
  first-order recursions, :func:`scipy.signal.lfilter`) with the filter state carried from
  chunk to chunk, and writes into each missing entry the EWMA at the last observation before
  it;
- a backward sweep does the same from the end and writes the blend, or NaN beyond
  ``max_gap``.

A recursion carried across chunks computes what it computes in one go, so the result does not
depend on the chunk size, to the bit (the tests check it).  Against pandas' EWMA, which
``fill_gaps`` uses, it differs by rounding.
"""

from __future__ import annotations

import numpy as np
from scipy.signal import lfilter

__all__ = ["fill_over_time"]

CHUNK = 1 << 14  # frames per chunk of a sweep


class _Ewma:
    """A forward EWMA over chunks (``adjust=True`` and ``ignore_na=False``, as pandas)."""

    def __init__(self, n_kp, n_dims, beta):
        self.a = [1.0, -beta]
        self.num = np.zeros((n_kp * n_dims, 1))
        self.den = np.zeros((n_kp, 1))

    def __call__(self, x, ok):
        """Running sums of the chunk ``x`` (K, D, L) with observations ``ok`` (K, L).

        Returns ``num`` (K, D, L) and ``den`` (K, L); the EWMA is ``num / den``.
        """
        K, D, L = x.shape
        xt = np.where(ok[:, None, :], x, 0.0).reshape(K * D, L)
        num, self.num = lfilter([1.0], self.a, xt, axis=1, zi=self.num)
        den, self.den = lfilter([1.0], self.a, ok.astype(float), axis=1, zi=self.den)
        return num.reshape(K, D, L), den


def _level(x, sums, kps, cols, a):
    """The EWMA (or, without ``sums``, the value) at keypoints ``kps``, frames ``cols``."""
    if sums is None:
        return x[kps, :, cols - a]
    num, den = sums
    return num[kps, :, cols - a] / den[kps, cols - a][:, None]


def fill_over_time(values, valid, bounds, *, method, span, max_gap, chunk=CHUNK):
    """Fill the entries of ``values`` that are not ``valid``, in place, per sequence.

    Parameters
    ----------
    values : ndarray of shape (n_keypoints, n_dims, n_frames)
        Observed where ``valid``; anything elsewhere (overwritten).  Time must be the last,
        contiguous axis.
    valid : ndarray of shape (n_keypoints, n_frames), bool
        The observations (both or neither coordinate of a point).
    bounds : tuple of ndarray
        ``(starts, stops)`` of the sequences (:func:`sklift.utils.sequence_bounds`).
    method : {"ewma", "linear"}
    span : float
    max_gap : int or None
    chunk : int, default=CHUNK
        Frames per chunk.

    Returns
    -------
    values : ndarray
        The same array.
    """
    n_kp, n_dims = values.shape[0], values.shape[1]
    beta = 1.0 - 2.0 / (span + 1.0)
    ewma = method == "ewma" and beta > 0.0
    kp = np.arange(n_kp)
    for lo, hi in zip(*bounds, strict=True):  # a loop over sequences, not frames
        lo, hi = int(lo), int(hi)
        if hi <= lo or valid[:, lo:hi].all():
            continue
        starts = list(range(lo, hi, chunk))
        # Forward: the EWMA at the last observation before each missing entry.
        state = _Ewma(n_kp, n_dims, beta) if ewma else None
        last = np.full(n_kp, lo - 1, dtype=np.int64)
        last_value = np.full((n_kp, n_dims), np.nan)
        entry_last = []
        for a in starts:  # chunks of frames
            b = min(a + chunk, hi)
            ok = valid[:, a:b]
            x = values[:, :, a:b]
            sums = state(x, ok) if ewma else None
            entry_last.append(last)
            prev = np.maximum.accumulate(np.where(ok, np.arange(a, b), -1), axis=1)
            prev = np.maximum(prev, last[:, None])
            mk, mt = np.nonzero(~ok)
            p = prev[mk, mt]
            inside = p >= a
            left = last_value[mk]
            left[inside] = _level(x, sums, mk[inside], p[inside], a)
            x[mk, :, mt] = left
            new_last = prev[:, -1]
            seen = new_last >= a
            last_value = last_value.copy()
            last_value[seen] = _level(x, sums, kp[seen], new_last[seen], a)
            last = new_last
        # Backward: the EWMA at the next observation, the blend, max_gap.
        state = _Ewma(n_kp, n_dims, beta) if ewma else None
        nxt_row = np.full(n_kp, hi, dtype=np.int64)
        next_value = np.full((n_kp, n_dims), np.nan)
        for i in range(len(starts) - 1, -1, -1):  # chunks of frames, from the end
            a = starts[i]
            b = min(a + chunk, hi)
            ok = valid[:, a:b]
            x = values[:, :, a:b]
            sums = None
            if ewma:
                num, den = state(x[:, :, ::-1], ok[:, ::-1])
                sums = (num[:, :, ::-1], den[:, ::-1])
            t = np.arange(a, b)
            nxt = np.minimum.accumulate(np.where(ok, t, hi)[:, ::-1], axis=1)[:, ::-1]
            nxt = np.minimum(nxt, nxt_row[:, None])
            prev = np.maximum.accumulate(np.where(ok, t, lo - 1), axis=1)
            prev = np.maximum(prev, entry_last[i][:, None])
            mk, mt = np.nonzero(~ok)
            p, q, tt = prev[mk, mt], nxt[mk, mt], mt + a
            inside = q < b
            rv = next_value[mk]
            rv[inside] = _level(x, sums, mk[inside], q[inside], a)
            has_prev, has_next = p >= lo, q < hi
            fill = has_prev | has_next
            if max_gap is not None:
                fill &= (q - p - 1) <= max_gap  # the run's length (edges included)
            lv = x[mk, :, mt]
            both = has_prev & has_next
            with np.errstate(invalid="ignore", divide="ignore"):
                w = np.where(both, (tt - p) / np.where(both, q - p, 1), 0.0)[:, None]
                value = np.where(
                    both[:, None], lv + w * (rv - lv), np.where(has_prev[:, None], lv, rv)
                )
            x[mk, :, mt] = np.where(fill[:, None], value, np.nan)
            new_next = nxt[:, 0]
            seen = new_next < b
            next_value = next_value.copy()
            next_value[seen] = _level(x, sums, kp[seen], new_next[seen], a)
            nxt_row = new_next
    return values
