"""What the biaxial protocol may call on an engine, and what both engines share.

:class:`Engine` is the interface (a ``typing.Protocol``): the protocol (:mod:`gkin.engines.shared.biaxial`,
:mod:`gkin.engines.shared.preparation`) knows engines only through it, and picks one by the
configuration's ``engine`` key (:func:`gkin.engines.engine_class`).

:class:`EngineBase` holds what the soft-contact DEM (:mod:`gkin.engines.dem`) and contact dynamics
(:mod:`gkin.engines.cd`) have in common: pooling of compiled systems (:mod:`gkin.engines.shared.pool`),
the time step and step count, gravity, radius growth, the rotation conditions' codes, the
neighbour-list controls, inverse masses and inertias, and the unbalanced-force diagnostics.
Its kernels use the fields ``radius``, ``radius0``, ``w``, the parameter field ``prm`` named by
the subclass's ``PRM`` slots and the integer state ``ist`` named by ``IST``.
"""

from collections.abc import Callable
from typing import Protocol

import numpy as np
import taichi as ti

from gkin.core.frame import Contacts, GrainState, WallContacts, WallState
from gkin.core.mechanics import at_coulomb_limit
from gkin.engines.shared.broadphase import N_PAIRS, OVERFLOW, REBUILDS
from gkin.engines.shared.pool import PooledSystem
from gkin.engines.shared.slots import Slots
from gkin.errors import SurroundingsError

FREE, BLOCKED = 0, 1  # rotation conditions in the kernels ("bonded" is FREE with bonded pairs)
CONDITIONS = ("free", "blocked", "bonded")


class EngineError(SurroundingsError):
    """An engine cannot go on (its neighbour list or contact list overflowed, a system was used
    after release, stored contacts do not fit the configuration)."""


def inverse(values) -> np.ndarray:
    """1/values where values > 0, else 0 (fixed grains, blocked rotations)."""
    v = np.asarray(values, dtype=np.float64)
    return np.where(v > 0, 1.0 / np.where(v > 0, v, 1.0), 0.0)


def unbalanced_ratio(sum_unbalanced: float, n: int, sum_fn: float, n_contacts: float) -> float:
    """Mean unbalanced force per grain over the mean contact normal force (∞ without contacts)."""
    mean_f = sum_fn / n_contacts if n_contacts > 0 else 0.0
    return float((sum_unbalanced / n) / mean_f) if mean_f > 0 else float("inf")


class Engine(Protocol):
    """What the biaxial protocol and the preparation call on an engine system."""

    n: int
    average_steps: int  # steps whose mean forces a frame reports
    CHUNK_STEPS: int  # steps between two progress reports

    @classmethod
    def from_config(cls, cfg, grains, region) -> "Engine": ...
    @staticmethod
    def time_step(cfg) -> float: ...

    # state
    dt: float
    step_count: int
    scale: float

    def set_state(self, position, velocity=None, spin=None, rotation=None) -> None: ...
    def state(self) -> GrainState: ...
    def contacts(self) -> Contacts: ...
    def wall_contacts(self) -> WallContacts: ...
    def wall_state(self) -> WallState: ...
    def wall_positions(self) -> np.ndarray: ...

    # control
    def set_wall(self, k: int, *, mode: int, pos=None, target=0.0, speed=0.0) -> None: ...
    def set_friction(self, mu: float, wall_mu: float | None = None) -> None: ...
    def set_growth(self, scale: float, rate: float = 0.0) -> None: ...
    def set_compaction(self, strain_rate: float, outward_only: bool = False) -> None: ...
    def set_condition(self, condition: str) -> int: ...
    def set_wall_speeds(self, speeds) -> None: ...
    def zero_velocities(self) -> None: ...
    def advance(self, nsteps: int, diagnostics: bool = True) -> dict: ...
    def force_rebuild(self) -> None: ...

    # the protocol's phases: what each engine needs beyond the common controls
    def begin_compaction(self, cfg) -> None: ...
    def isotropic_reached(self, mean_stress_error: float, unbalanced: float, cfg) -> bool: ...
    def end_compaction(self, cfg) -> None: ...
    def begin_rest(self, cfg) -> None: ...
    def begin_compression(self, cfg) -> None: ...
    def restore_contacts(self, contacts: Contacts, wall_contacts: WallContacts, bonded) -> None: ...
    def restore_walls(self, inward_speed, force) -> None: ...
    def release(self) -> None: ...


