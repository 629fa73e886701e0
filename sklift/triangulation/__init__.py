"""Triangulation of multi-view detections into 3D poses."""

from sklift.triangulation._identities import match_identities, triangulate_individuals
from sklift.triangulation.dlt._estimator import DLTTriangulator, triangulate_dlt
from sklift.triangulation.dlt._settings import DLTSettings
from sklift.triangulation.orthogonal._estimator import OrthogonalTriangulator
from sklift.triangulation.orthogonal._file import (
    read_orthogonal_calibration,
    write_orthogonal_calibration,
)
from sklift.triangulation.orthogonal._function import triangulate_orthogonal
from sklift.triangulation.orthogonal._settings import OrthogonalSettings

__all__ = [
    "DLTSettings",
    "DLTTriangulator",
    "OrthogonalSettings",
    "OrthogonalTriangulator",
    "match_identities",
    "read_orthogonal_calibration",
    "triangulate_dlt",
    "triangulate_individuals",
    "triangulate_orthogonal",
    "write_orthogonal_calibration",
]
