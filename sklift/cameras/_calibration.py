"""OpenCV camera calibration: intrinsics per camera, extrinsics by bundle adjustment."""

from __future__ import annotations

import numpy as np

from sklift.cameras._camera import Camera

__all__ = ["cameras_from_projection_matrices"]


def cameras_from_projection_matrices(Ps, names=None, sizes=None):
    """Distortion-free cameras from projection matrices ``P = K [R | t]``.

    Parameters
    ----------
    Ps : array-like of shape (n_cameras, 3, 4)
        Projection matrices, each of any scale.
    names : sequence of str, default=None
        Camera names; default ``cam0, cam1, ...``.
    sizes : sequence of (int, int) or None, default=None
        Image sizes ``(width, height)``.

    Returns
    -------
    cameras : list of Camera

    See Also
    --------
    sklift.cameras.Camera.from_projection_matrix : The same for one camera.

    Examples
    --------
    >>> import numpy as np
    >>> from sklift.cameras import cameras_from_projection_matrices
    >>> K = np.array([[800.0, 0, 320], [0, 800, 240], [0, 0, 1]])
    >>> Ps = [K @ np.hstack([np.eye(3), [[0], [0], [500]]]), 2 * K @ np.eye(3, 4)]
    >>> cams = cameras_from_projection_matrices(Ps, names=["a", "b"])
    >>> cams[0].t.round(6).tolist(), float(cams[1].K[0, 0])
    ([0.0, 0.0, 500.0], 800.0)
    """
    Ps = np.asarray(Ps, dtype=float)
    if Ps.ndim != 3 or Ps.shape[1:] != (3, 4):
        raise ValueError(
            f"Expected projection matrices of shape (n_cameras, 3, 4), got {Ps.shape}."
        )
    n = Ps.shape[0]
    names = [f"cam{i}" for i in range(n)] if names is None else [str(c) for c in names]
    if len(names) != n:
        raise ValueError(f"Got {len(names)} names for {n} projection matrices.")
    sizes = [None] * n if sizes is None else list(sizes)
    if len(sizes) != n:
        raise ValueError(f"Got {len(sizes)} sizes for {n} projection matrices.")
    out = []
    for name, P, size in zip(names, Ps, sizes, strict=True):
        try:
            out.append(Camera.from_projection_matrix(name, P, size=size))
        except ValueError as exc:
            raise ValueError(f"Projection matrix of camera {name!r}: {exc}") from exc
    return out
