"""Reading multi-view detections block by block, without a copy of the whole input.

The orthogonal triangulator reads its detections once, a block of frames at a time, and then
picks the side views of the points whose ``x, y`` were filled out of the input one by one.  A
source wraps what the user passed (a flat array, a 4D array, float32 or float64, or a
DataFrame) and hands out ``(n_cameras, 3, n_keypoints, n_rows)`` float64 blocks (every
coordinate of a camera one vector over the block's points, time last) with the cameras in
the order ``[bottom, *side]``; only the block is ever copied.
"""

from __future__ import annotations

import threading

import numpy as np
import pandas as pd

from sklift.utils import COORDINATE_BOUND, check_multiview

__all__ = ["DetectionSource", "block_starts", "default_block_size", "product"]

# About this many points (frames x keypoints) per block: the per-point temporaries then stay
# within a few MB, and the numpy overhead per block is small against the work.
_POINTS_PER_BLOCK = 1 << 15
_COPY_FRAMES = 256  # rows transposed into a block at a time


def default_block_size(block_size, n_keypoints):
    """Frames per block: ``block_size``, or about ``2**15`` points when it is None."""
    if block_size is not None:
        return int(block_size)
    return max(64, _POINTS_PER_BLOCK // max(int(n_keypoints), 1))


def block_starts(n_frames, block_size):
    """First rows of the blocks of ``block_size`` frames that cover ``n_frames``."""
    return range(0, int(n_frames), int(block_size))


def product(M, basis):
    """``M @ basis`` for ``basis`` (k, n), a point's value whatever the rest of its block.

    One BLAS product, to rounding: OpenBLAS may sum a column at a tile's edge in another order
    (on some CPUs and for ``k`` of 8 or more), which moves its last bits with the block's size.
    A single column gets a second, dummy one: numpy's path for one column is another (gemv).
    """
    if basis.shape[1] == 1:
        return (M @ np.repeat(basis, 2, axis=1))[:, :1]
    return M @ basis


class DetectionSource:
    """Blocks of validated detections, cameras ``[bottom, *side]``.

    Parameters
    ----------
    read : callable
        ``read(rows)`` with a slice or an index array returns the raw rows, an array of any
        numeric dtype ``(n, n_all_cameras, n_keypoints, n_coords)`` or
        ``(n, n_all_cameras * n_keypoints * n_coords)``.
    n_frames : int
    camera_index : list of int
        Positions of ``[bottom, *side]`` on the raw camera axis.
    n_cameras_all, n_keypoints : int
        Layout of the raw rows.
    cameras, keypoints : list of str
        Names, for the error messages (``cameras`` in the order ``[bottom, *side]``).
    has_likelihood : bool
        False for a 4D array with only ``x, y`` (likelihood 1 where both are finite).
    values : ndarray, default=None
        The raw detections as one C-contiguous array, when they are one: :meth:`points` then
        picks single detections out of it instead of reading their rows.
    """

    def __init__(
        self,
        read,
        n_frames,
        camera_index,
        n_cameras_all,
        n_keypoints,
        cameras,
        keypoints,
        *,
        has_likelihood=True,
        values=None,
        scores=(),
    ):
        if int(n_frames) == 0:
            raise ValueError(
                "The detections have 0 frames; triangulation needs at least one frame."
            )
        self._read = read
        self.n_frames = int(n_frames)
        self.camera_index = list(camera_index)
        self.n_cameras_all = int(n_cameras_all)
        self.n_keypoints = int(n_keypoints)
        self.cameras = list(cameras)
        self.keypoints = list(keypoints)
        self.has_likelihood = has_likelihood
        # The highest likelihood per camera: 1 (a probability), or none for SLEAP's scores.
        high = [np.inf if c in set(scores) else 1.0 for c in self.cameras]
        self._max_likelihood = np.asarray(high)[:, None, None]
        self._identity = self.camera_index == list(range(self.n_cameras_all))
        self._flat = None
        if (
            isinstance(values, np.ndarray)
            and values.flags.c_contiguous
            and values.dtype.kind in "fiu"
        ):
            self._flat = values.reshape(-1)

    def read(self, start, stop, *, check=True):
        """Rows ``start:stop`` as float64 ``(1 + n_side, 3, n_keypoints, n)``.

        Cameras ``[bottom, *side]``, then ``x, y, likelihood``, then keypoints and frames: every
        coordinate of a camera is one contiguous vector over the block's points, time last.
        ``check=False`` skips the test for inf pixels (a pass that already read them).
        """
        return self._finish(self._read(slice(start, stop)), start, check)[0]

    def read_finite(self, start, stop):
        """:meth:`read`, every detection without finite pixels made unreliable.

        Returns the block and ``isfinite(x + y)`` of every detection, ``(1 + n_side, K, n)``,
        or None when every one is finite.  The pixels of the detections that are not finite
        are set to 0 in the block and their likelihood to NaN, so that arithmetic masked by
        the likelihood stays finite and ``likelihood > threshold`` alone says which
        detections are reliable.
        """
        block, finite = self._finish(self._read(slice(start, stop)), start, True)
        if finite is not None:
            bad = ~finite
            block[:, 0][bad] = 0.0
            block[:, 1][bad] = 0.0
            block[:, 2][bad] = np.nan
        return block, finite

    def check_rows(self, start, stop):
        """The test of :meth:`read` for inf pixels alone, on rows ``start:stop``.

        An array of floats is tested in place (inf anywhere, then, if any, the pixels
        exactly); other inputs are read.
        """
        raw = self._read(slice(start, stop))
        if isinstance(raw, np.ndarray) and raw.dtype.kind in "iub":
            return
        if isinstance(raw, np.ndarray) and raw.dtype.kind == "f" and not np.isinf(raw).any():
            return
        self._finish(raw, start, True)

    def read_rows(self, rows):
        """The rows ``rows`` (an increasing index array), as :meth:`read`."""
        return self._finish(self._read(rows), 0, True)[0]

    def points(self, frames, keypoints, cameras):
        """``x, y, likelihood`` of single detections: ``(len(cameras), 3, n)`` float64.

        Parameters
        ----------
        frames, keypoints : ndarray of int of shape (n,)
            The detections' rows (increasing) and keypoints.
        cameras : sequence of int
            Positions in ``[bottom, *side]``.

        The values are those :meth:`read` gives (the same conversion to float64).  A
        C-contiguous array is indexed directly; any other input reads the rows of ``frames``.
        """
        n_c = 3 if self.has_likelihood else 2
        raw_cams = np.asarray([self.camera_index[c] for c in cameras], dtype=np.int64)
        out = np.empty((raw_cams.size, 3, frames.size))
        if self._flat is not None:
            # One gather by flat position, every value of a point together (the rows are
            # read once, in order), rather than numpy's slower 4-index fancy indexing on the
            # (n, cameras, keypoints, coords) view.
            base = (frames * self.n_cameras_all * self.n_keypoints + keypoints) * n_c
            offsets = (raw_cams[:, None] * self.n_keypoints * n_c + np.arange(n_c)).ravel()
            values = self._flat[base[:, None] + offsets]  # (n, cameras * coords)
            out[:, :n_c] = values.T.reshape(raw_cams.size, n_c, frames.size)
        else:
            rows, inverse = np.unique(frames, return_inverse=True)
            block = self.read_rows(rows)  # (C, 3, K, n_rows)
            for i, c in enumerate(cameras):  # cameras, a few
                out[i, :n_c] = block[c, :n_c, keypoints, inverse].T
        if n_c == 2:
            out[:, 2] = 1.0
        return out

    def _finish(self, raw, start, check):
        n = raw.shape[0]
        n_c = 3 if self.has_likelihood else 2
        try:
            raw = np.asarray(raw).reshape(n, self.n_cameras_all, self.n_keypoints, n_c)
        except ValueError as err:
            raise ValueError(f"Detections must be numeric; converting them failed: {err}") from err
        block = np.empty((len(self.camera_index), 3, self.n_keypoints, n))
        try:
            # One transposing copy into place (frames last), converting to float64 on the way,
            # _COPY_FRAMES rows at a time, so that the rows read stay in cache while their
            # values are spread over the block.
            for f0 in range(0, n, _COPY_FRAMES):  # pieces of the block
                rows = raw[f0 : f0 + _COPY_FRAMES]
                part = block[..., f0 : f0 + _COPY_FRAMES]
                if self._identity:
                    np.copyto(part[:, :n_c], rows.transpose(1, 3, 2, 0), casting="unsafe")
                else:
                    for c, cam in enumerate(self.camera_index):  # cameras, a few
                        np.copyto(part[c, :n_c], rows[:, cam].transpose(2, 1, 0), casting="unsafe")
        except (TypeError, ValueError) as err:
            raise ValueError(f"Detections must be numeric; converting them failed: {err}") from err
        if n_c == 2:
            block[:, 2] = 1.0
        finite = self._check(block, start) if check else None
        return block, finite

    def _check(self, block, start):
        """The checks of a block: inf pixels, pixels beyond the bound, likelihoods.

        Returns ``isfinite(x + y)`` of every detection, or None when all are finite.  A
        block's pixels are first reduced to their extremes, two passes without temporaries:
        a NaN among them makes those NaN, and only then is the mask computed.
        """
        if block.size == 0:
            return None
        pixels = block[:, :2].reshape(block.shape[0], -1)
        hi = np.maximum.reduce(pixels, axis=None)
        lo = np.minimum.reduce(pixels, axis=None)
        finite = None
        if not (np.isfinite(hi) and np.isfinite(lo)):
            finite = np.isfinite(np.add(block[:, 0], block[:, 1]))
            # x + y is finite unless x or y is NaN or inf: only the others can hold an inf.
            bad = ~finite
            if np.isinf(block[:, 0][bad]).any() or np.isinf(block[:, 1][bad]).any():
                c, _, k, f = (int(i[0]) for i in np.nonzero(np.isinf(block[:, :2])))
                raise ValueError(
                    f"Detections contain inf pixel coordinates (camera {self.cameras[c]!r}, "
                    f"keypoint {self.keypoints[k]!r}, row {start + f}); use NaN for missing "
                    "points."
                )
            hi = np.fmax.reduce(pixels, axis=None)  # NaN left out
            lo = np.fmin.reduce(pixels, axis=None)
        self._check_values(block, start, hi, lo)
        return finite

    def _check_values(self, block, start, hi, lo):
        """A pixel beyond the plausible bound, or a likelihood that is no probability, named.

        ``hi``, ``lo``: the block's extreme pixels.  Each camera's likelihoods are reduced to
        their extremes (``fmin``, ``fmax``: NaN left out), without temporaries; only a block
        that fails is searched for the detection to name.
        """
        if hi > COORDINATE_BOUND or lo < -COORDINATE_BOUND:
            self._name_far(block, start)
        if not self.has_likelihood:
            return
        lik = block[:, 2].reshape(block.shape[0], -1)
        high = np.fmax.reduce(lik, axis=1)
        if (np.fmin.reduce(lik, axis=1) < 0).any() or (
            (high > self._max_likelihood[:, 0, 0]) | np.isinf(high)
        ).any():
            self._name_likelihood(block, start)

    def _name_far(self, block, start):
        """The error for the first pixel beyond the plausible bound."""
        with np.errstate(invalid="ignore"):
            far = np.abs(block[:, :2]) > COORDINATE_BOUND
        if far.any():
            c, d, k, f = (int(i[0]) for i in np.nonzero(far))
            raise ValueError(
                f"Detections hold {'xy'[d]} = {block[c, d, k, f]:g} (beyond +-"
                f"{COORDINATE_BOUND:g} px: corrupt) at row {start + f}, camera "
                f"{self.cameras[c]!r}, keypoint {self.keypoints[k]!r}; use NaN for a missing "
                "point."
            )

    def _name_likelihood(self, block, start):
        """The error for the first likelihood that is no probability (or score)."""
        lik = block[:, 2]
        with np.errstate(invalid="ignore"):
            bad = (lik < 0) | (lik > self._max_likelihood) | np.isinf(lik)
        if bad.any():
            c, k, f = (int(i[0]) for i in np.nonzero(bad))
            value = lik[c, k, f]
            hint = " Percent-scaled? Divide by 100." if 1 < value <= 100 else ""
            raise ValueError(
                f"Detections hold likelihood {value:g} at row {start + f}, camera "
                f"{self.cameras[c]!r}, keypoint {self.keypoints[k]!r}: a likelihood is a "
                f"probability in [0, 1] (SLEAP's scores: not negative; NaN for none).{hint}"
            )


def _array_reader(arr):
    """``read(rows)`` for an ndarray: the rows as they are (a view for a slice)."""

    def read(rows):
        return arr[rows]

    return read


def _check_columns(columns, cameras, keypoints):
    """The column checks of :func:`sklift.utils.check_multiview`, on the columns alone."""
    if not isinstance(columns, pd.MultiIndex) or columns.nlevels != 3:
        check_multiview(pd.DataFrame(columns=columns))  # raises its error for this layout
    cols = columns.remove_unused_levels()
    cams_in = list(dict.fromkeys(cols.get_level_values(0)))
    kps_in = list(dict.fromkeys(cols.get_level_values(1)))
    coords_in = set(cols.get_level_values(2))
    if not {"x", "y", "likelihood"} <= coords_in:
        check_multiview(pd.DataFrame(columns=columns))  # the error for missing coords
    missing_c = [c for c in cameras if c not in cams_in]
    if missing_c:
        raise ValueError(
            f"Camera(s) {missing_c} are not in the detections, which have cameras {cams_in}."
        )
    missing_k = [k for k in keypoints if k not in kps_in]
    if missing_k:
        raise ValueError(
            f"Keypoint(s) {missing_k} are not in the detections, which have keypoints {kps_in}."
        )
    present = set(cols)
    absent = [
        (c, k)
        for c in cameras
        for k in keypoints
        if any((c, k, coord) not in present for coord in ("x", "y", "likelihood"))
    ]
    if absent:
        raise ValueError(
            f"Every camera must have every keypoint; missing (camera, keypoint) pairs: "
            f"{absent[:5]}{' ...' if len(absent) > 5 else ''}."
        )


def frame_source(X, cameras, keypoints):
    """A source over a DataFrame with column MultiIndex ``(camera, keypoint, coord)``."""
    _check_columns(X.columns, cameras, keypoints)
    cols = X.columns
    wanted = [
        (c, k, coord) for c in cameras for k in keypoints for coord in ("x", "y", "likelihood")
    ]
    positions = []
    for key in wanted:
        loc = cols.get_loc(key)
        if not isinstance(loc, (int, np.integer)):
            raise ValueError(
                f"The detections have the column {key} more than once; each (camera, keypoint, "
                "coord) must be one column."
            )
        positions.append(int(loc))
    positions = np.asarray(positions)
    numeric = all(pd.api.types.is_numeric_dtype(X.dtypes.iloc[p]) for p in positions)
    lock = threading.Lock()  # pandas' indexing caches are not made for threads

    def read(rows):
        with lock:
            part = X.iloc[rows, positions]
            if not numeric:
                raw = part
                part = part.apply(pd.to_numeric, errors="coerce")
                text = part.isna().to_numpy() & raw.notna().to_numpy()
                if text.any():  # a text cell is no missing point: only an empty one is
                    r, j = (int(i[0]) for i in np.nonzero(text))
                    raise ValueError(
                        f"Detections column {raw.columns[j]} holds {raw.iat[r, j]!r} at row "
                        f"{raw.index[r]!r}, which is not a number; a missing point is NaN (an "
                        "empty cell)."
                    )
            return part.to_numpy(dtype=np.float64)

    n_cams = len(cameras)
    source = X.attrs.get("source")
    scores = [
        c for c in cameras if (source.get(c) if isinstance(source, dict) else source) == "sleap"
    ]
    return DetectionSource(
        read,
        len(X),
        list(range(n_cams)),
        n_cams,
        len(keypoints),
        cameras,
        keypoints,
        scores=scores,
    )


def array_source(X, names, wanted, keypoints=None):
    """A source over a flat ``(n_frames, n_cameras * n_keypoints * 3)`` or a 4D array.

    Parameters
    ----------
    X : ndarray or DataFrame
        A flat DataFrame (string columns) is read as its values, a block at a time.
    names : list of str
        Names of the raw camera axis.
    wanted : list of str
        ``[bottom, *side]``.
    keypoints : list of str, default=None
        Names for the error messages (default ``kp0, kp1, ...``).
    """
    if isinstance(X, pd.DataFrame):
        frame = X
        lock = threading.Lock()

        def read(rows):
            try:
                with lock:
                    return frame.iloc[rows].to_numpy(dtype=np.float64)
            except (TypeError, ValueError) as err:
                raise ValueError(
                    f"X must be numeric; converting it to float failed: {err}"
                ) from err

        n_cols = X.shape[1]
        ndim, n_coords = 2, 3
    else:
        read = _array_reader(X)
        ndim = X.ndim
        n_cols = int(np.prod(X.shape[1:])) if ndim > 1 else 0
        n_coords = X.shape[-1] if ndim == 4 else 3
    n_cams = len(names)
    if ndim == 4:
        if X.shape[-1] not in (2, 3) or X.shape[1] != n_cams:
            raise ValueError(
                "Multi-view detections must be a DataFrame with column MultiIndex (camera, "
                "keypoint, coord) or an array of shape (n_frames, n_cameras, n_keypoints, 3); "
                f"got an array of shape {X.shape} for the {n_cams} cameras {names}."
            )
        n_kp = X.shape[2]
    else:
        if n_cols % (3 * n_cams):
            raise ValueError(
                f"X must have n_cameras * n_keypoints * 3 columns (x, y, likelihood per camera "
                f"and keypoint, camera-major) for the {n_cams} cameras {names}; got {n_cols} "
                f"column(s), not a multiple of {3 * n_cams}."
            )
        n_kp = n_cols // (3 * n_cams)
    kps = [f"kp{i}" for i in range(n_kp)] if keypoints is None else list(keypoints)
    return DetectionSource(
        read,
        X.shape[0],
        [names.index(c) for c in wanted],
        n_cams,
        n_kp,
        wanted,
        kps,
        has_likelihood=n_coords == 3,
        values=None if isinstance(X, pd.DataFrame) else X,
    )
