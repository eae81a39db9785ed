"""Run configuration: TOML → frozen dataclasses, validated before anything is written.

A configuration file for ``gkin run`` has one table per section below (``[sample]``,
``[preparation]``, ``[contact]``, ``[time]``, ``[consolidation]``, ``[compression]``, ``[backend]``,
and ``[cd]`` for the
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

from gkin.errors import InputError


class ConfigError(InputError):
    """Bad input: the message is one line naming the key, its value and what is allowed."""


def _spec(default, doc: str, *, ge=None, gt=None, le=None, lt=None, choices=None, nonempty=False):
    """A declared key: its default, what it is, and what values it takes (bounds and choices;
    for a list, ``tuple[X, ...]``, of each value, and ``nonempty``); :func:`build` checks them."""
    return field(
        default=default,
        metadata={"doc": doc, "ge": ge, "gt": gt, "le": le, "lt": lt, "choices": choices, "nonempty": nonempty},
    )


ROTATION_CONDITIONS = ("free", "blocked", "bonded")
MAX_GAS_FRACTION = 0.4  # random sequential addition of these shapes jams not far above
_POLYGON_KEYS = ("shape", "elongation", "min_vertices", "max_vertices", "vertex_jitter")


@dataclass(frozen=True)
class Sample:
    """The grains and the box they are generated in."""

    n_grains: int = _spec(2500, "number of grains", ge=2)
    d_min: float = _spec(1.8e-3, "smallest diameter, m (uniform distribution of diameters)", ge=1e-6, le=1.0)
    d_max: float = _spec(2.2e-3, "largest diameter, m", ge=1e-6, le=1.0)
    density: float = _spec(2650.0, "grain density, kg/m³ (assumption: Tab. I gives none; quartz)", gt=0)
    thickness: float = _spec(1.0, "out-of-plane thickness t, m (PFC2D: unit thickness)", gt=0)
    aspect_ratio: float = _spec(
        2.0, "height / width of the sample: of the gas, kept by the isotropic preparation to frame 0", gt=0
    )
    width: float | None = _spec(
        None,
        "width of the initial gas's box, m (default: sized from the grains' true areas and "
        "preparation.initial_fraction)",
        gt=0,
    )
    shape: str = _spec(
        "disk",
        "grain shape: 'disk', 'polygon' (convex, no preferential direction) or 'elongated' "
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
        0.4,
        "dt = safety · dt_critical, dt_critical = 2·sqrt(m_min / (4 Z_max k_max)) the limit of a "
        "dense packing (Z_max = 6 contacts, the triangular lattice), half the one-contact limit",
        gt=0,
        le=0.5,
    )
    dt: float | None = _spec(None, "force a time step, s (at most 0.5 · dt_critical)", gt=0)
    skin: float = _spec(0.1, "Verlet skin as a fraction of the mean diameter", gt=0, le=2)


@dataclass(frozen=True)
class Preparation:
    """How the sample is made: a random gas, compacted isotropically to σ₀ (see
    :mod:`gkin.engines.shared.preparation`). The contact friction is restored before compression."""

    method: str = _spec(
        "walls",
        "'walls': the four walls close at one strain rate (each at a speed proportional to the "
        "box length it shortens); 'radius_growth': the grains grow in a fixed box (PFC's radius "
        "expansion), then the walls close",
        choices=("walls", "radius_growth"),
    )
    initial_fraction: float = _spec(
        0.3,
        "solid fraction of the random gas (true grain areas / box area), the same for every shape",
        gt=0,
        le=MAX_GAS_FRACTION,
    )
    box_fraction: float = _spec(
        0.8,
        "radius_growth: solid fraction of the fixed box once the grains have grown to full size",
        gt=0,
        lt=1,
    )
    friction: float | None = _spec(
        None,
        "grain–grain friction while preparing (default: contact.friction); 0 gives the densest "
        "sample, contact.friction or more a loose one",
        ge=0,
    )
    strain_rate: float = _spec(
        1.0,
        "fastest isotropic compaction rate, 1/s: walls move at ½ ε̇ × the length they shorten; grains grow at Ṙ/R = ε̇",
        gt=0,
    )


@dataclass(frozen=True)
class Consolidation:
    """The consolidated state: isotropic stress σ₀ on every wall, static sample."""

    stress: float = _spec(1e5, "target isotropic stress σ₀, Pa (compressive positive)", gt=0)
    tolerance: float = _spec(0.01, "|σ_wall/σ₀ − 1| allowed on every wall", gt=0, lt=1)
    equilibrium_ratio: float = _spec(
        1e-3, "mean unbalanced force / mean contact force below which the sample is static", gt=0
    )
    servo_gain: float = _spec(0.5, "PFC servo relaxation factor α (G = α A / (k_w N_c dt))", gt=0, le=1)
    max_wall_speed: float = _spec(0.2, "largest wall speed while preparing, m/s", gt=0)
    max_steps: int = _spec(3_000_000, "give up consolidating after this many steps", ge=1)
    check_every: int = _spec(2000, "steps between two checks of the criterion", ge=1)
    rest_velocity: float = _spec(
        0.01,
        "at rest: the grains' mass-mean speed |Σ m v|/Σ m at most this fraction of compression.velocity "
        "(a uniform drift, which the unbalanced force cannot see)",
        gt=0,
    )
    rest_spin: float = _spec(
        0.05,
        "at rest: the grains' rms spin × radius at most this fraction of compression.velocity (rattlers' free spins)",
        gt=0,
    )
    rest_speed: float | None = _spec(
        None,
        "the speed, m/s, rest_velocity and rest_spin are fractions of (default: compression.velocity); "
        "a study of loading rates sets its slowest, so that every rate starts from the same sample",
        gt=0,
    )


@dataclass(frozen=True)
class Compression:
    """Biaxial compression: top wall at constant velocity, bottom fixed, lateral servo walls."""

    velocity: float = _spec(0.01, "top wall velocity, m/s (downwards)", gt=0)
    lateral_stress: float | None = _spec(None, "σ₃ held by the lateral walls, Pa (default: consolidation.stress)", gt=0)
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
        1.666e-4,
        "NLGS stops when sqrt(Σ|Δr|²/Σ|r|²) over a sweep is below this (LMGC90's Quad norm)",
        gt=0,
        lt=1,
    )
    compaction_tolerance: float = _spec(
        1e-2,
        "NLGS tolerance (and at most 200 sweeps a step) while the walls compact the initial "
        "loose sample, until the mean wall stress is within consolidation.tolerance of σ₀",
        gt=0,
        lt=1,
    )
    rest_tolerance: float = _spec(
        1e-6,
        "NLGS tolerance once a static sample's velocities are zeroed, until it is at rest (the "
        "solver's residual impulses at the test's tolerance keep the grains moving: rms spin·R 30–80 % of "
        "the loading speed at 1.666e-4, 3 % at 1e-5, 0.3 % at 1e-6 on 300 disks)",
        gt=0,
        lt=1,
    )
    max_iterations: int = _spec(2000, "most NLGS sweeps in one step", ge=1)
    check_every: int = _spec(10, "NLGS sweeps between two convergence checks", ge=1)
    sweep_order: str = _spec(
        "forward", "order of the contacts in a sweep", choices=("forward", "backward", "alternating", "shuffled")
    )
    wall_mass: float = _spec(
        0.1,
        "mass of a pressure-controlled wall, as a fraction of the total mass of the grains (a "
        "heavy wall's inertia shows in the stress it applies when the sample yields)",
        gt=0,
    )
    gap_correction: float = _spec(
        0.1,
        "β: Signorini on the anticipated gap, g + h·u_n⁺ ≥ (1 − β)·min(g, 0): each step removes the "
        "fraction β of an interpenetration (the drift the solver's tolerance leaves); 0 only stops it "
        "growing, 1 removes it in one step (many more sweeps). The preparation uses 1",
        ge=0,
        le=1,
    )
    max_interpenetration: float = _spec(
        2.5e-4,
        "s / d_mean: the anticipated gap at the next detection is never below −s (a contact deeper "
        "than that is brought back to −s in one step; β alone acts on the shallower ones)",
        gt=0,
        le=0.1,
    )
    average_steps: int = _spec(
        200,
        "K: a frame's wall stresses and contact forces (and a consolidation check's wall "
        "stresses) are their means over the last K steps (rigid contacts' impulses fluctuate from "
        "step to step)",
        ge=1,
    )


@dataclass(frozen=True)
class Backend:
    """Where the kernels run. Not part of the run id: it changes speed, not physics."""

    arch: str = _spec("cpu", "Taichi backend", choices=("cpu", "gpu"))
    threads: int = _spec(
        1,
        "CPU threads (1: one serialized kernel for many steps; from DEM.PARALLEL_MIN_GRAINS "
        "grains the DEM's slab kernel, from ContactDynamics.PARALLEL_MIN_GRAINS the "
        "contact dynamics' threaded solver)",
        ge=1,
    )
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
        "dem",
        "simulation engine: 'dem' (soft contacts, PFC2D-like) or 'cd' (contact dynamics, rigid)",
        choices=("dem", "cd"),
    )
    seed: int = _spec(1, "random seed of the sample", ge=0)
    sample: Sample = field(default_factory=Sample)
    preparation: Preparation = field(default_factory=Preparation)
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
        prep = d["preparation"]
        if prep["friction"] is None:  # resolved: the same physics has one id
            prep["friction"] = self.contact.friction
        if self.preparation.method != "radius_growth":
            prep.pop("box_fraction")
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
def _type_name(tp) -> str:
    return {int: "an integer", float: "a number", str: "a string", bool: "true or false"}.get(tp, str(tp))


def _problem(value, tp, m) -> tuple[Any, str | None]:
    """(the value as stored, what is wrong with it or None) for one value of type ``tp`` under
    the bounds and choices of metadata ``m``."""
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return value, f"must be {_type_name(float)}"
        value = float(value)
        if not math.isfinite(value):
            return value, "must be finite"
    elif tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            return value, f"must be {_type_name(int)}"
    elif tp is str:
        if not isinstance(value, str):
            return value, f"must be {_type_name(str)}"
    if m.get("choices") and value not in m["choices"]:
        return value, f"must be one of {', '.join(repr(c) for c in m['choices'])}"
    for op, test, word in (
        ("ge", lambda v, b: v >= b, ">="),
        ("gt", lambda v, b: v > b, ">"),
        ("le", lambda v, b: v <= b, "<="),
        ("lt", lambda v, b: v < b, "<"),
    ):
        bound = m.get(op)
        if bound is not None and not test(value, bound):
            return value, f"must be {word} {bound:g}"
    return value, None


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
    m = f.metadata
    if typing.get_origin(tp) is tuple:  # a TOML list of values of one type
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{key} = {value!r} {where}: must be a list")
        if m.get("nonempty") and not value:
            raise ConfigError(f"{key} = [] {where}: must list at least one value")
        out = []
        for item in value:
            item, problem = _problem(item, typing.get_args(tp)[0], m)
            if problem:
                raise ConfigError(f"{key} = {list(value)!r} {where}: every value {problem} ({item!r} is not)")
            out.append(item)
        return tuple(out)
    value, problem = _problem(value, tp, m)
    if problem:
        raise ConfigError(f"{key} = {value!r} {where}: {problem}")
    return value


def build(cls, data: dict, section: str):
    """The frozen dataclass ``cls`` from the TOML table ``data`` (``[section]``; "" the top
    level): unknown keys refused, every key's type, bounds and choices checked as its
    :func:`_spec` declares, nested sections built alike; the class's ``__post_init__`` then
    checks what its keys must satisfy together. One-line :class:`ConfigError` naming the key."""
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
                kwargs[name] = build(sub, data[name], name)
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


def _whole_frames(value: float, every: float, key: str, section: str) -> None:
    """A strain the run must reach in whole frames of ``every`` (frames are stored every
    ``every``: another strain would end the run at the nearest frame, not where asked)."""
    n = value / every
    if abs(n - round(n)) > 1e-6 * max(1.0, n):
        lo, hi = math.floor(n) * every, math.ceil(n) * every
        near = f"{lo:.6g} or {hi:.6g}" if lo > 0 else f"{hi:.6g}"
        raise ConfigError(
            f"{key} = {value!r} in [{section}]: must be a whole number of frames of frame_every = "
            f"{every!r} (the nearest: {near})"
        )


def _cross_checks(cfg: RunConfig) -> None:
    s = cfg.sample
    if s.d_min > s.d_max:
        raise ConfigError(f"d_min = {s.d_min!r} in [sample]: must be <= d_max = {s.d_max!r}")
    if s.width is not None:
        if s.width <= 2 * s.d_max or s.width * s.aspect_ratio <= 2 * s.d_max:
            raise ConfigError(f"width = {s.width!r} in [sample]: must exceed 2·d_max = {2 * s.d_max:g} m")
        # disks fill the most (a polygon inscribed in d has less area): an upper bound
        area = s.n_grains * math.pi / 4 * (s.d_min**2 + s.d_min * s.d_max + s.d_max**2) / 3
        fill = area / (s.width * s.width * s.aspect_ratio)
        p = cfg.preparation
        limit = 1.0 if p.method == "radius_growth" else MAX_GAS_FRACTION
        if fill > limit:
            raise ConfigError(
                f"n_grains = {s.n_grains} in [sample]: the grains fill up to {fill:.2f} of the "
                f"{s.width:g} m × {s.width * s.aspect_ratio:g} m box (width); a random gas "
                f"({p.method}) needs at most {limit:g}"
            )
    if s.min_vertices > s.max_vertices:
        raise ConfigError(f"min_vertices = {s.min_vertices} in [sample]: must be <= max_vertices = {s.max_vertices}")
    if cfg.engine == "dem" and s.shape != "disk":
        raise ConfigError(
            f"shape = {s.shape!r} in [sample]: engine 'dem' takes only 'disk' (polygons need engine = 'cd')"
        )
    c = cfg.compression
    if c.frame_every > c.axial_strain:
        raise ConfigError(
            f"frame_every = {c.frame_every!r} in [compression]: must be <= axial_strain = {c.axial_strain!r}"
        )
    _whole_frames(c.axial_strain, c.frame_every, "axial_strain", "compression")
    b = cfg.branch
    if b is not None:
        fe = b.frame_every if b.frame_every is not None else c.frame_every
        if fe > b.increment:
            raise ConfigError(
                f"frame_every = {fe!r} in [branch]{'' if b.frame_every is not None else ' (the parent’s)'}: "
                f"must be <= increment = {b.increment!r}"
            )
        _whole_frames(b.increment, fe, "increment", "branch")
        # (the parent's frames and their strains are checked against the stored parent: runs.execute)
    if cfg.time.dt is not None and cfg.engine == "dem":
        from gkin.core.timestep import MAX_SAFETY, critical_time_step

        dtc = critical_time_step(cfg)
        if cfg.time.dt > MAX_SAFETY * dtc:
            raise ConfigError(
                f"dt = {cfg.time.dt!r} in [time]: must be <= {MAX_SAFETY:g} × the critical time step "
                f"{dtc:.4g} s of a dense packing = {MAX_SAFETY * dtc:.4g} s"
            )
    p = cfg.preparation
    if p.method == "radius_growth" and p.initial_fraction >= p.box_fraction:
        raise ConfigError(
            f"initial_fraction = {p.initial_fraction!r} in [preparation]: must be < box_fraction = "
            f"{p.box_fraction!r} (the grains grow from the gas to the box's fraction)"
        )


def from_dict(data: dict) -> RunConfig:
    """Validate a plain dict (the TOML document) into a :class:`RunConfig`."""
    cfg = build(RunConfig, data, "")
    _cross_checks(cfg)
    return cfg


def load(path: str | Path) -> RunConfig:
    """Read and validate a run configuration file."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"config = {str(p)!r}: no such file")
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except UnicodeDecodeError as e:
        raise ConfigError(f"config = {str(p)!r}: not UTF-8 text (byte {e.start})") from None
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
