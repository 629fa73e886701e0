"""From one camera's 2D keypoints to 3D poses: the lifting data, presets and standard lifters."""

from sklift.lifting._data import make_lifting_data
from sklift.lifting._presets import PRESETS, make_lifter

__all__ = ["PRESETS", "make_lifter", "make_lifting_data"]
