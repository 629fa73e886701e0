"""Camera model and calibration."""

from sklift.cameras._calibration import cameras_from_projection_matrices
from sklift.cameras._camera import Camera

__all__ = ["Camera", "cameras_from_projection_matrices"]
