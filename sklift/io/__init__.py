"""File formats: DeepLabCut, SLEAP, anipose calibration, movement."""

from sklift.io._dlc import read_dlc, write_dlc

__all__ = ["read_dlc", "write_dlc"]
