"""Bundled real mouse data and the multi-camera rig simulator."""

from sklift.datasets._mouse3d import load_mouse3d

__all__ = ["load_mouse3d"]
