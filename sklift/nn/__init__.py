"""The lifting models: torch modules, skorch callbacks and the two scikit-learn lifters.

:class:`LinearLifter` (Martinez et al. 2017) lifts each frame on its own;
:class:`TemporalConvLifter` (Pavllo et al. 2019) lifts each frame from a window of its
neighbours.  Both are scikit-learn regressors that train a skorch net.
"""

from sklift.nn._callbacks import BatchNormMomentumDecay
from sklift.nn._linear import LinearLifter
from sklift.nn._modules import MPJPELoss, ResidualMLP, TemporalConvNet, relu_dropout
from sklift.nn._temporal import TemporalConvLifter

__all__ = [
    "BatchNormMomentumDecay",
    "LinearLifter",
    "MPJPELoss",
    "ResidualMLP",
    "TemporalConvLifter",
    "TemporalConvNet",
    "relu_dropout",
]
