"""Triangulation of multi-view detections into 3D poses."""

from sklift.triangulation._orthogonal import OrthogonalTriangulator, triangulate_orthogonal

__all__ = ["OrthogonalTriangulator", "triangulate_orthogonal"]
