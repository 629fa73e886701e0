"""What :meth:`OrthogonalTriangulator.from_calibration` does: the floor map and the heights.

The calibration's options travel as one frozen :class:`CalibrationOptions`; the keywords of
``from_calibration`` that are not the triangulator's settings are its fields.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any

from sklift.cameras._camera import Camera
from sklift.cameras._floor import fit_floor_homography
from sklift.cameras._height import HeightCalibrator, calibrate_heights
from sklift.cameras._height_data import TooFewDetectionsError, heights_by_marker

if TYPE_CHECKING:
    from sklift.cameras._floor import FloorHomography

__all__ = ["CalibrationOptions", "calibrate_cylinder", "split_calibration_options"]


@dataclasses.dataclass(frozen=True)
class CalibrationOptions:
    """How the height calibrators are fitted (see :func:`~sklift.cameras.calibrate_heights`).

    ``side_cameras`` (default every camera but the bottom one), ``base``, ``markers``,
    ``degree``, ``distance``, ``camera_positions`` and ``calibration_threshold`` (the
    likelihood above which calibration detections are used).  :func:`calibrate_cylinder`
    passes ``markers`` to :func:`~sklift.cameras.calibrate_heights` as the keys of its
    ``heights`` and ``degree``, ``distance`` as its template ``calibrator``.
    """

    side_cameras: Any = None
    base: str = "base"
    markers: Any = None
    degree: int = 2
    distance: str = "floor_position"
    camera_positions: Any = None
    calibration_threshold: float = 0.95


def split_calibration_options(
    params: dict[str, Any],
) -> tuple[CalibrationOptions, dict[str, Any]]:
    """``params`` as the :class:`CalibrationOptions` in them and the rest (a new dict)."""
    names = {f.name for f in dataclasses.fields(CalibrationOptions)}
    options = CalibrationOptions(**{k: v for k, v in params.items() if k in names})
    return options, {k: v for k, v in params.items() if k not in names}


def calibrate_cylinder(
    detections: Any,
    heights: Any,
    floor_points: Any,
    floor_pixels: Any,
    *,
    bottom: str,
    bottom_camera: Any,
    options: CalibrationOptions,
) -> tuple[FloorHomography, dict[str, Any]]:
    """The floor homography and the side cameras' height calibrators of a cylinder recording.

    ``detections`` may be the Bunch of :func:`sklift.datasets.simulate_calibration_session`
    (then ``heights``, ``floor_points`` and ``floor_pixels`` default to its own).  Returns
    ``(floor_map, calibrators)``.
    """
    if isinstance(detections, dict) and "detections" in detections:
        calib = detections
        heights = calib["heights"] if heights is None else heights
        floor_points = calib["floor_points"] if floor_points is None else floor_points
        floor_pixels = calib["floor_pixels"] if floor_pixels is None else floor_pixels
        detections = calib["detections"]
    given = (("heights", heights), ("floor_points", floor_points), ("floor_pixels", floor_pixels))
    missing = [n for n, v in given if v is None]
    if missing:
        raise ValueError(f"from_calibration needs {', '.join(missing)}.")
    camera = bottom_camera if isinstance(bottom_camera, Camera) else None
    floor_map = fit_floor_homography(floor_pixels, floor_points, camera=camera)
    try:
        result = calibrate_heights(
            detections,
            heights_by_marker(heights, options.markers),
            floor_map,
            cameras=options.side_cameras,
            bottom=bottom,
            base=options.base,
            calibrator=HeightCalibrator(degree=options.degree, distance=options.distance),
            camera_positions=options.camera_positions,
            likelihood_threshold=options.calibration_threshold,
            cv=None,
        )
    except TooFewDetectionsError as exc:  # say it with this method's parameter name
        raise ValueError(exc.describe("calibration_threshold")) from None
    return floor_map, result.calibrators
