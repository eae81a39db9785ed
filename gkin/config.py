"""Run configuration: TOML → frozen dataclasses, validated before anything is written.

A configuration file for ``gkin run`` has one table per section below (``[sample]``,
``[contact]``, ``[time]``, ``[consolidation]``, ``[compression]``, ``[backend]``, and ``[cd]`` for the
contact-dynamics engine) plus the top-level keys ``engine`` and ``seed``. Every key is optional;
the defaults reproduce Tab. I of the paper (see ``configs/pfc2d_tab1.toml`` for the explicit
file; ``configs/cd_tab2_*.toml`` are Tab. II).

Which keys an engine reads: ``engine = "dem"`` ignores ``[cd]`` and ``sample.shape`` must be
``"disk"``; ``engine = "cd"`` (rigid grains) reads from ``[contact]`` only the two friction
coefficients, from ``[time]`` only ``skin``, and from ``[consolidation]`` everything but
``servo_gain``. Keys an engine ignores are not part of its run id.

Units are SI throughout: metres, kilograms, seconds, pascals, newtons per metre of stiffness.
Stresses given here are *compressive positive* (what a geomechanics user types: σ₀ = 100 kPa);
the tensors stored in the run follow the continuum convention (tension positive) — see
``docs/conventions.md``.

Errors name the key, its value and what is allowed, in one line::

    friction = -0.3 in [contact]: must be >= 0
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import tomllib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


class ConfigError(ValueError):
    """Bad input: the message is one line naming the key, its value and what is allowed."""


def _spec(default, doc: str, *, ge=None, gt=None, le=None, lt=None, choices=None):
    return field(
        default=default,
        metadata={"doc": doc, "ge": ge, "gt": gt, "le": le, "lt": lt, "choices": choices},
    )


ROTATION_CONDITIONS = ("free", "blocked", "bonded")
_POLYGON_KEYS = ("shape", "elongation", "min_vertices", "max_vertices", "vertex_jitter")


@dataclass(frozen=True)
class Sample:
    """The grains and the box they are generated in."""

    n_grains: int = _spec(2500, "number of grains", ge=2)
    d_min: float = _spec(1.8e-3, "smallest diameter, m (uniform distribution of diameters)", gt=0)
    d_max: float = _spec(2.2e-3, "largest diameter, m", gt=0)
    density: float = _spec(
        2650.0, "grain density, kg/m³ (assumption: Tab. I gives none; quartz)", gt=0
    )
    thickness: float = _spec(1.0, "out-of-plane thickness t, m (PFC2D: unit thickness)", gt=0)
    aspect_ratio: float = _spec(2.0, "height / width of the generation box", gt=0)
    width: float | None = _spec(
        None, "width of the generation box, m (default: sized so that the grains fit)", gt=0
    )
    gap: float = _spec(
        0.12, "generation lattice spacing = d_max·(1 + gap); grains jittered inside it", gt=0, le=1
    )
    shape: str = _spec(
        "disk", "grain shape: 'disk', 'polygon' (convex, no preferential direction) or 'elongated' "
        "(convex, aspect ratio 'elongation'); polygons need engine = 'cd'",
        choices=("disk", "polygon", "elongated"),
    )
    elongation: float = _spec(3.0, "aspect ratio of 'elongated' polygons", ge=1)
    min_vertices: int = _spec(5, "fewest vertices of a polygon (uniform on [min, max])", ge=3, le=16)
    max_vertices: int = _spec(8, "most vertices of a polygon", ge=3, le=16)
    vertex_jitter: float = _spec(
        0.3, "vertex angles φ_k = φ₀ + (2π/n)(k + ξ_k), ξ_k uniform on ±vertex_jitter", ge=0, lt=0.5
    )


@dataclass(frozen=True)
class Contact:
    """Contact law: linear springs, Coulomb friction, damping (PFC2D's linear model)."""

    stiffness_convention: str = _spec(
        "ball",
        "'ball': kn, ks are PFC2D ball stiffnesses, combined in series (two balls of 1e8 N/m "
        "make a 5e7 N/m contact); 'contact': kn, ks are the contact stiffnesses themselves",
        choices=("ball", "contact"),
    )
    kn: float = _spec(1e8, "normal stiffness, N/m", gt=0)
    ks: float = _spec(1e8, "shear stiffness, N/m", gt=0)
    friction: float = _spec(0.3, "grain–grain Coulomb friction coefficient μ", ge=0)
    wall_kn: float = _spec(1e8, "wall normal stiffness, N/m (same convention)", gt=0)
    wall_ks: float = _spec(1e8, "wall shear stiffness, N/m", gt=0)
    wall_friction: float = _spec(0.0, "grain–wall friction coefficient", ge=0)
    local_damping: float = _spec(0.7, "PFC local non-viscous damping α", ge=0, lt=1)
    normal_damping: float = _spec(0.0, "viscous normal damping ratio β_n (critical = 1)", ge=0, lt=1)
    shear_damping: float = _spec(0.0, "viscous shear damping ratio β_s", ge=0, lt=1)


@dataclass(frozen=True)
class Time:
    """Time step and neighbour list."""

    safety: float = _spec(
        0.2, "dt = safety · dt_critical, with dt_critical = 2·sqrt(m_min / (6 k_max))", gt=0, le=1
    )
    dt: float | None = _spec(None, "force a time step, s (must not exceed dt_critical)", gt=0)
    skin: float = _spec(0.1, "Verlet skin as a fraction of the mean diameter", gt=0, le=2)


@dataclass(frozen=True)
class Consolidation:
    """Isotropic consolidation by four servo-controlled walls."""

    stress: float = _spec(1e5, "target isotropic stress σ₀, Pa (compressive positive)", gt=0)
    tolerance: float = _spec(0.01, "|σ_wall/σ₀ − 1| allowed on every wall", gt=0, lt=1)
    equilibrium_ratio: float = _spec(
        1e-3, "mean unbalanced force / mean contact force below which the sample is static", gt=0
    )
    friction: float | None = _spec(
        None, "friction during consolidation (default: contact.friction)", ge=0
    )
    servo_gain: float = _spec(0.5, "PFC servo relaxation factor α (G = α A / (k_w N_c dt))", gt=0, le=1)
    max_wall_speed: float = _spec(0.2, "largest servo wall speed, m/s", gt=0)
    max_steps: int = _spec(3_000_000, "give up consolidating after this many steps", ge=1)
    check_every: int = _spec(2000, "steps between two checks of the criterion", ge=1)


@dataclass(frozen=True)
class Compression:
    """Biaxial compression: top wall at constant velocity, bottom fixed, lateral servo walls."""

    velocity: float = _spec(0.01, "top wall velocity, m/s (downwards)", gt=0)
    lateral_stress: float | None = _spec(
        None, "σ₃ held by the lateral walls, Pa (default: consolidation.stress)", gt=0
    )
    axial_strain: float = _spec(0.2, "stop at this axial strain", gt=0, lt=1)
    frame_every: float = _spec(0.005, "record a frame every Δε_axial", gt=0, lt=1)
    condition: str = _spec("free", "rotation condition during compression", choices=ROTATION_CONDITIONS)


@dataclass(frozen=True)
class ContactDynamics:
    """Moreau–Jean contact dynamics (``engine = "cd"``): rigid grains, NLGS solver."""

    dt: float = _spec(2e-5, "time step h, s", gt=0)
    theta: float = _spec(0.5, "θ of the θ-method", ge=0.5, le=1)
    restitution: float = _spec(0.0, "Newton normal restitution e", ge=0, le=1)
    alert: float = _spec(0.02, "alert distance as a fraction of the mean diameter", gt=0, le=0.5)
    tolerance: float = _spec(
        1.666e-4, "NLGS stops when sqrt(Σ|Δr|²/Σ|r|²) over a sweep is below this (LMGC90's Quad norm)",
        gt=0, lt=1,
    )
    compaction_tolerance: float = _spec(
        1e-2, "NLGS tolerance (and at most 200 sweeps a step) while the walls compact the initial "
        "loose sample, until every wall stress is within 10 × consolidation.tolerance of σ₀", gt=0, lt=1,
    )
    max_iterations: int = _spec(2000, "most NLGS sweeps in one step", ge=1)
    check_every: int = _spec(10, "NLGS sweeps between two convergence checks", ge=1)
    sweep_order: str = _spec("forward", "order of the contacts in a sweep",
                             choices=("forward", "backward", "alternating", "shuffled"))
    wall_mass: float = _spec(
        1.0, "mass of a pressure-controlled wall, as a fraction of the total mass of the grains", gt=0
    )


@dataclass(frozen=True)
class Backend:
    """Where the kernels run. Not part of the run id: it changes speed, not physics."""

    arch: str = _spec("cpu", "Taichi backend", choices=("cpu", "gpu"))
    threads: int = _spec(1, "CPU threads (1: one serialized kernel for many steps)", ge=1)
    precision: str = _spec("f64", "floating-point precision", choices=("f64", "f32"))


@dataclass(frozen=True)
class Branch:
    """Continue a stored run from one of its frames under another condition (a child run)."""

    parent: str = _spec("", "run id of the parent")
    frame: int = _spec(0, "frame of the parent to start from", ge=0)
    condition: str = _spec("free", "rotation condition of the child", choices=ROTATION_CONDITIONS)
    increment: float = _spec(0.01, "axial strain increment to run", gt=0, lt=1)
    frame_every: float | None = _spec(None, "frames every Δε (default: the parent's)", gt=0)


@dataclass(frozen=True)
class RunConfig:
    engine: str = _spec(
        "dem", "simulation engine: 'dem' (soft contacts, PFC2D-like) or 'cd' (contact dynamics, rigid)",
        choices=("dem", "cd"),
    )
    seed: int = _spec(1, "random seed of the sample", ge=0)
    sample: Sample = field(default_factory=Sample)
    contact: Contact = field(default_factory=Contact)
    time: Time = field(default_factory=Time)
    consolidation: Consolidation = field(default_factory=Consolidation)
    compression: Compression = field(default_factory=Compression)
    cd: ContactDynamics = field(default_factory=ContactDynamics)
    backend: Backend = field(default_factory=Backend)
    branch: Branch | None = None

    # ----------------------------------------------------------------- derived quantities
    def physics_dict(self) -> dict[str, Any]:
        """The parameters that define the result (everything but the backend)."""
        d = to_dict(self)
        d.pop("backend")
        if d.get("branch") is None:
            d.pop("branch", None)
        if self.engine == "dem":
            d.pop("cd")
            for k in _POLYGON_KEYS:
                d["sample"].pop(k)
        else:
            d["contact"] = {k: d["contact"][k] for k in ("friction", "wall_friction")}
            d["time"] = {"skin": d["time"]["skin"]}
            d["consolidation"].pop("servo_gain")
            if self.sample.shape == "disk":
                for k in _POLYGON_KEYS:
                    d["sample"].pop(k)
            elif self.sample.shape == "polygon":
                d["sample"].pop("elongation")
        return d

    def run_id(self) -> str:
        """Short hash of the canonical resolved parameters: the same run is never computed twice."""
        text = json.dumps(self.physics_dict(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:12]

    @property
    def lateral_stress(self) -> float:
        c = self.compression.lateral_stress
        return self.consolidation.stress if c is None else c


# --------------------------------------------------------------------------- validation
def _section_of(cls) -> str:
    return cls.__name__.lower()


def _type_name(tp) -> str:
    return {int: "an integer", float: "a number", str: "a string", bool: "true or false"}.get(
        tp, str(tp)
    )


def _check_value(section: str, key: str, value, f: dataclasses.Field, tp):
    where = f"in [{section}]" if section else "at top level"
    optional = False
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        optional = len(args) < len(typing.get_args(tp))
        tp = args[0]
    if value is None and optional:
        return None
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key} = {value!r} {where}: must be {_type_name(float)}")
        value = float(value)
        if not math.isfinite(value):
            raise ConfigError(f"{key} = {value!r} {where}: must be finite")
    elif tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key} = {value!r} {where}: must be {_type_name(int)}")
    elif tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key} = {value!r} {where}: must be {_type_name(str)}")
    m = f.metadata
    if m.get("choices") and value not in m["choices"]:
        allowed = ", ".join(repr(c) for c in m["choices"])
        raise ConfigError(f"{key} = {value!r} {where}: must be one of {allowed}")
    for op, test, word in (
        ("ge", lambda v, b: v >= b, ">="),
        ("gt", lambda v, b: v > b, ">"),
        ("le", lambda v, b: v <= b, "<="),
        ("lt", lambda v, b: v < b, "<"),
    ):
        bound = m.get(op)
        if bound is not None and not test(value, bound):
            raise ConfigError(f"{key} = {value!r} {where}: must be {word} {bound:g}")
    return value


