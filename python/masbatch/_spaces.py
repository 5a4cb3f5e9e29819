"""Observation and action spaces: gymnasium.spaces.Box where gymnasium is importable, else
the small Box below with the same attributes."""

import numpy as np


class Box:
    """A box of float32 values: low <= x <= high elementwise, of a fixed shape.

    The subset of gymnasium.spaces.Box that vector-env users read: low, high, shape, dtype,
    sample() and contains().
    """

    def __init__(self, low, high, shape, dtype=np.float32):
        self.shape = tuple(int(d) for d in shape)
        self.dtype = np.dtype(dtype)
        self.low = np.full(self.shape, low, dtype=self.dtype)
        self.high = np.full(self.shape, high, dtype=self.dtype)
        self._rng = np.random.default_rng()

    def seed(self, seed=None):
        self._rng = np.random.default_rng(seed)

    def sample(self):
        """Uniform where both bounds are finite, standard normal where neither is."""
        bounded = np.isfinite(self.low) & np.isfinite(self.high)
        x = self._rng.standard_normal(self.shape)
        u = self._rng.uniform(size=self.shape)
        x[bounded] = (self.low + u * (self.high - self.low))[bounded] if bounded.any() else []
        return x.astype(self.dtype)

    def contains(self, x):
        x = np.asarray(x)
        return bool(
            x.shape == self.shape
            and np.can_cast(x.dtype, self.dtype)
            and np.all(x >= self.low)
            and np.all(x <= self.high)
        )

    __contains__ = contains

    def __eq__(self, other):
        return (
            isinstance(other, Box)
            and self.shape == other.shape
            and self.dtype == other.dtype
            and np.array_equal(self.low, other.low)
            and np.array_equal(self.high, other.high)
        )

    def __repr__(self):
        low, high = self.low.flat[0] if self.low.size else None, self.high.flat[0] if self.high.size else None
        return f"Box({low}, {high}, {self.shape}, {self.dtype})"


def box(low, high, shape):
    """A float32 Box of the given shape: Gymnasium's if it is importable, else masbatch.Box."""
    try:
        from gymnasium.spaces import Box as GymnasiumBox
    except ImportError:
        return Box(low, high, shape)
    return GymnasiumBox(low=low, high=high, shape=tuple(shape), dtype=np.float32)
