"""The bundle adjustment of a multi-camera calibration: every camera and board pose at once.

The reprojection residuals (px) of every corner seen, through the package's one projection
(:mod:`sklift.cameras._projection`), their Jacobian by forward differences one parameter kind
at a time, and :func:`scipy.optimize.least_squares`.  :func:`calibrate_cameras` calls it,
with the lens terms OpenCV's calibration flags leave free (:class:`_LensModel`) and the
solver keywords the user gave (:func:`_check_solver_options`).
"""

from __future__ import annotations

import numbers
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import least_squares
from scipy.sparse import coo_matrix
from scipy.spatial.transform import Rotation
from sklearn.utils._param_validation import (
    Interval,
    Options,
    StrOptions,
    validate_parameter_constraints,
)
from threadpoolctl import threadpool_limits

from sklift.cameras._projection import pixels

_N_INTRINSICS = 9  # fx, fy, cx, cy, k1, k2, p1, p2, k3


def _rodrigues(r: ArrayLike) -> np.ndarray:
    """Rotation matrices of Rodrigues vectors ``r`` (m, 3) -> (m, 3, 3)."""
    return Rotation.from_rotvec(np.asarray(r, dtype=float).reshape(-1, 3)).as_matrix()


def _rvec(R: ArrayLike) -> np.ndarray:
    return Rotation.from_matrix(np.asarray(R, dtype=float)).as_rotvec()


# OpenCV's calibration flags that both stages honour, and what each keeps fixed of
# fx, fy, cx, cy, k1, k2, p1, p2, k3 in the bundle adjustment.
_LENS_FLAGS = {
    "CALIB_FIX_PRINCIPAL_POINT": (cv2.CALIB_FIX_PRINCIPAL_POINT, (2, 3)),
    "CALIB_ZERO_TANGENT_DIST": (cv2.CALIB_ZERO_TANGENT_DIST, (6, 7)),
    "CALIB_FIX_K1": (cv2.CALIB_FIX_K1, (4,)),
    "CALIB_FIX_K2": (cv2.CALIB_FIX_K2, (5,)),
    "CALIB_FIX_K3": (cv2.CALIB_FIX_K3, (8,)),
    "CALIB_FIX_INTRINSIC": (cv2.CALIB_FIX_INTRINSIC, tuple(range(_N_INTRINSICS))),
}
# CALIB_FIX_INTRINSIC is stereoCalibrate's: cv2.calibrateCamera gets the others only.
_CV2_CALIBRATE_FLAGS = sum(
    bit for name, (bit, _) in _LENS_FLAGS.items() if name != "CALIB_FIX_INTRINSIC"
)


@dataclass(frozen=True)
class _LensModel:
    """Which lens terms the calibration estimates, from OpenCV's calibration ``flags``."""

    flags: int

    @classmethod
    def from_flags(cls, flags: Any) -> _LensModel:
        """The lens model of ``flags``; a ValueError for a flag bit neither stage honours."""
        if isinstance(flags, bool) or not isinstance(flags, numbers.Integral) or flags < 0:
            raise ValueError(
                "flags must be a non-negative int of OpenCV calibration flags combined with |, "
                f"such as cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST; got {flags!r}."
            )
        supported = sum(bit for bit, _ in _LENS_FLAGS.values())
        other = int(flags) & ~supported
        if other:
            raise ValueError(
                f"flags has bit(s) {other:#x} that calibrate_cameras does not support; the "
                f"supported flags are {', '.join('cv2.' + n for n in _LENS_FLAGS)} (combine "
                f"them with |; 0 estimates every term), got flags={int(flags)}."
            )
        return cls(int(flags))

    @property
    def cv2_flags(self) -> int:
        """The flags of ``cv2.calibrateCamera``."""
        return self.flags & _CV2_CALIBRATE_FLAGS

    @property
    def free(self) -> np.ndarray:
        """Which of fx, fy, cx, cy, k1, k2, p1, p2, k3 the bundle adjustment moves."""
        free = np.ones(_N_INTRINSICS, dtype=bool)
        for bit, fixed in _LENS_FLAGS.values():
            if self.flags & bit:
                free[list(fixed)] = False
        return free


