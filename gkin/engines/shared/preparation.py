"""Preparation of a sample, the same for both engines: a random gas compacted isotropically to σ₀.

1. *Gas* (:func:`gas`): N grains (diameters uniform on [d_min, d_max]; disks, or polygons with
   their random orientation) placed at random without overlap (:func:`grains.random_gas`), no
   lattice, numbered along the box's longer side. The box has the configured aspect ratio H/W
   and is sized from the grains' true areas:
   - ``method = "walls"``: full-size grains at solid fraction φ₀ = ``initial_fraction`` (or in
     the box of the configured ``width``);
   - ``method = "radius_growth"`` (PFC's radius expansion): the box is the one the full-size
     grains fill at ``box_fraction``, and they start at the scale s₀ = sqrt(φ₀ / box_fraction),
     so every shape and both methods start from the same φ₀.
2. *Compaction* (:func:`compact`), with the grain–grain friction ``preparation.friction``
   (0: dense; the contact friction or more: loose), the four walls in the ISOTROPIC mode at σ₀:
   one strain rate for the whole box, each wall at ½ ε̇ × the length it shortens, so the box keeps
   its aspect ratio (DEM: PFC's servo on the mean wall stress; contact dynamics: the walls are
   driven at ε̇ = ε̇_max (σ₀ − p̄)/σ₀, rigid grains leaving no stiffness to servo on).
   ``radius_growth``: first the grains grow at Ṙ/R = ε̇_max to full size in the fixed box, the
   walls only giving way if the mean stress exceeds σ₀; then the same isotropic compaction.
   Contact dynamics prepares with the gap-correcting Signorini condition (an interpenetration is
   removed in one step, ``docs/conventions.md``) and a looser solver (``cd.compaction_tolerance``).
3. *Equilibrium*: once the isotropic compaction is done — DEM: the mean wall stress within
   ``consolidation.tolerance`` of σ₀ and the sample static (a fast compaction passes through σ₀
   long before the packing is dense); contact dynamics: the mean wall stress, a mean over the
   check's averaging window, within ``tolerance`` too —, the contact friction is restored (the PFC2D user's sequence: compact with a low friction,
   then set the friction of the test and cycle to equilibrium) and each wall is servo-controlled
   (DEM) or pressure-controlled (contact dynamics) to σ₀ on its own, with the run's own solver
   tolerance; the frictional packing barely changes shape in this phase. The sample is consolidated when, at a check (every
   ``check_every`` steps), every wall stress is within ``tolerance`` of σ₀ **and** the mean
   unbalanced force over the mean contact force is below ``equilibrium_ratio`` (PFC's "ratio").
4. *Rest*: a static sample can still drift as a whole with its pressure-controlled walls, or
   keep rattlers spinning: neither makes an unbalanced force. The preparation ends only when,
   besides step 3, the grains' mass-mean velocity is at most ``consolidation.rest_velocity``
   (1 %) and their rms spin × radius at most ``rest_spin`` (5 %) of the loading's wall speed
   ``compression.velocity`` (or ``rest_speed``: a study of loading rates gives its slowest, so
   every rate starts from the same sample; :func:`gkin.core.mechanics.rest_measures`). If not, every velocity (grains
   and walls) is set to zero and step 3 goes on until both hold (at most ``MAX_REST_RESETS``
   times); contact dynamics re-equilibrates with the tighter ``cd.rest_tolerance`` (at the
   test's own tolerance the solver's residual impulses keep every grain moving), and the test
   then goes on at its own. Frame 0 stores the velocities, and the ``state`` analysis reports both measures.

"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from gkin.core.mechanics import rest_measures
from gkin.engines.shared import grains as grains_mod
from gkin.engines.shared.walls import ISOTROPIC, SERVO
from gkin.errors import SurroundingsError


class ConsolidationError(SurroundingsError):
    pass


@dataclass
class Gas:
    grains: grains_mod.Grains  # full-size grains
    position: np.ndarray  # (N, 2) centroids
    box: tuple[float, float]  # (W, H) of the gas's box, origin at (0, 0)
    scale: float  # the grains' initial size / full size


def make_grains(cfg, rng: np.random.Generator) -> grains_mod.Grains:
    s = cfg.sample
    d = grains_mod.uniform_diameters(s.n_grains, s.d_min, s.d_max, rng)
    return grains_mod.make_grains(
        s.shape,
        d,
        s.density,
        s.thickness,
        rng,
        elongation=s.elongation,
        n_min=s.min_vertices,
        n_max=s.max_vertices,
        jitter=s.vertex_jitter,
    )


def gas(cfg, rng: np.random.Generator) -> Gas:
    """The random initial gas of the configuration (module docstring, step 1)."""
    s, p = cfg.sample, cfg.preparation
    g = make_grains(cfg, rng)
    total = float(grains_mod.areas(g).sum())
    if p.method == "radius_growth":
        box = grains_mod.gas_box(total, p.box_fraction, s.aspect_ratio, s.width)
        fill = total / (box[0] * box[1])  # box_fraction, or what a given width makes it
        scale = math.sqrt(min(p.initial_fraction / fill, 1.0))
    else:
        box = grains_mod.gas_box(total, p.initial_fraction, s.aspect_ratio, s.width)
        scale = 1.0
    try:
        pos = grains_mod.random_gas(g, box, rng, scale=scale, clearance=1e-3 * s.d_min)
    except grains_mod.GasError as e:
        from gkin.core.config import ConfigError

        raise ConfigError(f"initial_fraction = {p.initial_fraction!r} in [preparation]: {e}") from None
    # grain ids along the box's longer side: neighbours get nearby ids, so a thread's band of the
    # sample is a contiguous range of the engines' arrays (gkin.engines.cd.parallel; the gas
    # itself, a set of placed grains, is the same whatever their labels)
    order = np.argsort(pos[:, 1] if box[1] >= box[0] else pos[:, 0], kind="stable")
    return Gas(grains=g.take(order), position=pos[order], box=box, scale=scale)


MAX_REST_RESETS = 20


def rest(sys, grains, cfg) -> tuple[float, float]:
    """(mean velocity, rms spin·R) of the grains in ``sys`` as fractions of the loading's wall
    speed ``compression.velocity``, or of ``consolidation.rest_speed`` when it is set
    (:func:`gkin.core.mechanics.rest_measures`)."""
    st = sys.state()
    drift, spin = rest_measures(st.velocity, st.spin, grains.mass, grains.radius)
    v = cfg.consolidation.rest_speed or cfg.compression.velocity
    return drift / v, spin / v


def compact(sys, cfg, wall_stresses, grains, progress=lambda phase, info: None) -> dict:
    """Compact the gas in ``sys`` to σ₀ and equilibrium, at rest (module docstring, steps 2–4);
    returns what the protocol records: steps, stress error, unbalanced ratio, wall stresses,
    phases, the rest measures and the resets of the velocities it took."""
    c, p = cfg.consolidation, cfg.preparation
    resets = 0
    mu = cfg.contact.friction if p.friction is None else p.friction
    sys.set_friction(mu)
    growing = p.method == "radius_growth"
    sys.set_compaction(p.strain_rate, outward_only=growing)
    if growing:
        sys.set_growth(sys.scale, p.strain_rate)  # from the gas's scale (set by the protocol)
    for k in range(4):
        sys.set_wall(k, mode=ISOTROPIC, target=c.stress)
    sys.begin_compaction(cfg)
    phase = "grow" if growing else "isotropic"
    phase_steps, phase_s = {}, {}
    steps = 0
    t0 = time.perf_counter()
    t_phase = t0

    def lap(name):  # the seconds of the phase that ends now (the profile's compaction, equilibrium)
        nonlocal t_phase
        now = time.perf_counter()
        phase_s[name], t_phase = now - t_phase, now

    while True:
        diag = sys.advance(c.check_every)
        steps += c.check_every
        sig = wall_stresses()
        err = float(np.max(np.abs(sig / c.stress - 1.0)))
        mean_err = abs(float(np.mean(sig)) / c.stress - 1.0)
        info = {
            "steps": steps,
            "phase": phase,
            "stress_error": err,
            "unbalanced_ratio": diag["unbalanced_ratio"],
            "steps_per_s": steps / max(time.perf_counter() - t0, 1e-9),
        }
        progress("consolidate", info)
        if phase == "grow" and sys.scale >= 1.0:
            lap(phase)
            phase_steps[phase], phase = steps, "isotropic"
            sys.set_compaction(p.strain_rate, outward_only=False)
        elif phase == "isotropic" and sys.isotropic_reached(mean_err, diag["unbalanced_ratio"], cfg):
            lap(phase)
            phase_steps[phase], phase = steps, "equilibrium"
            sys.set_friction(cfg.contact.friction)
            for k in range(4):
                sys.set_wall(k, mode=SERVO, target=c.stress)
            sys.end_compaction(cfg)
        elif phase == "equilibrium" and err <= c.tolerance and diag["unbalanced_ratio"] <= c.equilibrium_ratio:
            drift, spin = rest(sys, grains, cfg)
            info.update(rest_velocity=drift, rest_spin=spin, rest_resets=resets)
            if drift > c.rest_velocity or spin > c.rest_spin:
                # static but not at rest: a uniform drift (no unbalanced force) or free spins.
                # Every velocity is zeroed and the sample re-equilibrates under the same walls
                if resets >= MAX_REST_RESETS:
                    raise ConsolidationError(
                        f"rest_velocity = {c.rest_velocity:g}, rest_spin = {c.rest_spin:g} in [consolidation]: "
                        f"the sample is static but not at rest after {resets} resets of its velocities "
                        f"(mean velocity {drift:.3g}, rms spin·R {spin:.3g} of the loading speed)"
                    )
                sys.begin_rest(cfg)
                sys.zero_velocities()
                resets += 1
                continue
            lap(phase)
            phase_steps[phase] = steps
            info.update(wall_stress=sig.tolist(), phase_steps=phase_steps, phase_s=phase_s, friction=mu)
            return info
        if steps >= c.max_steps:
            raise ConsolidationError(
                f"max_steps = {c.max_steps} in [consolidation]: not consolidated ({phase} phase, stress "
                f"error {err:.3g}, unbalanced ratio {diag['unbalanced_ratio']:.3g}); raise max_steps or "
                "loosen tolerance / equilibrium_ratio"
            )
