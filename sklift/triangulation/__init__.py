"""Triangulation of multi-view detections into 3D poses."""

from sklift.triangulation._dlt import DLTTriangulator, triangulate_dlt
from sklift.triangulation._orthogonal import OrthogonalTriangulator, triangulate_orthogonal

__all__ = ["DLTTriangulator", "OrthogonalTriangulator", "triangulate_dlt", "triangulate_orthogonal"]
