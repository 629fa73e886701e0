"""File formats: DeepLabCut, SLEAP, anipose calibration, movement, sklift's calibration file."""

from sklift.io._anipose import read_anipose_calibration, write_anipose_calibration
from sklift.io._calibration_file import read_orthogonal_calibration, write_orthogonal_calibration
from sklift.io._dlc import read_dlc, write_dlc
from sklift.io._movement import from_movement, to_movement
from sklift.io._sleap import read_sleap

__all__ = [
    "from_movement",
    "read_anipose_calibration",
    "read_dlc",
    "read_orthogonal_calibration",
    "read_sleap",
    "to_movement",
    "write_anipose_calibration",
    "write_dlc",
    "write_orthogonal_calibration",
]