def _build(cls, data: dict, section: str):
    if not isinstance(data, dict):
        raise ConfigError(f"[{section}] = {data!r}: must be a table")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for key in data:
        if key not in fields:
            allowed = ", ".join(sorted(fields))
            where = f"in [{section}]" if section else "at top level"
            raise ConfigError(f"{key} = {data[key]!r} {where}: unknown key (allowed: {allowed})")
    kwargs = {}
    for name, f in fields.items():
        tp = hints[name]
        sub = _dataclass_type(tp)
        if sub is not None:
            if data.get(name) is not None:  # None: an absent optional section (from to_dict)
                kwargs[name] = _build(sub, data[name], name)
            continue
        if name in data:
            kwargs[name] = _check_value(section, name, data[name], f, tp)
    return cls(**kwargs)


def _dataclass_type(tp):
    if dataclasses.is_dataclass(tp):
        return tp
    for a in typing.get_args(tp):
        if dataclasses.is_dataclass(a):
            return a
    return None


def _cross_checks(cfg: RunConfig) -> None:
    s = cfg.sample
    if s.d_min > s.d_max:
        raise ConfigError(
            f"d_min = {s.d_min!r} in [sample]: must be <= d_max = {s.d_max!r}"
        )
    if s.width is not None:
        from gkin.engines.grains import lattice_capacity

        cap = lattice_capacity(s.width, s.width * s.aspect_ratio, s.d_max * (1 + s.gap))
        if s.n_grains > cap:
            raise ConfigError(
                f"n_grains = {s.n_grains} in [sample]: at most {cap} fit a "
                f"{s.width:g} m × {s.width * s.aspect_ratio:g} m box at spacing d_max·(1+gap)"
            )
    if s.min_vertices > s.max_vertices:
        raise ConfigError(
            f"min_vertices = {s.min_vertices} in [sample]: must be <= max_vertices = {s.max_vertices}"
        )
    if cfg.engine == "dem" and s.shape != "disk":
        raise ConfigError(
            f"shape = {s.shape!r} in [sample]: engine 'dem' takes only 'disk' (polygons need engine = 'cd')"
        )
    if cfg.engine == "cd":
        if cfg.backend.threads != 1:
            raise ConfigError(
                f"threads = {cfg.backend.threads} in [backend]: engine 'cd' runs one serialized kernel "
                "(Gauss–Seidel sweeps are sequential); must be 1"
            )
        if cfg.backend.arch != "cpu":
            raise ConfigError(
                f"arch = {cfg.backend.arch!r} in [backend]: engine 'cd' has no GPU variant; must be 'cpu'"
            )
    c = cfg.compression
    if c.frame_every > c.axial_strain:
        raise ConfigError(
            f"frame_every = {c.frame_every!r} in [compression]: must be <= axial_strain = {c.axial_strain!r}"
        )
    if cfg.time.dt is not None and cfg.engine == "dem":
        from gkin.engines.timestep import critical_time_step

        dtc = critical_time_step(cfg)
        if cfg.time.dt > dtc:
            raise ConfigError(
                f"dt = {cfg.time.dt!r} in [time]: must be <= the critical time step {dtc:.4g} s"
            )


def from_dict(data: dict) -> RunConfig:
    """Validate a plain dict (the TOML document) into a :class:`RunConfig`."""
    cfg = _build(RunConfig, data, "")
    _cross_checks(cfg)
    return cfg


def load(path: str | Path) -> RunConfig:
    """Read and validate a run configuration file."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"config = {str(p)!r}: no such file")
    try:
        data = tomllib.loads(p.read_text())
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"config = {str(p)!r}: not valid TOML ({e})") from None
    return from_dict(data)


def to_dict(obj) -> dict:
    """A dataclass tree as plain TOML/JSON-able values (None kept)."""
    return dataclasses.asdict(obj)


def flatten(d: dict, prefix: str = "") -> dict:
    """Nested parameters as {"section.key": value} (tables of runs show what varies)."""
    out = {}
    for k, v in (d or {}).items():
        if isinstance(v, dict):
            out.update(flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def replace(cfg: RunConfig, **sections) -> RunConfig:
    """A copy of ``cfg`` with whole sections or top-level keys replaced."""
    return dataclasses.replace(cfg, **sections)
