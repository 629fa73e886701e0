"""The orthogonal triangulator's settings, spelled once.

:class:`OrthogonalSettings` holds every setting of the method, its default and what it may be
(``_parameter_constraints``); :class:`OrthogonalTriangulator` takes its constraints from it,
:func:`triangulate_orthogonal` takes a settings object (or the same keywords), and the
calibration file holds the settings named in ``FILE_SETTINGS``.
"""

from __future__ import annotations

import dataclasses
import numbers
from typing import Any, ClassVar

from sklearn.utils._param_validation import Interval, StrOptions

from sklift.cameras._camera import Camera
from sklift.utils._settings import SettingsMixin

__all__ = ["OrthogonalSettings"]


@dataclasses.dataclass(frozen=True)
class OrthogonalSettings(SettingsMixin):
    """The settings of the orthogonal triangulation, in one frozen object.

    What :class:`OrthogonalTriangulator` takes besides its calibration, and
    :func:`triangulate_orthogonal` as ``settings`` (or as keywords of the same names).  Each
    setting is described, with the measurements behind its default, in
    :class:`OrthogonalTriangulator`.

    Parameters
    ----------
    bottom : str, default="bottom"
        Name of the bottom camera.
    cameras : sequence of str, default=None
        Names of the cameras on the camera axis of array input (default
        ``[bottom, *height_calibrators]``); ignored for a DataFrame.
    keypoints : sequence of str, default=None
        Keypoint names for array input, or the keypoints to use from a DataFrame.
    likelihood_threshold : float in [0, 1], default=0.95
        A side-camera detection is used when its likelihood exceeds it.
    bottom_threshold : float in [0, 1] or None, default=0.6
        A bottom-camera detection is used when its likelihood exceeds it; None uses
        ``likelihood_threshold``.
    fill : {"ewma", "linear"} or None, default="ewma"
        How points without a reliable view are filled over time; None leaves them NaN.
    span : float, default=5
        Span in frames of the EWMA.
    max_gap : int, default=None
        Longest gap (frames) that is filled; None fills all.
    parallax_correction : bool, default=False
        Correct ``x, y`` for the bottom camera's parallax; needs ``bottom_camera``.
    bottom_camera : Camera or array-like of shape (3,), default=None
        The bottom camera, or its optical centre in mm.
    outlier_threshold : float, default=None
        Leave out side views whose heights disagree by more than this (mm).
    side_tolerance : float or None, default=7.5
        Reject a bottom detection that the side views put further than this (mm) from
        their lines of sight; None keeps every one.
    max_speed : float or None, default=25.0
        Reject bottom detections that jump away and back faster than this (mm per frame);
        None keeps every one.
    block_size : int, default=None
        Frames per block (None: about 32 000 points per block).
    n_jobs : int, default=None
        Threads; None is 1, -1 all the cores this process may use.

    See Also
    --------
    OrthogonalTriangulator : The transformer, whose parameters these are.
    triangulate_orthogonal : The function, which takes them as ``settings``.

    Examples
    --------
    >>> from sklift.triangulation import OrthogonalSettings
    >>> settings = OrthogonalSettings(max_speed=30.0)
    >>> settings.max_speed, settings.side_tolerance
    (30.0, 7.5)
    >>> settings.replace(fill=None).fill is None
    True
    """

    bottom: str = "bottom"
    cameras: Any = None
    keypoints: Any = None
    likelihood_threshold: float = 0.95
    bottom_threshold: float | None = 0.6
    fill: str | None = "ewma"
    span: float = 5
    max_gap: int | None = None
    parallax_correction: bool = False
    bottom_camera: Any = None
    outlier_threshold: float | None = None
    side_tolerance: float | None = 7.5
    max_speed: float | None = 25.0
    block_size: int | None = None
    n_jobs: int | None = None

    _method: ClassVar[str] = "the orthogonal triangulation"
    _parameter_constraints: ClassVar[dict] = {
        "bottom": [str],
        "cameras": ["array-like", None],
        "keypoints": ["array-like", None],
        "likelihood_threshold": [Interval(numbers.Real, 0, 1, closed="both")],
        "bottom_threshold": [Interval(numbers.Real, 0, 1, closed="both"), None],
        "fill": [StrOptions({"ewma", "linear"}), None],
        "span": [Interval(numbers.Real, 1, None, closed="left")],
        "max_gap": [Interval(numbers.Integral, 1, None, closed="left"), None],
        "parallax_correction": ["boolean"],
        "bottom_camera": [Camera, "array-like", None],
        "outlier_threshold": [Interval(numbers.Real, 0, None, closed="neither"), None],
        "side_tolerance": [Interval(numbers.Real, 0, None, closed="neither"), None],
        "max_speed": [Interval(numbers.Real, 0, None, closed="neither"), None],
        "block_size": [Interval(numbers.Integral, 1, None, closed="left"), None],
        # joblib's meaning: a number of threads, or -1 for all cores (0 means nothing).
        "n_jobs": [
            Interval(numbers.Integral, 1, None, closed="left"),
            Interval(numbers.Integral, None, -1, closed="right"),
            None,
        ],
    }

    # The settings a calibration file holds (the others describe a recording or a machine).
    FILE_SETTINGS: ClassVar[tuple] = (
        "likelihood_threshold",
        "bottom_threshold",
        "fill",
        "span",
        "max_gap",
        "parallax_correction",
        "side_tolerance",
        "max_speed",
        "outlier_threshold",
    )
