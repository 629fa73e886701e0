"""Triangulation of multi-view detections into 3D poses."""

from sklift.triangulation._dlt import DLTTriangulator, triangulate_dlt

__all__ = ["DLTTriangulator", "triangulate_dlt"]
