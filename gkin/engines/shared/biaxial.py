"""The biaxial test protocol: prepare → compress → frames; and branches.

1. *Prepare* (:mod:`gkin.engines.shared.preparation`): N grains (disks, or polygons for the
   contact-dynamics engine) in a random gas with the configured aspect ratio H/W (default 2: the
   paper gives none; 2:1 is the usual PFC2D biaxial specimen), compacted isotropically (walls at
   one strain rate, or radius growth) with the preparation friction, to σ₀ on every wall and a
   static sample. The contact friction is then restored.
2. *Compress*: bottom wall fixed, top wall moving down at ``velocity``, lateral walls servo-held at
   σ₃ (DEM; pressure-controlled walls with a mass for contact dynamics); a frame every
   ``frame_every`` of axial strain ε_a = (H₀ − H)/H₀ (H₀ at the start of compression) until
   ``axial_strain``. The rotation condition applies from frame 0.
3. *Branch*: from any stored frame, the same compression continues for ``increment`` under
   another rotation condition. Each frame holds the whole state the next step needs (positions,
   cumulative rotations, velocities at t−Δt/2, spins, walls, shear springs keyed by grain pair,
   bonds, wall shear springs), and the neighbour list is rebuilt at every frame boundary, so a
   branch under the *same* condition of the DEM reproduces the parent bitwise on one thread.

Stress and strain tensors are reported in the continuum convention (tension and extension
positive): σ_xx = −(F_left + F_right)/(2 H t), σ_yy = −(F_bottom + F_top)/(2 W t),
ε_xx = (W − W₀)/W₀, ε_yy = (H − H₀)/H₀. Love–Weber stress from the contacts:
σ_ab = (1/(W H t)) Σ_grains Σ_contacts (x_c − x_p)_a f_b.
"""

from __future__ import annotations

import math
import time as _time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from gkin.core.frame import Contacts, Frame, WallContacts
from gkin.core.mechanics import love_weber_stress
from gkin.engines import engine_class
from gkin.engines.shared import grains as grains_mod
from gkin.engines.shared import preparation, walls
from gkin.engines.shared.engine import Engine
from gkin.engines.shared.preparation import ConsolidationError  # noqa: F401  (raised by prepare)
from gkin.engines.shared.walls import BOTTOM, FIXED, LEFT, RIGHT, SERVO, TOP, VELOCITY


class FrameSink(Protocol):
    def begin(self, grains: dict, reference: dict) -> None: ...
    def write_frame(self, frame: Frame) -> None: ...


Progress = Callable[[str, dict], None]


def _noop(phase: str, info: dict) -> None:
    pass


@dataclass
class Reference:
    """Dimensions at the start of compression: the strain reference, and the step there."""

    width: float
    height: float
    step: int
    region: tuple  # (x0, y0, x1, y1) covered by the cell grid: a branch uses the same grid

    def as_dict(self) -> dict:
        return {"width": self.width, "height": self.height, "step": self.step, "region": list(self.region)}


