"""The data of a height calibration: marker heights and floor positions from detections.

:func:`height_calibration_data` builds what :class:`~sklift.cameras.HeightCalibrator` fits on;
:func:`_check_enough` refuses a likelihood threshold that leaves too few detections
(:class:`TooFewDetectionsError`, which the command line rephrases with its option's name).
"""

from __future__ import annotations

import numbers
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from sklift.utils import check_multiview

if TYPE_CHECKING:
    import pandas as pd

    from sklift.cameras._floor import FloorHomography

__all__ = ["TooFewDetectionsError", "height_calibration_data"]


def _min_heights(degree: int) -> int:
    """The fewest distinct heights that determine a height polynomial of ``degree``."""
    return 2 if degree == 1 else 3


def _check_heights(heights: Any, n_markers: int | None = None) -> np.ndarray:
    expected = f"heights must be a 1D sequence of marker heights in mm, got {heights!r}."
    try:
        h = np.atleast_1d(np.asarray(heights, dtype=float))
    except (TypeError, ValueError):
        raise ValueError(expected) from None
    if h.ndim != 1 or h.size < 1 or not np.isfinite(h).all():
        raise ValueError(expected)
    if n_markers is not None and h.size != n_markers:
        raise ValueError(f"Got {h.size} heights for {n_markers} marker keypoints.")
    return h


def _check_base(keypoints: list[str], base: str) -> None:
    if base not in keypoints:
        raise ValueError(
            f"The calibration detections have no keypoint {base!r} (the cylinder's base, seen "
            f"by the bottom camera); keypoints are {keypoints}. Pass base=..."
        )


def _calibration_keypoints(
    keypoints: list[str], base: str, markers: Any, n_heights: int
) -> list[str]:
    _check_base(keypoints, base)
    if markers is None:
        markers = [k for k in keypoints if k != base]
    else:
        markers = [markers] if isinstance(markers, str) else [str(m) for m in markers]
        unknown = [m for m in markers if m not in keypoints]
        if unknown:
            raise ValueError(f"Unknown marker keypoint(s) {unknown}; keypoints are {keypoints}.")
    if len(markers) != n_heights:
        raise ValueError(
            f"Got {n_heights} heights for the {len(markers)} marker keypoints {markers}; give "
            "one height per marker, in the same order."
        )
    return markers


def _marker_heights(
    keypoints: list[str], base: str, heights: Any, markers: Any
) -> tuple[list[str], np.ndarray]:
    """The marker keypoints and their heights (mm), from a mapping or from ``markers``."""
    if not isinstance(heights, Mapping):
        h = _check_heights(heights)
        return _calibration_keypoints(keypoints, base, markers, h.size), h
    if markers is not None:
        raise ValueError(
            "heights is a mapping {marker: height}, which names the markers: pass markers=None."
        )
    names = list(heights)
    if not names:
        raise ValueError("heights must map marker keypoints to heights in mm, got an empty dict.")
    h = _check_heights(list(heights.values()))
    _check_base(keypoints, base)
    unknown = [m for m in names if m not in keypoints or m == base]
    if unknown:
        raise ValueError(
            f"heights names marker keypoint(s) {unknown} that are not markers of the "
            f"calibration detections, whose keypoints are {keypoints} (base {base!r})."
        )
    return [str(m) for m in names], h


def heights_by_marker(heights: ArrayLike, markers: str | Sequence[str] | None) -> Any:
    """``heights`` as ``{marker: height}`` when ``markers`` names them, else as given.

    What :func:`~sklift.cameras.calibrate_heights` takes from callers that keep a separate
    list of markers (the command line's ``--markers``, ``from_calibration(markers=...)``).

    Parameters
    ----------
    heights : array-like of shape (n_markers,)
        Marker heights in mm, in the order of ``markers``.
    markers : str, sequence of str or None
        The marker keypoints; None leaves ``heights`` as they are (in the order of the
        detections' keypoints other than the base).

    Returns
    -------
    heights : dict of str to float or array-like
        The mapping, or ``heights`` itself when ``markers`` is None.

    Examples
    --------
    >>> from sklift.cameras._height_data import heights_by_marker
    >>> heights_by_marker([10.0, 40.0], ["low", "high"])
    {'low': 10.0, 'high': 40.0}
    """
    if markers is None:
        return heights
    names = [markers] if isinstance(markers, str) else [str(m) for m in markers]
    h = _check_heights(heights)
    if h.size != len(names):
        raise ValueError(
            f"Got {h.size} heights for the {len(names)} marker keypoints {names}; give one "
            "height per marker, in the same order."
        )
    if len(set(names)) != len(names):
        raise ValueError(f"The marker keypoints must be unique, got {names}.")
    return dict(zip(names, h.tolist(), strict=True))


def _floor_xy(floor_map: Any, pixels: np.ndarray) -> np.ndarray:
    if not hasattr(floor_map, "transform"):
        raise ValueError(
            "floor_map must map bottom-camera pixels to floor mm with a transform method (a "
            f"FloorHomography from fit_floor_homography), got {type(floor_map).__name__}."
        )
    return np.asarray(floor_map.transform(pixels), dtype=float)


