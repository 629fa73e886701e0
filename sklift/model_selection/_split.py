"""Shuffled train/test splits of whole chunks of time, as in the paper's protocol."""

from __future__ import annotations

import numbers

import numpy as np
from sklearn.model_selection import BaseShuffleSplit
from sklearn.utils import check_random_state, indexable
from sklearn.utils.validation import _num_samples

from sklift.utils import sequence_bounds, sequence_ids

__all__ = ["ChunkShuffleSplit"]


def _check_int(value, name, minimum):
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}.")
    return int(value)


class ChunkShuffleSplit(BaseShuffleSplit):
    """Random train/test splits of whole chunks of consecutive frames.

    Each sequence (a contiguous run of rows with one ``groups`` id; ``groups=None`` is one
    sequence) is cut into chunks of ``chunk_size`` frames (the last chunk of a sequence may be
    shorter), and each split assigns the chunks at random to the test set (a fraction
    ``test_size`` of the chunks) or the train set.  A chunk never spans two sequences and is
    never on both sides.  This is the evaluation protocol of Sarkar et al. (2021): chunks of
    the temporal window for the temporal model, ``chunk_size=1`` (a per-frame shuffle) for the
    linear model, 10 splits of 80/20.

    Use :meth:`chunk_ids` as the ``groups`` of ``fit`` and ``predict`` so that no test frame
    sees train frames as temporal context (:func:`evaluate_lifter` does this).

    Parameters
    ----------
    chunk_size : int
        Frames per chunk, at least 1.
    n_splits : int, default=10
        Number of random splits.
    test_size : float or int, default=0.2
        A float in (0, 1) is the fraction of chunks in the test set (rounded up, as
        :class:`~sklearn.model_selection.ShuffleSplit` does); an int is the number of test
        chunks.  Both sides get at least one chunk.
    gap : int, default=0
        Frames dropped from the train set next to each train/test border, within a sequence:
        no train frame is within ``gap`` frames of a test frame.  The test set keeps every
        frame of its chunks, so the test fraction stays as asked; the train set loses up to
        ``gap`` frames on each side of every test chunk.
    random_state : int, RandomState instance or None, default=None
        Seeds the shuffles; an int gives the same splits on every call of :meth:`split`.

    See Also
    --------
    evaluate_lifter : Repeated evaluation on these splits.
    sklearn.model_selection.ShuffleSplit : The per-sample version.
    sklearn.model_selection.GroupShuffleSplit : Whole groups (here: whole sequences) per side.

    Examples
    --------
    >>> import numpy as np
    >>> from sklift.model_selection import ChunkShuffleSplit
    >>> X = np.zeros((10, 2))
    >>> cv = ChunkShuffleSplit(chunk_size=2, n_splits=2, test_size=0.2, random_state=0)
    >>> cv.chunk_ids(X, groups=[0] * 5 + [1] * 5)
    array([0, 0, 1, 1, 2, 3, 3, 4, 4, 5])
    >>> for train, test in cv.split(X):
    ...     print(test)
    [4 5]
    [0 1]
    """

    # The splitter uses the sequence ids: request them by default in metadata routing.
    __metadata_request__split = {"groups": True}

    def __init__(self, chunk_size, n_splits=10, *, test_size=0.2, gap=0, random_state=None):
        self.chunk_size = chunk_size
        self.n_splits = n_splits
        self.test_size = test_size
        self.gap = gap
        self.random_state = random_state

    def _validate(self):
        chunk_size = _check_int(self.chunk_size, "chunk_size", 1)
        n_splits = _check_int(self.n_splits, "n_splits", 1)
        gap = _check_int(self.gap, "gap", 0)
        test_size = self.test_size
        if isinstance(test_size, numbers.Integral) and not isinstance(test_size, bool):
            if test_size < 1:
                raise ValueError(f"An int test_size is a number of chunks >= 1, got {test_size}.")
        elif isinstance(test_size, numbers.Real) and not isinstance(test_size, bool):
            if not 0.0 < test_size < 1.0:
                raise ValueError(
                    f"A float test_size is a fraction of chunks in (0, 1), got {test_size}."
                )
        else:
            raise ValueError(
                f"test_size must be a float in (0, 1) or an int >= 1, got {test_size!r}."
            )
        return chunk_size, n_splits, gap

    def _layout(self, X, groups, chunk_size):
        """Row -> chunk id, and the start and stop row of each row's sequence."""
        n_samples = _num_samples(X)
        groups = sequence_ids(X, groups)
        starts, stops = sequence_bounds(groups, n_samples)
        lengths = stops - starts
        seq = np.repeat(np.arange(len(starts)), lengths)
        position = np.arange(n_samples) - starts[seq]
        chunks_per_seq = -(-lengths // chunk_size)
        offset = np.concatenate([[0], np.cumsum(chunks_per_seq)[:-1]])
        chunk = offset[seq] + position // chunk_size
        return chunk, starts[seq], stops[seq], int(chunks_per_seq.sum()), len(starts)

    def chunk_ids(self, X, groups=None):
        """The chunk of each row: ids 0, 1, ... in row order, unique across sequences.

        Parameters
        ----------
        X : array-like of shape (n_frames, n_features)
            Rows in time order (only their number is used).
        groups : array-like of shape (n_frames,), default=None
            Sequence id per row; None means one sequence.

        Returns
        -------
        chunk_ids : ndarray of int of shape (n_frames,)
            Pass them as the ``groups`` of ``fit`` and ``predict``: each chunk is then its own
            sequence.

        See Also
        --------
        split : The train and test rows, made of whole chunks.
        evaluate_lifter : Passes these ids to ``fit`` and ``predict``.

        Examples
        --------
        >>> import numpy as np
        >>> from sklift.model_selection import ChunkShuffleSplit
        >>> ChunkShuffleSplit(chunk_size=3).chunk_ids(np.zeros((7, 1)))
        array([0, 0, 0, 1, 1, 1, 2])
        """
        chunk_size = _check_int(self.chunk_size, "chunk_size", 1)
        return self._layout(X, groups, chunk_size)[0]

    def get_n_splits(self, X=None, y=None, groups=None):
        """Number of splits.

        Parameters
        ----------
        X, y, groups : object
            Ignored, for API compatibility.

        Returns
        -------
        n_splits : int
            The ``n_splits`` parameter.

        Examples
        --------
        >>> from sklift.model_selection import ChunkShuffleSplit
        >>> ChunkShuffleSplit(chunk_size=135).get_n_splits()
        10
        """
        return _check_int(self.n_splits, "n_splits", 1)

    def split(self, X, y=None, groups=None):
        """Generate train and test row indices, chunk by chunk.

        Parameters
        ----------
        X : array-like of shape (n_frames, n_features)
            Rows in time order.
        y : object
            Ignored, for API compatibility.
        groups : array-like of shape (n_frames,), default=None
            Sequence id per row; contiguous rows with one id are a sequence. None means one
            sequence.

        Yields
        ------
        train : ndarray of int
            Sorted train rows.
        test : ndarray of int
            Sorted test rows.

        Raises
        ------
        ValueError
            If there are fewer than two chunks, ``test_size`` leaves a side without chunks, or
            ``gap`` leaves no train frame.

        Examples
        --------
        >>> import numpy as np
        >>> from sklift.model_selection import ChunkShuffleSplit
        >>> cv = ChunkShuffleSplit(chunk_size=5, n_splits=1, test_size=0.5, random_state=0)
        >>> train, test = next(cv.split(np.zeros((10, 1))))
        >>> test
        array([5, 6, 7, 8, 9])
        """
        X, y = indexable(X, y)
        yield from self._iter_indices(X, y, groups)

    def _iter_indices(self, X, y=None, groups=None):
        chunk_size, n_splits, gap = self._validate()
        chunk, seq_start, seq_stop, n_chunks, n_seq = self._layout(X, groups, chunk_size)
        n_samples = chunk.shape[0]
        if n_chunks < 2:
            raise ValueError(
                f"ChunkShuffleSplit needs at least 2 chunks; {n_samples} frame(s) in {n_seq} "
                f"sequence(s) with chunk_size={chunk_size} give {n_chunks}. Use a smaller "
                "chunk_size."
            )
        if isinstance(self.test_size, numbers.Integral):
            n_test = int(self.test_size)
        else:
            n_test = int(np.ceil(self.test_size * n_chunks))
        if n_test >= n_chunks:
            raise ValueError(
                f"test_size={self.test_size} puts {n_test} of the {n_chunks} chunks "
                f"(chunk_size={chunk_size}, {n_samples} frames) in the test set and none in the "
                "train set; use a smaller test_size or chunk_size."
            )
        rng = check_random_state(self.random_state)
        rows = np.arange(n_samples)
        for _ in range(n_splits):
            test_chunk = np.zeros(n_chunks, dtype=bool)
            test_chunk[rng.permutation(n_chunks)[:n_test]] = True
            is_test = test_chunk[chunk]
            is_train = ~is_test
            if gap:
                # Count the test rows within [row - gap, row + gap] of the row's sequence.
                count = np.concatenate([[0], np.cumsum(is_test)])
                lo = np.maximum(rows - gap, seq_start)
                hi = np.minimum(rows + gap + 1, seq_stop)
                is_train &= (count[hi] - count[lo]) == 0
                if not is_train.any():
                    raise ValueError(
                        f"gap={gap} removes every train frame (chunk_size={chunk_size}); use a "
                        "smaller gap or a larger chunk_size."
                    )
            yield np.flatnonzero(is_train), np.flatnonzero(is_test)
