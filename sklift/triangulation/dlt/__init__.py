"""The DLT: likelihood-weighted linear triangulation, robust by default, for any calibrated rig.

:class:`DLTTriangulator` and its function twin :func:`triangulate_dlt` share one settings
object, :class:`DLTSettings` (``_settings``), and one block pipeline; the modules: the
estimator and function (``_estimator``), the linear core (``_linear``), the block pipeline
(``_pipeline``), the robust refinement and outlier-view rejection (``_robust``) and its
compiled loops (``_kernels``).
"""

from sklift.triangulation.dlt._estimator import DLTTriangulator, triangulate_dlt
from sklift.triangulation.dlt._settings import DLTSettings

__all__ = ["DLTSettings", "DLTTriangulator", "triangulate_dlt"]