@dataclass(frozen=True)
class _Recording:
    """A calibration recording's validated detections and who is who in it (as given).

    ``values`` is ``(n_frames, n_cameras, n_keypoints, 3)`` (``check_multiview``), ``cameras``
    and ``keypoints`` name its axes; ``heights`` (an array, or a mapping ``{marker: height}``),
    ``bottom``, ``base`` and ``markers`` are the user's, checked where they are used.
    """

    values: np.ndarray
    cameras: list[str]
    keypoints: list[str]
    heights: Any
    bottom: str
    base: str
    markers: Any

    def marker_heights(self) -> tuple[list[str], np.ndarray]:
        """The marker keypoints and their heights in mm (checked)."""
        return _marker_heights(self.keypoints, self.base, self.heights, self.markers)

    def side(self, camera: str, markers: Sequence[str]) -> np.ndarray:
        """``(n_frames, n_markers, 3)``: the side camera's detections of ``markers``."""
        columns = [self.keypoints.index(m) for m in markers]
        return self.values[:, self.cameras.index(camera)][:, columns]

    def bottom_base(self) -> np.ndarray:
        """``(n_frames, 3)``: the bottom camera's detections of the base."""
        return self.values[:, self.cameras.index(self.bottom), self.keypoints.index(self.base)]


