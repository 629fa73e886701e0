"""Camera model and calibration."""

from sklift.cameras._camera import Camera

__all__ = ["Camera"]
