"""The spaces of ``grove.make_vec``: Gymnasium's when it is installed, else these small stand-ins
with the same attributes (``shape``, ``dtype``, ``low``, ``high``, ``n``, ``nvec``) and methods
(``sample``, ``contains``, ``seed``)."""

from __future__ import annotations

from typing import Any, Optional, Sequence

import numpy as np

try:  # Gymnasium's spaces, so wrappers and isinstance checks work.
    from gymnasium import spaces as _gym_spaces

    HAVE_GYMNASIUM = True
except ImportError:  # pragma: no cover - exercised where gymnasium is missing
    _gym_spaces = None
    HAVE_GYMNASIUM = False


class _Space:
    """What the stand-in spaces share: a seeded numpy generator."""

    def __init__(self, shape: Sequence[int], dtype: Any, seed: Optional[int] = None):
        self.shape = tuple(int(d) for d in shape)
        self.dtype = np.dtype(dtype)
        self.np_random = np.random.default_rng(seed)

    def seed(self, seed: Optional[int] = None) -> list:
        self.np_random = np.random.default_rng(seed)
        return [seed]


class Box(_Space):
    """Real vectors: ``low <= x <= high`` elementwise (unbounded where infinite)."""

    def __init__(self, low, high, shape: Sequence[int], dtype: Any = np.float32, seed=None):
        super().__init__(shape, dtype, seed)
        self.low = np.broadcast_to(np.asarray(low, dtype=self.dtype), self.shape).copy()
        self.high = np.broadcast_to(np.asarray(high, dtype=self.dtype), self.shape).copy()

    def sample(self) -> np.ndarray:
        lo = np.where(np.isfinite(self.low), self.low, -1.0)
        hi = np.where(np.isfinite(self.high), self.high, 1.0)
        return self.np_random.uniform(lo, hi).astype(self.dtype)

    def contains(self, x) -> bool:
        x = np.asarray(x)
        return bool(
            x.shape == self.shape and np.all(x >= self.low) and np.all(x <= self.high)
        )

    def __repr__(self) -> str:
        return f"Box({self.low.min()}, {self.high.max()}, {self.shape}, {self.dtype})"


class Discrete(_Space):
    """The integers ``0..n-1``."""

    def __init__(self, n: int, seed=None):
        super().__init__((), np.int64, seed)
        self.n = int(n)
        self.start = 0

    def sample(self) -> np.int64:
        return np.int64(self.np_random.integers(self.n))

    def contains(self, x) -> bool:
        try:
            v = int(x)
        except (TypeError, ValueError):
            return False
        return 0 <= v < self.n and v == x

    def __repr__(self) -> str:
        return f"Discrete({self.n})"


class MultiDiscrete(_Space):
    """One integer ``0..nvec[i]-1`` per entry."""

    def __init__(self, nvec: Sequence[int], seed=None):
        nvec = np.asarray(nvec, dtype=np.int64)
        super().__init__(nvec.shape, np.int64, seed)
        self.nvec = nvec

    def sample(self) -> np.ndarray:
        return self.np_random.integers(self.nvec).astype(np.int64)

    def contains(self, x) -> bool:
        x = np.asarray(x)
        return bool(
            x.shape == self.shape
            and x.dtype.kind in "iu"
            and np.all(x >= 0)
            and np.all(x < self.nvec)
        )

    def __repr__(self) -> str:
        return f"MultiDiscrete({self.nvec})"


def observation_space(obs_size: int, num_envs: Optional[int] = None):
    """``Box(-inf, inf, (O,), float32)``, or batched ``(N, O)``."""
    shape = (obs_size,) if num_envs is None else (num_envs, obs_size)
    if HAVE_GYMNASIUM:
        return _gym_spaces.Box(-np.inf, np.inf, shape, np.float32)
    return Box(-np.inf, np.inf, shape, np.float32)


def action_space(num_actions: int, num_envs: Optional[int] = None):
    """``Discrete(A)``, or batched ``MultiDiscrete([A] * N)``."""
    if HAVE_GYMNASIUM:
        if num_envs is None:
            return _gym_spaces.Discrete(num_actions)
        return _gym_spaces.MultiDiscrete([num_actions] * num_envs)
    if num_envs is None:
        return Discrete(num_actions)
    return MultiDiscrete([num_actions] * num_envs)