def height_calibration_data(
    detections: pd.DataFrame | ArrayLike,
    camera: str,
    floor_map: FloorHomography,
    heights: Mapping[str, float] | ArrayLike,
    *,
    bottom: str = "bottom",
    base: str = "base",
    markers: Sequence[str] | None = None,
    likelihood_threshold: float = 0.95,
    return_groups: bool = False,
) -> tuple[np.ndarray, np.ndarray] | tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Training data for one side camera's :class:`HeightCalibrator`.

    Each frame of a calibration recording shows the cylinder at one place; the bottom camera
    sees its base, which ``floor_map`` places on the floor, and the side camera sees its
    markers at the known ``heights``.  Every marker detection with a likelihood above
    ``likelihood_threshold`` in a frame whose base the bottom camera detects above the same
    threshold gives one row ``[v, x, y]`` and its height.

    Parameters
    ----------
    detections : DataFrame or array-like of shape (n_frames, n_cameras, n_keypoints, 3)
        Multi-view detections of the calibration recording (column MultiIndex ``(camera,
        keypoint, coord)``), such as ``simulate_calibration_session().detections``.
    camera : str
        The side camera.
    floor_map : FloorHomography
        Bottom-camera pixels to floor mm (:func:`fit_floor_homography`).
    heights : dict of str to float, or array-like of shape (n_markers,)
        Marker heights in mm: a mapping ``{marker keypoint: height}`` (which names the
        markers), or an array in the order of ``markers``.
    bottom : str, default="bottom"
        The bottom camera.
    base : str, default="base"
        The keypoint of the cylinder's base.
    markers : sequence of str, default=None
        The marker keypoints, in the order of an array ``heights``; default every keypoint but
        ``base``, in the detections' order.  None with a mapping ``heights``.
    likelihood_threshold : float, default=0.95
        Detections at or below it are left out.
    return_groups : bool, default=False
        Also return the frame (cylinder position) of each row, for grouped cross-validation.

    Returns
    -------
    X : ndarray of shape (n_samples, 3)
        ``[v, x, y]``: the marker's pixel row in ``camera`` and the cylinder's floor position.
    y : ndarray of shape (n_samples,)
        The marker's height in mm.
    groups : ndarray of shape (n_samples,) of int
        Only with ``return_groups``: the frame index.

    See Also
    --------
    HeightCalibrator : The model.
    calibrate_heights : Data and fit for every side camera.

    Examples
    --------
    >>> from sklift.cameras import fit_floor_homography, height_calibration_data
    >>> from sklift.datasets import simulate_calibration_session
    >>> calib = simulate_calibration_session(n_positions=10, random_state=0)
    >>> floor = fit_floor_homography(calib.floor_pixels, calib.floor_points)
    >>> X, y = height_calibration_data(calib.detections, "side2", floor, calib.heights)
    >>> sorted(set(y.tolist()))
    [10.0, 40.0, 70.0]
    """
    recording = _Recording(*check_multiview(detections), heights, bottom, base, markers)
    X, y, groups = _calibration_data(recording, camera, floor_map, likelihood_threshold)
    if return_groups:
        return X, y, groups
    return X, y


class TooFewDetectionsError(ValueError):
    """Too few calibration detections of a side camera pass the likelihood threshold.

    A ValueError that keeps its numbers, so that a caller (the command line) can say it in
    its own terms with :meth:`describe`.  ``counts`` holds ``camera``, ``threshold``,
    ``n_passed`` (marker detections used), ``n_heights`` (their distinct heights),
    ``min_heights`` (the fewest the polynomial needs), ``n_finite`` (marker detections with
    a finite row, whatever their likelihood), ``max_marker`` and ``max_base`` (the highest
    likelihood of the side camera's markers and of the bottom camera's base), ``bottom`` and
    ``base``.

    Parameters
    ----------
    counts : dict
        The numbers above.
    option : str, default="likelihood_threshold"
        The name the message gives the threshold.

    See Also
    --------
    calibrate_heights : Raises it.

    Examples
    --------
    >>> from sklift.cameras import TooFewDetectionsError, calibrate_heights, fit_floor_homography
    >>> from sklift.datasets import simulate_calibration_session
    >>> calib = simulate_calibration_session(n_positions=10, random_state=0)
    >>> floor = fit_floor_homography(calib.floor_pixels, calib.floor_points)
    >>> try:
    ...     calibrate_heights(calib.detections, calib.heights, floor, likelihood_threshold=1.0)
    ... except TooFewDetectionsError as err:
    ...     print(err.counts["camera"], err.counts["n_passed"])
    side1 0
    """

    def __init__(self, counts: Mapping[str, Any], option: str = "likelihood_threshold") -> None:
        super().__init__(counts, option)
        self.counts = dict(counts)
        self.option = option

    def __str__(self) -> str:
        return self.describe(self.option)

    def describe(self, option: str) -> str:
        """The message, naming the threshold as ``option``.

        Parameters
        ----------
        option : str
            How the caller names the likelihood threshold: ``"likelihood_threshold"`` for a
            keyword, ``"--likelihood-threshold"`` for the command line.

        Returns
        -------
        message : str
            What was found and what to lower.
        """
        c = self.counts
        return (
            f"Height calibration of camera {c['camera']!r}: {c['n_passed']} of its "
            f"{c['n_finite']} marker detections pass {option}={c['threshold']:g}, at "
            f"{c['n_heights']} distinct height(s), and the polynomial needs markers at "
            f"{c['min_heights']} or more heights (a detection counts if its likelihood is "
            f"above the threshold and the bottom camera {c['bottom']!r} sees the base "
            f"{c['base']!r} above it in the same frame). The likelihoods reach "
            f"{c['max_marker']:.6g} for the markers and {c['max_base']:.6g} for the base: "
            f"lower {option}."
        )


def _highest(likelihoods: np.ndarray) -> float:
    """The highest finite likelihood, NaN if there is none."""
    finite = likelihoods[np.isfinite(likelihoods)]
    return float(finite.max()) if finite.size else float("nan")


def _check_enough(
    recording: _Recording, camera: str, threshold: float, y: np.ndarray, degree: int
) -> None:
    """Raise :class:`TooFewDetectionsError` if the threshold leaves too few heights of ``y``.

    Only when the threshold is what left them out: with too few markers whatever their
    likelihood, :class:`HeightCalibrator` says so itself.
    """
    need = _min_heights(degree)
    n_heights = np.unique(y).size
    if n_heights >= need:
        return
    markers, heights = recording.marker_heights()
    s = recording.side(camera, markers)
    finite = np.isfinite(s[..., 1])
    if np.unique(heights[np.nonzero(finite)[1]]).size < need:
        return  # the markers themselves are too few
    raise TooFewDetectionsError(
        {
            "camera": camera,
            "threshold": float(threshold),
            "n_passed": int(y.size),
            "n_heights": int(n_heights),
            "min_heights": need,
            "n_finite": int(finite.sum()),
            "max_marker": _highest(s[..., 2]),
            "max_base": _highest(recording.bottom_base()[:, 2]),
            "bottom": recording.bottom,
            "base": recording.base,
        }
    )


def _calibration_data(
    recording: _Recording, camera: str, floor_map: Any, threshold: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`height_calibration_data` on validated detections; returns ``X, y, groups``."""
    cameras, bottom = recording.cameras, recording.bottom
    for name, what in ((camera, "side camera"), (bottom, "bottom camera")):
        if name not in cameras:
            raise ValueError(
                f"The {what} {name!r} is not in the calibration detections, which have cameras "
                f"{cameras}."
            )
    if camera == bottom:
        raise ValueError(f"camera must be a side camera, not the bottom camera {bottom!r}.")
    markers, h = recording.marker_heights()
    if isinstance(threshold, bool) or not isinstance(threshold, numbers.Real):
        raise ValueError(f"likelihood_threshold must be a number, got {threshold!r}.")
    b = recording.bottom_base()  # (n_frames, 3)
    s = recording.side(camera, markers)  # (n_frames, n_markers, 3)
    xy = _floor_xy(floor_map, b[:, :2])
    ok = (
        (b[:, 2] > threshold)[:, None]
        & np.isfinite(xy).all(axis=1)[:, None]
        & (s[..., 2] > threshold)
        & np.isfinite(s[..., 1])
    )
    frames, marker = np.nonzero(ok)
    X = np.column_stack([s[frames, marker, 1], xy[frames]])
    return X, h[marker], frames
