"""Reuse of engine systems: Taichi compiles kernels per instance (seconds each), so a released
system is kept and handed out again for the same compile-time shape. A worker running many runs
of one size, or a test suite, then compiles once. Each engine class keeps its own pool."""

import numpy as np


class PooledSystem:
    """Mixin of the engine systems: ``_key`` (compile-time shape) and ``_tree`` (their fields)."""

    _POOL: dict  # every subclass defines its own
    _POOL_MAX = 4

    @staticmethod
    def _bounds(r, r_bounds) -> tuple[float, float]:
        """(r_min, r_max) that size the cells and the pair list: given, or the radii's own."""
        r = np.asarray(r, dtype=np.float64)
        lo, hi = (float(r.min()), float(r.max())) if r_bounds is None else map(float, r_bounds)
        if r.min() < lo * (1 - 1e-12) or r.max() > hi * (1 + 1e-12):
            raise ValueError(f"radii outside r_bounds = {r_bounds}")
        return lo, hi

    @classmethod
    def _idle(cls, key):
        """A released system of this compile-time shape, or None."""
        idle = cls._POOL.get(key)
        return idle.pop() if idle else None

    def release(self) -> None:
        """Done with this system: kept for reuse (a few per process), else freed."""
        if self._tree is None or self._released:
            return
        self._released = True
        idle = self._POOL.setdefault(self._key, [])
        if sum(len(v) for v in self._POOL.values()) < self._POOL_MAX:
            idle.append(self)
        else:
            self.destroy()

    def destroy(self) -> None:
        """Free the fields now."""
        if self._tree is not None:
            self._tree.destroy()
            self._tree = None
