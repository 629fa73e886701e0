"""What a fitted lifter knows of its inputs and of its own errors.

Two things a lab needs before it trusts lifted 3D:

- **the inputs look like the training inputs**: :func:`input_profile` keeps, at ``fit``, the
  size of the animal in the view's units and the range of every aligned input feature;
  :func:`check_inputs` refuses, at ``predict``, inputs whose scale is far from it (pixels
  given to a floor-mm model, metres to mm) and warns, once per call, with the fraction of
  frames that fall outside the training range;
- **how far off each lifted coordinate may be**: :func:`fit_depth_std` is fitted on frames
  held out *after* the training frames (:func:`calibration_rows`, a forward split), so its
  standard deviations describe the error on later frames, which is what a lab lifts.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy import optimize, stats
from sklearn.neighbors import NearestNeighbors

from sklift.nn._temporal import DEFAULT_WINDOW
from sklift.utils import sequence_bounds

__all__ = ["InputRangeWarning"]

# A body this many times larger or smaller than the training frames' is not the same units.
SCALE_LIMIT = 2.5
# A body centre farther outside the training region than this many body radii (or than the
# region is wide) is not the same coordinate frame.
FAR_SIZES = 4
# Margin around the training range, as a fraction of it, before a frame counts as outside.
RANGE_MARGIN = 0.1
# Neighbours and the most training rows kept as the reference of the novelty signal.
N_NEIGHBORS = 5
MAX_REFERENCE = 4000
# Nominal coverage at which the standard deviations are calibrated: |error| <= z * std.
CALIBRATED_COVERAGE = 0.9
# Held-out frames below which no standard deviation is fitted (return_std is then an error).
MIN_CALIBRATION_FRAMES = 20


class InputRangeWarning(UserWarning):
    """Inputs to a fitted lifter fall outside the range of its training inputs.

    :meth:`ViewLifter.predict <sklift.lifting.ViewLifter.predict>` warns with it, once per
    call, with the fraction of frames whose body size (the spread of the 2D keypoints) or
    position lies outside that of the training frames by more than 10 % of their range: a
    larger animal, another arena.  Their lifted 3D is an extrapolation.

    Parameters
    ----------
    message : str
        What is outside the training range, and for which fraction of the frames.

    Examples
    --------
    Turn it into an error in a pipeline that must never extrapolate:

    >>> import warnings
    >>> from sklift.lifting import InputRangeWarning
    >>> with warnings.catch_warnings():
    ...     warnings.simplefilter("error", InputRangeWarning)
    ...     issubclass(InputRangeWarning, UserWarning)
    True
    """

    def __init__(self, message: str) -> None:
        super().__init__(message)


def body_radius(V: np.ndarray) -> np.ndarray:
    """Per frame, the RMS distance of the keypoints from their centroid, ``(n_frames,)``.

    ``V`` is ``(n_frames, n_keypoints, n_dims)``; NaN keypoints are left out, a frame with
    none gives NaN.
    """
    with warnings.catch_warnings(), np.errstate(invalid="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN frames: NaN, no warning
        center = np.nanmean(V, axis=1, keepdims=True)
        return np.sqrt(np.nanmean(np.sum((V - center) ** 2, axis=-1), axis=1))


def input_profile(V: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """What the training frames' 2D looks like: ``(median radius, radius range, centre range)``.

    The radius is :func:`body_radius` (the animal's size in the view's units), its range
    ``(2,)`` is over the frames, and the centre range ``(2, 2)`` (min and max of the body
    centroid's two coordinates) is where in the view the animal was.
    """
    radius = body_radius(V)
    if not np.isfinite(radius).any():
        return np.nan, np.full(2, np.nan), np.full((2, 2), np.nan)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN frames
        center = np.nanmean(V, axis=1)
        return (
            float(np.nanmedian(radius)),
            np.array([np.nanmin(radius), np.nanmax(radius)]),
            np.stack([np.nanmin(center, axis=0), np.nanmax(center, axis=0)]),
        )


def check_inputs(
    V: np.ndarray,
    profile: tuple[float, np.ndarray, np.ndarray],
    *,
    who: str,
    pixels_hint: str,
    stacklevel: int = 3,
) -> None:
    """Refuse inputs at another scale than the training frames'; warn for frames outside.

    Parameters
    ----------
    V : ndarray of shape (n_frames, n_keypoints, 2)
        The view's points as the model measures them (floor mm for a bottom camera).
    profile : tuple
        :func:`input_profile` of the training frames.
    who : str
        The estimator, for the messages.
    pixels_hint : str
        How to give this model pixels (``camera=`` and ``--calibration``).
    stacklevel : int, default=3
        Of the warning: the caller of ``predict``.
    """
    size, radius_range, center_range = profile
    radius = body_radius(V)
    if not (np.isfinite(size) and size > 0 and np.isfinite(radius).any()):
        return
    now = float(np.nanmedian(radius))
    ratio = now / size
    if not (1 / SCALE_LIMIT <= ratio <= SCALE_LIMIT):
        likely = (
            "pixels given to a model of positions in mm, or mm given to a model of pixels"
            if ratio > 1
            else "metres given to a model of mm, or mm given to a model of pixels"
        )
        raise ValueError(
            f"{who}: the keypoints of X2d spread over a body {ratio:.3g} times as large as in "
            f"the training frames (median distance from the body's centroid {now:.4g} against "
            f"{size:.4g} in the model's units); this is more than {SCALE_LIMIT:g}x, so the "
            f"inputs are most likely in other units: {likely}. {pixels_hint} Convert metres to "
            "mm (x 1000). If the animal really is this size, fit the model on its own frames."
        )
    with warnings.catch_warnings(), np.errstate(invalid="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN frames
        center = np.nanmean(V, axis=1)
        lo, hi = center_range
        beyond = np.linalg.norm(np.maximum(lo - center, 0) + np.maximum(center - hi, 0), axis=1)
        far = float(np.nanmedian(beyond)) if np.isfinite(beyond).any() else 0.0
    limit = max(float(np.linalg.norm(hi - lo)), FAR_SIZES * size)
    if far > limit:
        raise ValueError(
            f"{who}: the animal in X2d is a median {far:.4g} (in the model's units) away from "
            f"where every training frame had its centre (x {lo[0]:.4g} to {hi[0]:.4g}, y "
            f"{lo[1]:.4g} to {hi[1]:.4g}), farther than the whole training region is wide: X2d "
            "is most likely in another frame or other units than the model's, such as pixels "
            f"given to a model of floor positions in mm. {pixels_hint} Otherwise express X2d "
            "in the frame of the training data (the same origin and units)."
        )
    with warnings.catch_warnings(), np.errstate(invalid="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN frames
        span = radius_range[1] - radius_range[0]
        size_out = (radius < radius_range[0] - RANGE_MARGIN * span) | (
            radius > radius_range[1] + RANGE_MARGIN * span
        )
        extent = center_range[1] - center_range[0]
        place_out = (
            (center < center_range[0] - RANGE_MARGIN * extent)
            | (center > center_range[1] + RANGE_MARGIN * extent)
        ).any(axis=1)
    for out, what in (
        (
            size_out,
            "a body size (spread of the keypoints) outside that of the training frames: "
            "a larger or smaller animal, or another camera distance",
        ),
        (place_out, "the animal where no training frame had it: another arena or camera placement"),
    ):
        if out.any():
            warnings.warn(
                f"{who}: {out.mean():.1%} of the frames ({int(out.sum())} of {out.size}) show "
                f"{what} (by more than {RANGE_MARGIN:.0%} of the training range). Their lifted "
                "3D is an extrapolation; predict(X, return_std=True) says how sure each lifted "
                "coordinate is.",
                InputRangeWarning,
                stacklevel=stacklevel,
            )


def calibration_rows(groups: ArrayLike, fraction: float, gap: int) -> tuple[np.ndarray, np.ndarray]:
    """The training rows and the later held-out rows, ``(train, held_out)`` boolean masks.

    Rows are frames in time order (several recordings one after the other): the last
    ``fraction`` of the rows is held out, and where the cut falls inside a sequence, the
    ``gap`` frames before it (the lifter's receptive field) are dropped, so no held-out frame
    is lifted from training frames.  Cutting the rows once, rather than each sequence, costs one
    gap however many short sequences a cross-validation split leaves.  Nothing is held out when
    fewer than 2 rows would be, or fewer than 2 would train.
    """
    groups = np.asarray(groups)
    n = len(groups)
    train = np.ones(n, dtype=bool)
    held = np.zeros(n, dtype=bool)
    n_held = int(np.floor(fraction * n))
    cut = n - n_held
    first = cut
    if 0 < cut < n and groups[cut - 1] == groups[cut]:  # the cut is inside a sequence
        starts, _ = sequence_bounds(groups, n)
        first = max(int(starts[np.searchsorted(starts, cut, side="right") - 1]), cut - gap)
    if n_held < 2 or first < 2:
        return train, held
    held[cut:] = True
    train[first:] = False
    return train, held


def calibration_rows_per_camera(
    index: ArrayLike, fraction: float, gap: int
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`calibration_rows` within each camera's rows: the later frames of every camera.

    The rows of one camera (``index``, the camera of each row) are frames in time order, as
    :func:`~sklift.datasets.make_virtual_views` stacks them; holding out the last rows of the
    whole array would hold out whole cameras instead of later frames.
    """
    index = np.asarray(index)
    n = len(index)
    counts = np.bincount(index) if n else np.zeros(0, dtype=int)
    order = np.argsort(index, kind="stable")
    position = np.empty(n, dtype=np.int64)
    position[order] = np.arange(n) - np.repeat(np.cumsum(counts) - counts, counts)
    n_rows = counts[index]
    n_held = np.floor(fraction * n_rows).astype(np.int64)
    first = n_rows - n_held
    usable = (n_held >= 2) & (first - gap >= 2)
    held = usable & (position >= first)
    train = ~usable | (position < first - gap)
    return train, held


def reference_rows(Z: ArrayLike, rng: np.random.RandomState) -> np.ndarray:
    """At most :data:`MAX_REFERENCE` rows of the z-scored training inputs (a seeded draw)."""
    Z = np.nan_to_num(np.asarray(Z, dtype=float))
    if len(Z) > MAX_REFERENCE:
        Z = Z[np.sort(rng.choice(len(Z), MAX_REFERENCE, replace=False))]
    return Z


def novelty(reference: np.ndarray, Z: ArrayLike) -> np.ndarray:
    """How unlike the training inputs each row of ``Z`` is, ``(n_rows,)``.

    The mean Euclidean distance of each z-scored row (NaN as 0, the mean) to its
    :data:`N_NEIGHBORS` nearest rows of ``reference`` (:func:`reference_rows`); rare poses and
    poses the model never saw are far from every training frame.
    """
    k = min(N_NEIGHBORS, len(reference))
    index = NearestNeighbors(n_neighbors=k).fit(reference)
    distance, _ = index.kneighbors(np.nan_to_num(np.asarray(Z, dtype=float)))
    return np.maximum(distance.mean(axis=1), 1e-12)


def receptive_field(lifter: Any) -> int:
    """Frames one output of ``lifter`` sees: its ``window`` or ``filter_widths``, else 1."""
    params = lifter.get_params(deep=True) if hasattr(lifter, "get_params") else {}
    fields = [1]
    for key, value in params.items():
        name = key.rsplit("__", 1)[-1]
        if name == "filter_widths" and value is not None:
            fields.append(int(np.prod([int(w) for w in value])))
        elif name == "window" and isinstance(value, (int, np.integer)) and value >= 1:
            fields.append(int(value))
        elif name == "window" and value is None and params.get(key[:-6] + "filter_widths") is None:
            fields.append(DEFAULT_WINDOW)  # a temporal lifter's own default
    return max(fields)


def fit_depth_std(errors: ArrayLike, novelty: np.ndarray) -> tuple[np.ndarray, float]:
    """The model of the lifted depths' standard deviation: ``scale_j * novelty ** power``.

    Fitted by Gaussian maximum likelihood on the errors ``(n, K)`` (NaN: unknown) of held-out
    later frames, whose novelty (:func:`novelty`) is ``(n,)``: a scale per keypoint, one power;
    then every scale is multiplied by the factor that makes exactly
    :data:`CALIBRATED_COVERAGE` of those errors fall within the nominal interval.  Returns
    ``(log_scale (K,), power)`` for :func:`depth_std`.
    """
    errors = np.asarray(errors, dtype=float)
    log_d = np.log(novelty)[:, None]
    valid = np.isfinite(errors)
    sq = np.where(valid, errors, 0.0) ** 2
    counts = np.maximum(valid.sum(axis=0), 1)

    def log_scales(power: float) -> np.ndarray:
        # For a given power, the maximum-likelihood scale of each keypoint, in closed form.
        mean = (sq * np.exp(-2 * power * log_d)).sum(axis=0) / counts
        return 0.5 * np.log(np.maximum(mean, 1e-24))

    def nll(power: float) -> float:
        log_sigma = log_scales(power)[None, :] + power * log_d
        return float(np.where(valid, log_sigma + 0.5 * sq * np.exp(-2 * log_sigma), 0.0).sum())

    power = float(optimize.minimize_scalar(nll, bounds=(0.0, 3.0), method="bounded").x)
    log_scale = log_scales(power)
    z = stats.norm.ppf(0.5 + CALIBRATED_COVERAGE / 2)
    ratio = np.abs(errors) / depth_std(log_scale, power, novelty)
    ratio = ratio[np.isfinite(ratio)]
    if ratio.size:
        log_scale = log_scale + np.log(
            max(float(np.quantile(ratio, CALIBRATED_COVERAGE)), 1e-12) / z
        )
    return log_scale, power


def depth_std(log_scale: ArrayLike, power: float, novelty: np.ndarray) -> np.ndarray:
    """Standard deviation ``(n, K)`` of the lifted depths, from :func:`fit_depth_std`."""
    return np.exp(np.asarray(log_scale)[None, :] + power * np.log(novelty)[:, None])


# The lifted distance along the lines of sight is right to about this fraction (the prior of
# the height correction when no held-out frames measured it).
DISTANCE_SPREAD = 0.03
# Huber's threshold (in a keypoint's height spreads; 1.345 is the textbook value, 95 %
# efficient under Gaussian errors) and the reweighting steps of distance_scale.
HUBER_C = 1.345
HUBER_STEPS = 10
HUBER_TOL = 1e-7  # the steps stop once no frame's scale moves more than this


def height_profile(poses: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """``(median height (K,), weight (K,))`` of each keypoint over the training poses.

    The weight is one over the squared robust spread of the keypoint's height (1.4826 times
    its median absolute deviation, at least 0.5 mm): the paws and the tail base, which stay
    on the floor, weigh most; the nose, which rears, little.
    """
    z = np.asarray(poses, dtype=float)[..., 2]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a keypoint never seen: NaN
        median = np.nanmedian(z, axis=0)
        spread = 1.4826 * np.nanmedian(np.abs(z - median), axis=0)
    weight = np.where(np.isfinite(spread), 1.0 / np.maximum(spread, 0.5) ** 2, 0.0)
    return np.nan_to_num(median), weight


def distance_scale(
    poses: np.ndarray, center: ArrayLike, median: np.ndarray, weight: np.ndarray, prior: float
) -> np.ndarray:
    """Per frame, the scale ``s`` about the camera centre that best fits the typical heights.

    Every point ``C + s (P - C)`` projects to the same pixel as ``P``, so ``s`` moves the whole
    pose along the lines of sight.  It minimises ``sum_k rho(sqrt(w_k) (z_k(s) - h_k)) + prior
    * (s - 1) ** 2``, ``rho`` Huber's loss at ``HUBER_C`` of a keypoint's height spread
    (``prior`` is one over the squared relative error of the lifted distance), by iteratively
    reweighted least squares from the least-squares scale, each step in closed form for all
    frames at once (at most ``HUBER_STEPS``, until no scale moves more than ``HUBER_TOL``).
    A keypoint far from its typical height in a frame (a paw lifted, the animal rearing) so
    pulls the distance no more than one at ``HUBER_C`` spreads: on
    ``benchmarks/bench_cameras.py`` (seed 0) the worst real camera went from 9.9 to 8.8 mm
    against the plain least squares.  ``poses`` (n, K, 3), ``center`` (n, 3) or (3,); returns
    ``(n,)``.
    """
    center = np.broadcast_to(np.asarray(center, dtype=float), (len(poses), 3))
    a = poses[..., 2] - center[:, 2:3]
    b = median[None, :] - center[:, 2:3]
    w0 = np.where(np.isfinite(a), weight[None, :], 0.0)
    a = np.nan_to_num(a)
    root = np.sqrt(w0)
    s = ((w0 * a * b).sum(axis=1) + prior) / ((w0 * a * a).sum(axis=1) + prior)
    for _ in range(HUBER_STEPS):
        r = root * np.abs(s[:, None] * a - b)  # each height's residual, in its spreads
        w = w0 * np.minimum(1.0, HUBER_C / np.maximum(r, 1e-12))
        s, last = ((w * a * b).sum(axis=1) + prior) / ((w * a * a).sum(axis=1) + prior), s
        if len(s) and np.max(np.abs(s - last)) < HUBER_TOL:
            break
    return s


def on_the_floor(
    poses: np.ndarray, center: ArrayLike, median: np.ndarray, weight: np.ndarray, prior: float
) -> np.ndarray:
    """``poses`` moved along their lines of sight to :func:`distance_scale`'s distance."""
    center = np.broadcast_to(np.asarray(center, dtype=float), (len(poses), 3))
    s = distance_scale(poses, center, median, weight, prior)
    return center[:, None, :] + s[:, None, None] * (poses - center[:, None, :])


def distance_prior(lifted: np.ndarray, truth: np.ndarray, center: np.ndarray) -> float:
    """``1 / var(s_true - 1)``: how well the lifter alone placed poses along the lines of sight.

    ``s_true`` is the scale about the camera centre that takes each lifted pose closest to
    the truth (least squares over its keypoints).
    """
    d = lifted - center[:, None, :]
    e = truth - center[:, None, :]
    ok = np.isfinite(d).all(axis=-1) & np.isfinite(e).all(axis=-1)
    num = np.where(ok[..., None], d * e, 0.0).sum(axis=(1, 2))
    den = np.where(ok[..., None], d * d, 0.0).sum(axis=(1, 2))
    s = num[den > 0] / den[den > 0]
    if s.size < 2:
        return 1.0 / DISTANCE_SPREAD**2
    return 1.0 / max(float(np.mean((s - 1.0) ** 2)), 1e-6)
