"""Camera model and calibration."""

from sklift.cameras._board import CharucoBoard, Checkerboard
from sklift.cameras._calibration import calibrate_cameras, cameras_from_projection_matrices
from sklift.cameras._camera import Camera

__all__ = [
    "Camera",
    "CharucoBoard",
    "Checkerboard",
    "calibrate_cameras",
    "cameras_from_projection_matrices",
]