class BiaxialTest:
    """One biaxial test (or branch) of the DEM or the contact-dynamics engine, writing frames to a sink."""

    def __init__(self, cfg, *, progress: Progress = _noop):
        self.cfg = cfg
        self.progress = progress
        self.engine = engine_class(cfg.engine)
        self.dt = self.engine.time_step(cfg)
        self.sys: Engine | None = None
        self.reference: Reference | None = None
        self.grains: grains_mod.Grains | None = None
        self.prepared: dict | None = None  # what the preparation reports (phases, steps, friction)

    # ------------------------------------------------------------------ set-up
    def _build(self, grains: grains_mod.Grains, region) -> Engine:
        return self.engine.from_config(self.cfg, grains, region)

    def generate(self) -> None:
        """The random gas, in a system whose walls enclose its box."""
        rng = np.random.default_rng(self.cfg.seed)
        g = preparation.gas(self.cfg, rng)
        self.grains = g.grains
        W, H = g.box
        # the cell grid covers the gas and the sample's lateral expansion; its extent is rounded
        # to 10 d_max so that runs of one configuration (other seeds) share compiled kernels
        q = 10 * self.cfg.sample.d_max
        Wq, Hq = q * math.ceil(W / q), q * math.ceil(H / q)
        self.region = (-0.5 * Wq, -0.1 * Hq, 1.5 * Wq, 1.1 * Hq)
        self.sys = self._build(self.grains, self.region)
        self.sys.set_state(g.position)
        self.sys.set_growth(g.scale)
        for k, p in zip((LEFT, RIGHT, BOTTOM, TOP), (0.0, W, 0.0, H)):
            self.sys.set_wall(k, mode=FIXED, pos=p)

    def consolidate(self) -> dict:
        """Compact the gas to σ₀ and equilibrium (:func:`gkin.engines.shared.preparation.compact`)."""
        return preparation.compact(self.sys, self.cfg, self.wall_stresses, self.grains, self.progress)

    def wall_stresses(self) -> np.ndarray:
        """Normal stress on each wall (left, right, bottom, top), Pa, compressive positive."""
        w = self.sys.wall_state()
        return w.force / (walls.lengths(w.position) * self.cfg.sample.thickness)

    # ------------------------------------------------------------------ compression
    def _compression_walls(self) -> None:
        sys = self.sys
        c = self.cfg.compression
        sys.set_friction(self.cfg.contact.friction)
        sys.begin_compression(self.cfg)
        sys.set_wall(BOTTOM, mode=FIXED)
        sys.set_wall(TOP, mode=VELOCITY, speed=c.velocity)
        for k in (LEFT, RIGHT):
            sys.set_wall(k, mode=SERVO, target=self.cfg.lateral_stress)

    def frame(self, solver: dict | None = None) -> Frame:
        sys = self.sys
        st = sys.state()
        w = sys.wall_state()
        p = w.position
        Wd, Hd = p[RIGHT] - p[LEFT], p[TOP] - p[BOTTOM]
        ref = self.reference
        t = self.cfg.sample.thickness
        strain = np.diag([(Wd - ref.width) / ref.width, (Hd - ref.height) / ref.height])
        F = w.force
        stress = np.diag([-(F[LEFT] + F[RIGHT]) / (2 * Hd * t), -(F[BOTTOM] + F[TOP]) / (2 * Wd * t)])
        contacts = sys.contacts()
        wall_contacts = sys.wall_contacts()
        return Frame(
            time=sys.step_count * self.dt,
            step=sys.step_count,
            axial_strain=-strain[1, 1],
            strain=strain,
            stress=stress,
            stress_love=love_weber_stress(contacts, wall_contacts, st.position, Wd * Hd * t),
            walls=p,
            wall_velocity=np.array(walls.SIGN) * w.inward_speed,
            wall_force=F,
            position=st.position,
            velocity=st.velocity,
            rotation=st.rotation,
            spin=st.spin,
            contacts=contacts,
            wall_contacts=wall_contacts,
            solver=solver or {},
        )

    def run_frames(self, sink: FrameSink, n_frames: int, steps_per_frame: int, first_diag: dict) -> None:
        """Write frame 0 (current state), then n_frames more, steps_per_frame apart; the time spent
        taking and writing frames is kept apart in ``self.frames_s`` (the profile's "frames")."""
        sys = self.sys
        self.frames_s = 0.0
        self._write_frame(sink, first_diag)
        sys.force_rebuild()
        target = self.cfg.compression.axial_strain if self.cfg.branch is None else None
        t0 = _time.perf_counter()
        done = 0
        total = n_frames * steps_per_frame
        for k in range(1, n_frames + 1):
            left = steps_per_frame
            while left > 0:
                m = min(sys.CHUNK_STEPS, left)
                if 0 < left - m < sys.average_steps:  # the frame's last advance holds its averaging window
                    m = left - sys.average_steps
                diag = sys.advance(m, diagnostics=(m == left))
                left -= m
                done += m
                el = max(_time.perf_counter() - t0, 1e-9)
                self.progress(
                    "compress",
                    {
                        "frame": k,
                        "frames": n_frames,
                        "steps": done,
                        "total_steps": total,
                        "axial_strain": self._axial_strain(),
                        "target": target,
                        "steps_per_s": done / el,
                        "eta_s": (total - done) / (done / el),
                    },
                )
            self._write_frame(sink, diag)
            sys.force_rebuild()

    def _write_frame(self, sink: FrameSink, diag: dict) -> None:
        t = _time.perf_counter()
        sink.write_frame(self.frame(diag))
        self.frames_s += _time.perf_counter() - t

    def _axial_strain(self) -> float:
        p = self.sys.wall_positions()
        return (self.reference.height - (p[TOP] - p[BOTTOM])) / self.reference.height

    def steps_per_frame(self, frame_every: float) -> int:
        """Steps of one frame interval of ``frame_every`` axial strain at the configured speed."""
        return max(1, int(round(frame_every * self.reference.height / (self.cfg.compression.velocity * self.dt))))

    def prepare(self) -> dict:
        """Generate and consolidate; the sample is then ready for compression (walls set, the
        strain reference taken, the rotation condition on): what frame 0 records."""
        timings = {}
        t = _time.perf_counter()
        self.generate()
        timings["generate_s"] = _time.perf_counter() - t
        t = _time.perf_counter()
        self.prepared = self.consolidate()
        timings["consolidate_s"] = _time.perf_counter() - t
        for phase, sec in self.prepared.get("phase_s", {}).items():  # compaction, then equilibrium at rest
            timings[f"{phase}_s"] = sec
        w = self.sys.wall_state().position
        self.reference = Reference(
            width=float(w[RIGHT] - w[LEFT]),
            height=float(w[TOP] - w[BOTTOM]),
            step=self.sys.step_count,
            region=self.region,
        )
        self._compression_walls()
        self.sys.set_condition(self.cfg.compression.condition)
        return timings

    def run(self, sink: FrameSink) -> dict:
        """Prepare and compress, writing frames to ``sink``."""
        timings = self.prepare()
        cons = self.prepared
        sink.begin(self.grain_arrays(), self.reference.as_dict())
        c = self.cfg.compression
        n_frames = int(round(c.axial_strain / c.frame_every))
        spf = self.steps_per_frame(c.frame_every)
        t = _time.perf_counter()
        self.run_frames(sink, n_frames, spf, {"unbalanced_ratio": cons["unbalanced_ratio"]})
        timings["compress_s"] = _time.perf_counter() - t
        timings["frames_s"] = self.frames_s  # (part of compress_s)
        timings["steps"] = int(self.sys.step_count)
        timings["consolidation_steps"] = int(cons["steps"])
        return timings

    def loading(self) -> dict:
        """The loading's regime, stored with the run: axial strain rate ε̇ = v / H₀ (1/s) and
        inertial number I = ε̇ d √(ρ/σ₃), d the mean diameter (d_min + d_max)/2 (the per-frame
        value, from the walls' velocities and mean stress, is in the ``state`` analysis)."""
        s = self.cfg.sample
        rate = self.cfg.compression.velocity / self.reference.height
        d = 0.5 * (s.d_min + s.d_max)
        return {"axial_strain_rate": rate, "inertial_number": rate * d * math.sqrt(s.density / self.cfg.lateral_stress)}

    def grain_arrays(self) -> dict:
        return self.grains.arrays()

    # ------------------------------------------------------------------ branches
    def restore(self, grains: dict, reference: dict, state: dict, *, keep_bonds: bool = True) -> None:
        """Rebuild the system from a stored frame: grains, walls, positions, velocities at
        t−Δt/2, spins, rotations, shear springs and bonds keyed by grain pair, wall springs; the
        walls are then set for compression."""
        self.grains = grains_mod.Grains.from_arrays(grains)
        self.reference = Reference(
            width=reference["width"],
            height=reference["height"],
            step=reference["step"],
            region=tuple(reference["region"]),
        )
        self.sys = self._build(self.grains, self.reference.region)
        sys = self.sys
        sys.set_state(state["position"], state["velocity"], state["spin"], state["rotation"])
        for k in range(4):
            sys.set_wall(k, mode=FIXED, pos=float(state["walls"][k]))
        sys.step_count = int(state["step"])
        c, wc = state["contacts"], state["wall_contacts"]
        c = c if isinstance(c, Contacts) else Contacts(**c)
        wc = wc if isinstance(wc, WallContacts) else WallContacts(**wc)
        sys.restore_contacts(c, wc, c.bonded if keep_bonds else np.zeros(len(c), bool))
        self._compression_walls()
        inward = np.array(walls.SIGN) * np.asarray(state["wall_velocity"], dtype=np.float64)
        sys.restore_walls(inward, state["wall_force"])

    def branch(self, sink: FrameSink, grains: dict, reference: dict, state: dict) -> dict:
        """Continue from a stored frame ``state`` under ``cfg.branch.condition``.

        Same condition as the parent: a continuation (bonds kept as stored). Another condition
        starts afresh: bonds are made at the contacts present now (bonded) or none."""
        b = self.cfg.branch
        t = _time.perf_counter()
        same = b.condition == self.cfg.compression.condition
        self.restore(grains, reference, state, keep_bonds=same)
        if same:
            self.sys.set_condition("blocked" if b.condition == "blocked" else "free")
        else:
            self.sys.set_condition(b.condition)
        sink.begin(self.grain_arrays(), self.reference.as_dict())
        fe = b.frame_every if b.frame_every is not None else self.cfg.compression.frame_every
        n_frames = max(1, int(round(b.increment / fe)))
        self.run_frames(sink, n_frames, self.steps_per_frame(fe), {"unbalanced_ratio": float("nan")})
        return {"compress_s": _time.perf_counter() - t, "frames_s": self.frames_s, "steps": int(self.sys.step_count)}

    def release(self) -> None:
        if self.sys is not None:
            self.sys.release()
            self.sys = None
