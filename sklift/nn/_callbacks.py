"""skorch callbacks of the lifting models."""

from __future__ import annotations

from skorch.callbacks import Callback

from sklift.nn._modules import _set_bn_momentum

__all__ = ["BatchNormMomentumDecay"]


class BatchNormMomentumDecay(Callback):
    """Decay the momentum of every batch normalisation layer exponentially over training.

    At the start of epoch ``e`` (0-based) of ``max_epochs`` the momentum is
    ``start * (end / start) ** (e / max_epochs)``, as in VideoPose3D (Pavllo et al. 2019):
    early epochs follow the batch statistics closely, late epochs average over many batches.
    Sarkar et al. (2021) use it for the linear model too.  The momentum of each epoch is
    recorded in the history as ``bn_momentum``.

    Parameters
    ----------
    start : float, default=0.1
        Momentum in the first epoch (PyTorch's convention: the weight of the new batch).
    end : float, default=0.001
        Momentum approached in the last epoch.
    max_epochs : int, default=None
        Length of the schedule; None takes the net's ``max_epochs``.  Later epochs keep ``end``.

    Examples
    --------
    >>> from sklift.nn import BatchNormMomentumDecay
    >>> cb = BatchNormMomentumDecay(0.1, 0.001, max_epochs=2)
    >>> [round(cb.momentum(e), 4) for e in range(3)]
    [0.1, 0.01, 0.001]
    """

    def __init__(self, start=0.1, end=0.001, max_epochs=None):
        self.start = start
        self.end = end
        self.max_epochs = max_epochs

    def momentum(self, epoch, max_epochs=None):
        """Return the momentum of 0-based ``epoch``.

        Parameters
        ----------
        epoch : int
            The epoch, 0-based.
        max_epochs : int, default=None
            Length of the schedule when the callback's own ``max_epochs`` is None (the
            callback's takes precedence).  Without either, the momentum is ``start``.

        Returns
        -------
        momentum : float
            ``start * (end / start) ** min(epoch / n, 1)``, ``n`` the schedule's length;
            ``start`` when there is none.
        """
        total = self.max_epochs if self.max_epochs is not None else max_epochs
        frac = min(epoch / total, 1.0) if total else 0.0
        return float(self.start * (self.end / self.start) ** frac)

    def on_epoch_begin(self, net, **kwargs):
        """Set the momentum for the epoch that begins.

        Sets it on every batch normalisation layer of ``net.module_`` and records it in the
        history as ``bn_momentum``.

        Parameters
        ----------
        net : skorch.NeuralNet
            The net being trained; its history (which already has a row for the new epoch)
            gives the epoch, and its ``max_epochs`` the schedule's length unless the callback
            has its own.
        **kwargs : dict
            Other arguments skorch passes to callbacks (not used).
        """
        momentum = self.momentum(len(net.history) - 1, net.max_epochs)
        _set_bn_momentum(net.module_, momentum)
        net.history.record("bn_momentum", momentum)