# The keywords of scipy.optimize.least_squares a user may set, with their defaults here.
_SOLVER_DEFAULTS: dict[str, Any] = {
    "loss": "linear",
    "f_scale": 1.0,
    "max_nfev": None,
    "ftol": 1e-8,
    "xtol": 1e-8,
    "gtol": 1e-8,
    "x_scale": "jac",
    "verbose": 0,
}
_LOSSES = ("linear", "soft_l1", "huber", "cauchy", "arctan")
_SOLVER_CONSTRAINTS: dict[str, list[Any]] = {
    "loss": [StrOptions(set(_LOSSES)), callable],
    "f_scale": [Interval(numbers.Real, 0, None, closed="neither")],
    "max_nfev": [Interval(numbers.Integral, 1, None, closed="left"), None],
    "ftol": [Interval(numbers.Real, 0, None, closed="left"), None],
    "xtol": [Interval(numbers.Real, 0, None, closed="left"), None],
    "gtol": [Interval(numbers.Real, 0, None, closed="left"), None],
    "x_scale": [StrOptions({"jac"}), Interval(numbers.Real, 0, None, closed="neither")],
    "verbose": [Options(numbers.Integral, {0, 1, 2})],
}
_OURS = ("fun", "x0", "jac", "method", "tr_solver", "jac_sparsity", "bounds", "args", "kwargs")


def _check_solver_options(solver_options: Any) -> dict[str, Any]:
    """The keywords of ``least_squares`` for the bundle adjustment: defaults and the user's."""
    if solver_options is None:
        return dict(_SOLVER_DEFAULTS)
    if not isinstance(solver_options, Mapping):
        raise ValueError(
            "solver_options must be a dict of scipy.optimize.least_squares keywords, such as "
            f"{{'loss': 'soft_l1', 'f_scale': 0.5}}; got {type(solver_options).__name__}."
        )
    accepted = ", ".join(_SOLVER_DEFAULTS)
    ours = [k for k in solver_options if k in _OURS]
    if ours:
        raise ValueError(
            f"solver_options cannot set {ours}: calibrate_cameras sets them for its bundle "
            f"adjustment. The keys it accepts are {accepted}."
        )
    unknown = [k for k in solver_options if k not in _SOLVER_DEFAULTS]
    if unknown:
        raise ValueError(
            f"Unknown solver_options key(s) {unknown}; the keywords of "
            f"scipy.optimize.least_squares accepted are {accepted}."
        )
    options = {**_SOLVER_DEFAULTS, **solver_options}
    validate_parameter_constraints(
        _SOLVER_CONSTRAINTS, options, caller_name="calibrate_cameras (solver_options)"
    )
    return options


