"""Small lifters and data for the lifter tests (``tests/test_lifters*.py``)."""

import numpy as np

from sklift.nn import LinearLifter, TemporalConvLifter

SMALL = dict(max_epochs=2, batch_size=32, num_threads=1, random_state=0)


def _small_linear(**kw):
    return LinearLifter(**{"hidden_size": 16, "n_blocks": 1, **SMALL, **kw})


def _small_temporal(**kw):
    return TemporalConvLifter(**{"window": 9, "channels": 16, **SMALL, **kw})


def _sequences(n=240, n_keypoints=3, seed=0):
    """Smooth 2D trajectories of a few keypoints and a depth per keypoint that lags them."""
    rng = np.random.default_rng(seed)
    t = np.arange(n)[:, None] / 10.0
    phase = rng.uniform(0, 2 * np.pi, size=(1, 2 * n_keypoints))
    X = np.sin(t + phase) + 0.05 * rng.normal(size=(n, 2 * n_keypoints))
    y = np.cos(t - 0.3 + phase[:, :n_keypoints]) * X[:, ::2]
    return X, y
