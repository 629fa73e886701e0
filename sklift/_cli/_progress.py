"""A compact per-epoch progress bar for the lifters' skorch nets."""

from __future__ import annotations

import sys

from skorch.callbacks import Callback

__all__ = ["EpochProgress", "FitCounter"]


class EpochProgress(Callback):
    """Redraw ``[####....] epoch 3/20 loss 0.41  label`` on stderr after every epoch.

    On a terminal the bar is redrawn in place; otherwise one line is written when the fit
    ends, so logs stay short.  It holds no stream (the lifters deep-copy their callbacks) and
    pickles as a plain skorch ``Callback``, so a saved model does not depend on this module.
    """

    def __init__(self, label="", quiet=False, counter=None):
        self.label = label
        self.quiet = quiet
        self.counter = counter

    def __reduce__(self):
        return (Callback, ())

    def __deepcopy__(self, memo):
        # Copies (the lifters copy their callbacks, clones copy the lifters) keep the bar and
        # share the counter of fits; pickles drop it.
        return type(self)(self.label, self.quiet, self.counter)

    def on_train_begin(self, net, **kwargs):
        if self.counter is not None:
            self.counter.done += 1

    def _line(self, net):
        history = net.history
        epoch = len(history)
        total = net.max_epochs
        loss = history[-1].get("train_loss", float("nan")) if epoch else float("nan")
        width = 20
        filled = int(round(width * epoch / max(total, 1)))
        return (
            f"      [{'#' * filled}{'.' * (width - filled)}] epoch {epoch}/{total} "
            f"loss {loss:.3f}  {self.label}{'' if self.counter is None else self.counter.text}"
        )

    def on_epoch_end(self, net, **kwargs):
        stream = sys.stderr
        if not self.quiet and getattr(stream, "isatty", lambda: False)():
            print("\r" + self._line(net), end="", file=stream, flush=True)

    def on_train_end(self, net, **kwargs):
        if self.quiet:
            return
        stream = sys.stderr
        if getattr(stream, "isatty", lambda: False)():
            print(file=stream, flush=True)
        else:
            print(self._line(net), file=stream, flush=True)


class FitCounter:
    """Counts the fits that :class:`EpochProgress` copies report, for ``fit 3/12`` labels."""

    def __init__(self, total):
        self.total = total
        self.done = 0

    def __deepcopy__(self, memo):
        return self  # shared by every copy of the callback

    @property
    def text(self):
        return f" fit {self.done}/{self.total}"
