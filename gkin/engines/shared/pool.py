"""Reuse of engine systems: Taichi compiles kernels per instance (seconds each), so a released
system is kept and handed out again for the same compile-time shape. A worker running many runs
of one size, or a test suite, then compiles once. Each engine class keeps its own pool.

A new instance compiles every kernel afresh even for a shape compiled before in the same process
(Taichi's offline cache is keyed by the fields' tree, which a new instance does not share:
measured 13–15 s for a new DEM system of an already compiled shape, 1.4 s from the pool), so the
pool keeps the most recently released systems and gives up the least recently released first."""

import numpy as np


class PooledSystem:
    """Mixin of the engine systems: ``_key`` (compile-time shape), ``_tree`` (their fields), ``n`` (grains)."""

    _POOL: dict  # every subclass defines its own: shape key → idle systems, least recently released key first
    _POOL_MAX = 8  # idle systems kept per engine class
    _POOL_GRAINS = 200_000  # and grains among them (the fields of large systems are not kept idle)

    @staticmethod
    def _bounds(r, r_bounds) -> tuple[float, float]:
        """(r_min, r_max) that size the cells and the pair list: given, or the radii's own."""
        r = np.asarray(r, dtype=np.float64)
        lo, hi = (float(r.min()), float(r.max())) if r_bounds is None else map(float, r_bounds)
        if r.min() < lo * (1 - 1e-12) or r.max() > hi * (1 + 1e-12):
            raise ValueError(f"radii outside r_bounds = {r_bounds}")
        return lo, hi

    @classmethod
    def _pooled(cls, key, *grains, **shape):
        """A system of compile-time shape ``key`` for these grains: a released one reset and
        loaded with ``grains`` (``_reset``, ``_load``), or else a new one, ``cls(*grains, **shape)``
        (compiled on first use). Both engines' ``create``."""
        sys = cls._idle(key)
        if sys is None:
            return cls(*grains, **shape)
        sys._reset()
        sys._load(*grains)
        return sys

    @classmethod
    def _idle(cls, key):
        """A released system of this compile-time shape, or None."""
        idle = cls._POOL.get(key)
        if not idle:
            return None
        sys = idle.pop()
        if not idle:
            del cls._POOL[key]
        return sys

    def release(self) -> None:
        """Done with this system: kept for reuse, the least recently released systems freed
        beyond ``_POOL_MAX`` systems or ``_POOL_GRAINS`` grains."""
        if self._tree is None or self._released:
            return
        self._released = True
        if self.n > self._POOL_GRAINS:  # too large to keep idle: the others stay
            self.destroy()
            return
        pool = self._POOL
        pool[self._key] = pool.pop(self._key, []) + [self]  # its key now the most recent
        while pool:
            idle = [s for v in pool.values() for s in v]
            if len(idle) <= self._POOL_MAX and sum(s.n for s in idle) <= self._POOL_GRAINS:
                break
            oldest = next(iter(pool))
            pool[oldest].pop(0).destroy()
            if not pool[oldest]:
                del pool[oldest]

    def destroy(self) -> None:
        """Free the fields now."""
        if self._tree is not None:
            self._tree.destroy()
            self._tree = None
