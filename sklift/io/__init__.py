"""File formats: DeepLabCut, SLEAP, anipose calibration, movement."""

from sklift.io._anipose import read_anipose_calibration, write_anipose_calibration

__all__ = ["read_anipose_calibration", "write_anipose_calibration"]