class EngineBase(PooledSystem):
    """The parts both engine systems share (module docstring). Subclasses set ``PRM``, ``IST``
    and ``DIAG`` (:class:`Slots` with at least DT, SCALE, GROW, MU; CONDITION, REBUILD, ERROR,
    STEP; UNBAL, SUMFN, NCONTACT, KE, SLIDING), ``shape_key`` (the compile-time shape, from
    :meth:`create`'s arguments), ``_run`` (the engine's kernels for some steps), ``ERRORS``
    (what each code its kernels leave in ``IST.ERROR`` means) and define ``nl`` (the neighbour
    list), ``radius``, ``radius0``, ``w`` and ``diag``."""

    PRM: Slots
    IST: Slots
    DIAG: Slots
    ERRORS: dict[int, str]  # IST.ERROR code → message (str.format'ed with the system's attributes)
    CHUNK_STEPS = 1000
    average_steps = 1

    # what each engine gives (declared here, defined there): its compile-time shape from
    # create's arguments, a classmethod; its kernels for ``nsteps`` steps, diagnostics gathered
    # on the last one when asked
    shape_key: Callable[..., tuple]
    _run: Callable[[int, bool], None]

    # ------------------------------------------------------------------ create
    @classmethod
    def create(cls, *grains, **shape):
        """A system for these grains, a released one of the same compile-time shape
        (``shape_key``) when the pool has one (:mod:`gkin.engines.shared.pool`)."""
        return cls._pooled(cls.shape_key(*grains, **shape), *grains, **shape)

    # ------------------------------------------------------------------ advance
    def advance(self, nsteps: int, diagnostics: bool = True) -> dict:
        """Run ``nsteps`` steps (the engine's ``_run``); the contact statistics of
        :meth:`diagnostics` from the last step, the solver's sums over all of them."""
        self._require_live()
        self._zero_diag()
        if nsteps > 0:
            self._run(nsteps, diagnostics)
        self._check()
        return self.diagnostics(diagnostics and nsteps > 0)

    def _check(self) -> None:
        """Raise the error a kernel left in ``IST.ERROR`` (``ERRORS``)."""
        code = int(self.ist[self.IST.ERROR])
        if code:
            raise EngineError(self.ERRORS.get(code, "kernel error code {code}").format(self=self, code=code))

    @ti.kernel
    def _zero_diag(self):
        for k in range(self.DIAG.size):
            self.diag[k] = 0.0

    def diagnostics(self, valid: bool = True) -> dict:
        """The unbalanced-force ratio and kinetic energy (NaN unless ``valid``: gathered on the
        last step), contacts and sliding contacts, list rebuilds, and the engine's own
        (``_solver_diagnostics``)."""
        d = self.diag.to_numpy()
        D = self.DIAG
        nc = d[D.NCONTACT]
        ratio = unbalanced_ratio(d[D.UNBAL], self.n, d[D.SUMFN], nc)
        out = {
            "unbalanced_ratio": ratio if valid else float("nan"),
            "kinetic_energy": float(d[D.KE]) if valid else float("nan"),
            "n_contacts": int(nc),
            "n_sliding": int(d[D.SLIDING]),
            "rebuilds": int(self.nl.state[REBUILDS]),
        }
        return out | self._solver_diagnostics(d)

    def _solver_diagnostics(self, d: np.ndarray) -> dict:
        return {}

    # ------------------------------------------------------------------ which kernel
    # Each engine has a serialized kernel ("serial"), a kernel for a CPU's threads and one for a
    # GPU; the CPU threads' kernel runs from PARALLEL_MIN_GRAINS grains (below it, several threads
    # are slower than one: the engines' benchmarks measure the crossover).
    THREADS_KERNEL: str
    GPU_KERNEL: str
    PARALLEL_MIN_GRAINS: int
    FORCE_KERNEL: str | None = None  # benchmarks and tests may pin one

    @classmethod
    def kernel_for(cls, n: int, threads: int) -> str:
        """The kernel a system of ``n`` grains runs with ``threads`` CPU threads (or a GPU)."""
        from gkin.engines.shared import backend

        if cls.FORCE_KERNEL is not None:
            return cls.FORCE_KERNEL
        if (backend.current() or {}).get("arch") == "gpu":
            return cls.GPU_KERNEL
        return cls.THREADS_KERNEL if threads > 1 and n >= cls.PARALLEL_MIN_GRAINS else "serial"

    # ------------------------------------------------------------------ time
    @property
    def dt(self) -> float:
        return self._dt

    @dt.setter
    def dt(self, value: float) -> None:
        self._dt = float(value)
        self.prm[self.PRM.DT] = value

    @property
    def step_count(self) -> int:
        return int(self.ist[self.IST.STEP])

    @step_count.setter
    def step_count(self, value: int) -> None:
        self.ist[self.IST.STEP] = value

    @property
    def friction(self) -> float:
        """μ of the grain–grain contacts now (``set_friction``)."""
        return float(self.prm[self.PRM.MU])

    def _contacts(self, pair, point, normal, fn, ft, slipping, bonded) -> Contacts:
        """The typed contact table; *sliding* (at the Coulomb limit, the one meaning of both
        engines: :func:`gkin.core.mechanics.at_coulomb_limit`) from the forces and μ now."""
        return Contacts(
            pair=pair,
            point=point,
            normal=normal,
            fn=fn,
            ft=ft,
            sliding=at_coulomb_limit(fn, ft, self.friction, bonded),
            slipping=slipping,
            bonded=bonded,
        )

    def set_gravity(self, g) -> None:
        self.prm[self.PRM.GX], self.prm[self.PRM.GY] = g

    # ------------------------------------------------------------------ radius growth
    def set_growth(self, scale: float, rate: float = 0.0) -> None:
        """Every grain becomes ``scale`` × its full size (about its centroid); it then grows at
        Ṙ/R = ``rate`` (1/s) a step until full size (0: no growth)."""
        self.prm[self.PRM.SCALE] = scale
        self.prm[self.PRM.GROW] = rate * self._dt
        self._apply_scale()

    @property
    def scale(self) -> float:
        return float(self.prm[self.PRM.SCALE])

    @ti.kernel
    def _apply_scale(self):
        for i in range(self.n):
            self.radius[i] = self.prm[self.PRM.SCALE] * self.radius0[i]

    # ------------------------------------------------------------------ rotation conditions
    @staticmethod
    def _check_condition(condition: str) -> None:
        if condition not in CONDITIONS:
            raise ValueError(f"rotation condition {condition!r}: must be one of {', '.join(CONDITIONS)}")

    @ti.kernel
    def _zero_spin(self):
        for i in range(self.n):
            self.w[i] = 0.0

    def zero_velocities(self) -> None:
        """Every grain and wall at rest: velocities, spins and the walls' speeds zero (positions,
        rotations and the contacts' history kept): the preparation's last step when a static
        sample still drifts or spins (:mod:`gkin.engines.shared.preparation`, step 4)."""
        st = self.state()
        self.set_state(st.position, None, None, st.rotation)
        self.set_wall_speeds(np.zeros(4))

    # ------------------------------------------------------------------ neighbour list
    def force_rebuild(self) -> None:
        """Rebuild the list at the start of the next step (frame boundaries: a restart from
        this state then sees exactly the same list, hence bitwise the same trajectory)."""
        self.ist[self.IST.REBUILD] = 1

    def n_pairs(self) -> int:
        return int(self.nl.state[N_PAIRS])

    def _list_overflowed(self) -> bool:
        return bool(self.nl.state[OVERFLOW])

    def _require_live(self) -> None:
        if self._tree is None or self._released:
            raise EngineError(f"this {type(self).__name__} system was released")

    # ------------------------------------------------------------------ phases (defaults)
    def begin_compaction(self, cfg) -> None:
        """Engine settings for the isotropic compaction (none by default)."""

    def isotropic_reached(self, mean_stress_error: float, unbalanced: float, cfg) -> bool:
        """The isotropic phase is over: the mean wall stress at σ₀ and the sample static."""
        c = cfg.consolidation
        return mean_stress_error <= c.tolerance and unbalanced <= c.equilibrium_ratio

    def end_compaction(self, cfg) -> None:
        """Engine settings back from the compaction's (none by default)."""

    def begin_rest(self, cfg) -> None:
        """Engine settings while a zeroed sample re-equilibrates to rest (none by default)."""

    def begin_compression(self, cfg) -> None:
        """Engine settings for the compression and its branches (none by default)."""
