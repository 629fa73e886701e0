"""The DLT's settings, spelled once.

:class:`DLTSettings` holds every setting of the method, its default and what it may be
(``_parameter_constraints``); :class:`DLTTriangulator` takes its constraints from it,
:func:`triangulate_dlt` takes a settings object (or the same keywords), and the block
pipeline reads its settings from one.
"""

from __future__ import annotations

import dataclasses
import numbers
from typing import ClassVar

from sklearn.utils._param_validation import Interval, StrOptions

from sklift.triangulation.dlt._robust import LOSSES
from sklift.utils._settings import SettingsMixin

__all__ = ["DLTSettings"]

SOLVERS = ("linear", "eigh", "svd")


@dataclasses.dataclass(frozen=True)
class DLTSettings(SettingsMixin):
    """The settings of the DLT triangulation, in one frozen object.

    What :class:`DLTTriangulator` takes besides its calibration, ``n_jobs`` and
    ``keypoints``, and :func:`triangulate_dlt` as ``settings`` (or as keywords of the same
    names).  Each value is checked when the object is made, with the same errors as the
    estimator's.  This is where each setting is described in full.

    Parameters
    ----------
    likelihood_threshold : float in [0, 1], default=0.5
        Views whose likelihood (or weight) is below this, or whose pixels are NaN, are not
        used.
    min_cameras : int >= 2, default=2
        Points seen reliably by fewer cameras are NaN.
    solver : {"linear", "eigh", "svd"}, default="linear"
        The first solution. ``"linear"``: least squares with the homogeneous coordinate fixed
        to 1, solved in closed form (without ``refine``, solved once more with each camera's
        rows divided by the point's depth, so that the residuals are pixels: Hartley & Sturm's
        iterative linear method). ``"eigh"`` / ``"svd"``: the textbook homogeneous DLT, the
        smallest eigenvector of ``A^T A`` by ``np.linalg.eigh`` or ``np.linalg.svd`` (slower,
        and no more accurate; see the user guide's table).
    refine : bool, default=True
        Refine each point on the likelihood-weighted robust reprojection error in px
        (``sum_c w_c rho(r_c^2 / f_scale^2)``, ``rho`` the ``loss``), all points at once, by
        iteratively reweighted least squares: each iteration solves the DLT again with each
        camera's equations divided by the point's depth and weighted by ``rho'``, until a
        point moves less than 1e-5 of the rig's size (the cameras' RMS distance from their
        centroid) or after ``max_iter`` iterations. With the Huber loss a point whose views
        are all within ``f_scale`` of the least-squares point needs no iteration: that point
        is its Huber point.
        False gives the plain (reweighted) DLT; with ``outlier_threshold=None`` too, the
        fastest option.
    loss : {"linear", "soft_l1", "huber", "cauchy"}, default="huber"
        Robust loss of the refinement, as in :func:`scipy.optimize.least_squares`.
    f_scale : float > 0, default=3.0
        Residual (px) where the robust loss starts to down-weight a view.
    outlier_threshold : float > 0 or None, default=15.0
        Camera-subset outlier rejection, in px. A point seen by more than
        ``max(2, min_cameras)`` cameras whose fit leaves a view further than this from its
        detection is solved again without each of its views in turn (all such points at
        once); the view whose removal leaves the fewest views beyond the threshold (then the
        smallest largest error) is left out, if that is an improvement, and this repeats while
        a view is further than the threshold and more than ``max(2, min_cameras)`` views
        remain (aniposelib's ``triangulate_ransac`` tries camera subsets for the same purpose,
        one point at a time). The error is measured in the undistorted image (a px is
        ``1 / f`` of a normalized unit). None turns it off and keeps every reliable view.
    max_iter : int >= 1, default=20
        Most refinement iterations per point.

    See Also
    --------
    DLTTriangulator : The transformer, whose parameters these are.
    triangulate_dlt : The function, which takes them as ``settings``.

    Examples
    --------
    >>> from sklift.triangulation import DLTSettings
    >>> plain = DLTSettings(refine=False, outlier_threshold=None)   # the plain DLT
    >>> plain.refine, plain.loss
    (False, 'huber')
    >>> plain.replace(solver="svd").solver
    'svd'
    """

    likelihood_threshold: float = 0.5
    min_cameras: int = 2
    solver: str = "linear"
    refine: bool = True
    loss: str = "huber"
    f_scale: float = 3.0
    outlier_threshold: float | None = 15.0
    max_iter: int = 20

    _method: ClassVar[str] = "the DLT"
    _parameter_constraints: ClassVar[dict] = {
        "likelihood_threshold": [Interval(numbers.Real, 0, 1, closed="both")],
        "min_cameras": [Interval(numbers.Integral, 2, None, closed="left")],
        "solver": [StrOptions(set(SOLVERS))],
        "refine": ["boolean"],
        "loss": [StrOptions(set(LOSSES))],
        "f_scale": [Interval(numbers.Real, 0, None, closed="neither")],
        "outlier_threshold": [Interval(numbers.Real, 0, None, closed="neither"), None],
        "max_iter": [Interval(numbers.Integral, 1, None, closed="left")],
    }