class _BundleProblem:
    """The reprojection residuals (px) of every corner seen, and their Jacobian.

    The parameters ``x`` are the free extrinsics (Rodrigues vector and translation) of every
    camera but the reference, the free intrinsics (fx fy cx cy k1 k2 p1 p2 k3) of every camera
    and the pose of every board view; ``*_col`` give the column of each in ``x`` (-1: fixed).
    """

    def __init__(
        self,
        obs: np.ndarray,
        obj: np.ndarray,
        intrinsics: ArrayLike,
        extrinsics: Sequence[tuple[np.ndarray, np.ndarray]],
        board_poses: dict[int, tuple[np.ndarray, np.ndarray]],
        *,
        ref: int,
        free_intrinsics: np.ndarray,
    ) -> None:
        n_cams = obs.shape[0]
        self.obj = obj
        self.view_ids = sorted(board_poses)
        self.view_rank = {v: i for i, v in enumerate(self.view_ids)}
        found = np.isfinite(obs).all(axis=-1)
        c_idx, v_idx, n_idx = np.nonzero(found)
        keep = np.isin(v_idx, self.view_ids)
        self.c_idx, v_idx, self.n_idx = c_idx[keep], v_idx[keep], n_idx[keep]
        self.measured = obs[self.c_idx, v_idx, self.n_idx]
        self.vr_idx = np.array([self.view_rank[v] for v in v_idx], dtype=int)  # type: ignore[type-var, index]
        self.cam_ext = np.array([np.concatenate([_rvec(R), t]) for R, t in extrinsics])  # (C, 6)
        self.cam_int = np.array(intrinsics, dtype=float)  # (C, 9)
        views = [
            np.concatenate([_rvec(board_poses[v][0]), board_poses[v][1]]) for v in self.view_ids
        ]
        self.views_shape = np.array(views).shape
        self.ext_free = np.ones((n_cams, 6), dtype=bool)
        self.ext_free[ref] = False
        self.int_free = np.tile(np.asarray(free_intrinsics, dtype=bool), (n_cams, 1))
        self.n_ext, self.n_int = int(self.ext_free.sum()), int(self.int_free.sum())
        ext_col = np.full((n_cams, 6), -1)
        ext_col[self.ext_free] = np.arange(self.n_ext)
        int_col = np.full((n_cams, _N_INTRINSICS), -1)
        int_col[self.int_free] = self.n_ext + np.arange(self.n_int)
        self.cam_col = np.concatenate([ext_col, int_col], axis=1)  # (C, 15)
        n_view_params = int(np.prod(self.views_shape))
        self.view_col = self.n_ext + self.n_int + np.arange(n_view_params).reshape(self.views_shape)
        self.x0 = np.concatenate(
            [self.cam_ext[self.ext_free], self.cam_int[self.int_free], np.ravel(views)]
        )
        self.n_obs = self.c_idx.size
        self._out = (np.empty((self.n_obs, 1)), np.empty((self.n_obs, 1)))
        # Dense and exact while it fits in memory (fast convergence); sparse with LSMR beyond.
        self.dense = 2 * self.n_obs * self.x0.size <= 2.5e7

    def unpack(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Extrinsics (C, 6), intrinsics (C, 9) and board poses (V, 6) of ``x``."""
        e, i = self.cam_ext.copy(), self.cam_int.copy()
        e[self.ext_free] = x[: self.n_ext]
        i[self.int_free] = x[self.n_ext : self.n_ext + self.n_int]
        return e, i, x[self.n_ext + self.n_int :].reshape(self.views_shape)

    def residuals(self, x: np.ndarray) -> np.ndarray:
        """Projected minus measured corner, (u, v) of each observation, flat."""
        e, i, vw = self.unpack(x)
        c_idx = self.c_idx
        Rv = _rodrigues(vw[:, :3])
        world = np.einsum("vij,nj->vni", Rv, self.obj) + vw[:, None, 3:]
        Xw = world[self.vr_idx, self.n_idx]
        # Every observation in its camera's frame, then the package's one projection
        # (cameras._projection) with each observation's intrinsics.
        xc = np.matmul(_rodrigues(e[:, :3])[c_idx], Xw[:, :, None])[:, :, 0] + e[c_idx, 3:]
        io = i[c_idx]  # fx fy cx cy k1 k2 p1 p2 k3, one row per observation
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            x, y = xc[:, :1] / xc[:, 2:], xc[:, 1:2] / xc[:, 2:]
        # One row per observation, each with its camera's distortion and K (skew 0).
        intrinsics = np.concatenate([io[:, :4], np.zeros((len(io), 1))], axis=1)
        u, v = pixels(x, y, io[:, 4:], intrinsics, self._out)
        res = np.empty_like(self.measured)
        np.subtract(u[:, 0], self.measured[:, 0], out=res[:, 0])
        np.subtract(v[:, 0], self.measured[:, 1], out=res[:, 1])
        return res.ravel()

    def jacobian(self, x: np.ndarray) -> Any:
        """Forward differences, one residual evaluation per parameter *kind*.

        The two residuals of an observation depend only on its camera and its view, so moving
        parameter k of every camera (or every view) at once gives column k of all of them.
        """
        n_obs = self.n_obs
        step = np.sqrt(np.finfo(float).eps)
        r0 = self.residuals(x).reshape(n_obs, 2)
        rows, cols, vals = [], [], []
        for table, owner in ((self.cam_col, self.c_idx), (self.view_col, self.vr_idx)):
            for k in range(table.shape[1]):
                col = table[:, k]
                free_owner = col >= 0
                if not free_owner.any():
                    continue
                h = np.zeros(table.shape[0])
                h[free_owner] = step * np.maximum(1.0, np.abs(x[col[free_owner]]))
                x1 = x.copy()
                x1[col[free_owner]] += h[free_owner]
                r1 = self.residuals(x1).reshape(n_obs, 2)
                d = (r1 - r0) / np.where(h > 0, h, 1.0)[owner, None]  # type: ignore[index]
                obs = np.flatnonzero(free_owner[owner])  # type: ignore[index]
                rows.append(np.concatenate([2 * obs, 2 * obs + 1]))
                cols.append(np.tile(col[owner[obs]], 2))  # type: ignore[index]
                vals.append(np.concatenate([d[obs, 0], d[obs, 1]]))
        J = coo_matrix(
            (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
            shape=(2 * n_obs, x.size),
        )
        return J.toarray() if self.dense else J.tocsr()


def _bundle_adjust(
    problem: _BundleProblem, solver_options: Mapping[str, Any]
) -> tuple[np.ndarray, np.ndarray, dict[int, np.ndarray], np.ndarray, Any]:
    """Refine all cameras and board poses together on the reprojection error (px)."""
    # The trust-region steps factor a tall, narrow matrix: BLAS threads gain little there and
    # cost ten times the time when the cores are shared, so BLAS runs on one thread here.
    with threadpool_limits(limits=1, user_api="blas"):
        result = least_squares(
            problem.residuals,
            problem.x0,
            jac=problem.jacobian,
            method="trf",
            tr_solver="exact" if problem.dense else "lsmr",
            **solver_options,
        )
    e, i, vw = problem.unpack(result.x)
    err = np.linalg.norm(result.fun.reshape(-1, 2), axis=1)
    adjusted_views = {v: vw[problem.view_rank[v]] for v in problem.view_ids}
    return e, i, adjusted_views, err, result
