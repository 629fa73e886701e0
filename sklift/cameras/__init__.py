"""Camera model and calibration."""

from sklift.cameras._camera import Camera
from sklift.cameras._height import (
    FloorHomography,
    HeightCalibrator,
    calibrate_heights,
    fit_floor_homography,
    height_calibration_data,
)

__all__ = [
    "Camera",
    "FloorHomography",
    "HeightCalibrator",
    "calibrate_heights",
    "fit_floor_homography",
    "height_calibration_data",
]
