"""Sequences of frames: ids per row, their bounds, and the time a pandas index carries."""

from __future__ import annotations

import numpy as np
import pandas as pd

__all__ = ["check_groups", "sequence_bounds", "sequence_ids"]


def check_groups(groups, n_samples):
    """Validate per-row sequence ids and return them as an array.

    Parameters
    ----------
    groups : array-like of shape (n_samples,) or None
        A sequence id per row; contiguous rows with one id form one sequence.
        None means all rows are one sequence.
    n_samples : int
        Number of rows of ``X``.

    Returns
    -------
    groups : ndarray of shape (n_samples,)
        The ids (zeros for None).

    Raises
    ------
    ValueError
        If ``groups`` does not hold one id per row or holds NaN.

    See Also
    --------
    sequence_bounds : The sequences the ids form.

    Examples
    --------
    >>> from sklift.utils import check_groups
    >>> check_groups(None, 3)
    array([0, 0, 0])
    >>> check_groups(["a", "a", "b"], 3)
    array(['a', 'a', 'b'], dtype='<U1')
    """
    if groups is None:
        return np.zeros(n_samples, dtype=int)
    groups = np.asarray(groups)
    if groups.ndim != 1 or groups.shape[0] != n_samples:
        raise ValueError(
            f"groups must hold one sequence id per row: expected shape ({n_samples},), got "
            f"{groups.shape}."
        )
    if groups.dtype.kind == "f" and np.isnan(groups).any():
        raise ValueError("groups contains NaN; every row needs a sequence id.")
    return groups


def _time_index_breaks(index):
    """Where a pandas index that carries time starts a new sequence, or None if it carries none.

    An integer index is a frame number: a row whose frame is not the previous row's plus one
    starts a sequence.  A MultiIndex ``(sequence, ..., frame)`` with an integer last level also
    starts one where any other level changes.
    """
    if isinstance(index, pd.MultiIndex):
        if index.nlevels < 2 or not pd.api.types.is_integer_dtype(index.levels[-1].dtype):
            return None
        breaks = _frame_jumps(np.asarray(index.get_level_values(-1), dtype=np.int64))
        for level in range(index.nlevels - 1):
            values = np.asarray(index.get_level_values(level))
            breaks |= values[1:] != values[:-1]
        return breaks
    if isinstance(index, pd.Index) and pd.api.types.is_integer_dtype(index.dtype):
        return _frame_jumps(np.asarray(index, dtype=np.int64))
    return None


def _frame_jumps(frame):
    """Rows whose frame number is not the previous one's plus the index's usual step.

    The step is the most frequent positive difference (1 for every frame, 2 for
    ``X.iloc[::2]``); a difference that is not the step, or not positive, is a jump.
    """
    diff = np.diff(frame)
    positive = diff[diff > 0]
    if positive.size == 0:
        return np.ones(diff.shape, dtype=bool)
    steps, counts = np.unique(positive, return_counts=True)
    return diff != steps[np.argmax(counts)]


def sequence_ids(X, groups=None):
    """Sequence id of each row, from ``groups`` and from a pandas index that carries time.

    Rows are frames in time order.  A new sequence starts where ``groups`` changes and, for a
    DataFrame (or Series) ``X``, where its index says that time jumps: an integer index is a
    frame number (a row whose frame is not the previous row's plus the index's usual step,
    its most frequent difference, starts a sequence: 1 for every frame, 2 for
    ``X.iloc[::2]``), and
    a MultiIndex whose last level is an integer frame (``(sequence, frame)``, as
    :func:`sklift.io.read_dlc` of several files gives) also starts one where another level
    changes.  So the rows that a splitter selects from a frame-indexed DataFrame
    (``X.iloc[test]``) know their own sequence boundaries, and plain
    :class:`~sklearn.model_selection.GridSearchCV` needs no routing.  Any other index (strings,
    dates) carries no time and is ignored.

    Parameters
    ----------
    X : DataFrame, Series or array-like of shape (n_samples, ...)
        The rows.
    groups : array-like of shape (n_samples,), default=None
        Sequence id per row; contiguous rows with one id form a sequence.

    Returns
    -------
    ids : ndarray of shape (n_samples,)
        ``groups`` itself (zeros for None) when the index carries no time, else integer ids
        ``0, 1, ...`` that change wherever either source starts a sequence.

    See Also
    --------
    check_groups : Validates ``groups``.
    sequence_bounds : The rows of each sequence.

    Examples
    --------
    >>> import pandas as pd
    >>> from sklift.utils import sequence_ids
    >>> X = pd.DataFrame({"nose_x": range(6)}, index=[0, 1, 2, 7, 8, 9])
    >>> sequence_ids(X)
    array([0, 0, 0, 1, 1, 1])
    >>> sequence_ids(X, groups=[0, 0, 1, 1, 1, 1])
    array([0, 0, 1, 2, 2, 2])
    """
    from sklearn.utils.validation import _num_samples

    n_samples = _num_samples(X)
    ids = check_groups(groups, n_samples)
    index = getattr(X, "index", None)
    if not isinstance(X, (pd.DataFrame, pd.Series)) or n_samples < 2:
        return ids
    breaks = _time_index_breaks(index)
    if breaks is None:
        return ids
    if groups is not None:
        breaks = breaks | (ids[1:] != ids[:-1])
    return np.concatenate([[0], np.cumsum(breaks)]).astype(np.int64)


def sequence_bounds(groups, n_samples=None):
    """Start and stop rows of each sequence: contiguous runs of equal ``groups``.

    Parameters
    ----------
    groups : array-like of shape (n_samples,) or None
        Sequence ids. None means one sequence of ``n_samples`` rows.
    n_samples : int, default=None
        Required when ``groups`` is None.

    Returns
    -------
    starts, stops : ndarray of int of shape (n_sequences,)
        Sequence ``i`` is rows ``starts[i]:stops[i]``.

    Examples
    --------
    >>> from sklift.utils import sequence_bounds
    >>> sequence_bounds([0, 0, 1, 1, 1, 0])
    (array([0, 2, 5]), array([2, 5, 6]))
    """
    if groups is None:
        if n_samples is None:
            raise ValueError("n_samples is required when groups is None.")
        return np.array([0]), np.array([int(n_samples)])
    groups = np.asarray(groups)
    n = groups.shape[0]
    if n == 0:
        return np.zeros(0, dtype=int), np.zeros(0, dtype=int)
    change = np.flatnonzero(groups[1:] != groups[:-1]) + 1
    starts = np.concatenate([[0], change])
    stops = np.concatenate([change, [n]])
    return starts, stops
