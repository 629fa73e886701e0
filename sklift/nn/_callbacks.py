"""skorch callbacks of the lifting models."""

from __future__ import annotations

from skorch.callbacks import Callback
from tqdm.auto import tqdm

from sklift._signals import raise_if_stopped
from sklift.nn._modules import _set_bn_momentum

__all__ = ["BatchNormMomentumDecay", "EpochProgressBar", "StopCheck"]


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


class EpochProgressBar(Callback):
    """A tqdm progress bar over the epochs of a fit, with the ETA and the training loss.

    The lifters add it when ``verbose >= 1``.  It holds no stream between fits and pickles
    as a plain callback, so a saved model does not carry a terminal handle.

    Parameters
    ----------
    desc : str, default="fit"
        The bar's label.

    Examples
    --------
    >>> from sklift.nn._callbacks import EpochProgressBar
    >>> EpochProgressBar("temporal lifter").desc
    'temporal lifter'
    """

    def __init__(self, desc="fit"):
        self.desc = desc

    def __getstate__(self):
        state = dict(self.__dict__)
        state.pop("bar_", None)
        return state

    def on_train_begin(self, net, **kwargs):
        """Open the bar."""
        self.bar_ = tqdm(total=net.max_epochs, desc=self.desc, unit="epoch", mininterval=1.0)

    def on_epoch_end(self, net, **kwargs):
        """Advance the bar and show the epoch's training loss."""
        bar = getattr(self, "bar_", None)
        if bar is not None:
            loss = net.history[-1].get("train_loss")
            if loss is not None:
                bar.set_postfix(train_loss=f"{loss:.4f}", refresh=False)
            bar.update(1)

    def on_train_end(self, net, **kwargs):
        """Close the bar."""
        bar = self.__dict__.pop("bar_", None)
        if bar is not None:
            bar.close()


class StopCheck(Callback):
    """End training at the next batch once the ``sklift`` command was asked to stop.

    The command's SIGINT / SIGTERM handler raises at once, but an exception raised in a
    signal handler can be lost inside code that calls back into Python from C; the stop it
    recorded is not (:mod:`sklift._signals`).  Outside the command it does nothing.

    Examples
    --------
    >>> from sklift.nn._callbacks import StopCheck
    >>> StopCheck().on_batch_end(None)  # no stop asked for: training goes on
    """

    def on_batch_end(self, net, **kwargs):
        """Raise the recorded stop, if any."""
        raise_if_stopped()
