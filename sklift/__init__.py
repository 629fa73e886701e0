"""sklift: 3D pose estimation of freely moving rodents as scikit-learn estimators.

Subpackages: :mod:`sklift.datasets` (rig simulator, bundled real mouse), :mod:`sklift.io`
(DeepLabCut, SLEAP, anipose files), :mod:`sklift.cameras`, :mod:`sklift.triangulation`,
:mod:`sklift.preprocessing`, :mod:`sklift.nn` (the lifters), :mod:`sklift.metrics`,
:mod:`sklift.model_selection` and :mod:`sklift.plotting`.  Importing sklift has no side effects.
"""

from sklift._version import __version__

__all__ = ["__version__"]
