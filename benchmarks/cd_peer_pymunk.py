"""The Chipmunk2D side of ``benchmarks/cd_peer.py`` (run in the pymunk peer's virtual environment,
``~/.cache/gkin-peers/pymunk-venv``, made by ``../shared/peers/pymunk_cd/run.sh``).

Reads gkin's own Tab. II sample from an ``.npz`` (grain centres, orientations, radii, polygon
vertices in the body frame, the four wall positions, the walls' mass, friction, σ₃, wall speed,
h), builds the same scene in pymunk — segments on wall bodies of infinite moment; bottom
static, top kinematic at the wall speed, lateral walls dynamic of gkin's wall mass pushed by
σ₃·H·t every step; Chipmunk multiplies the shapes' frictions, so each grain gets √μ and each
wall 0; gravity 0, restitution 0; units mm, ms, g inside Chipmunk — and runs ``--steps`` steps of
compression at ``--iterations`` after ``--warmup`` untimed ones. Only ``space.step`` is timed; the
wall forces (from the arbiters' impulses) are read every step of the last ``--window`` steps,
outside the clock, and averaged as gkin averages its wall forces. Prints one JSON line.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

L_, T_, M_ = 1e3, 1e3, 1e3  # m → mm, s → ms, kg → g


def build(z, iterations: int, slop: float, bias: float):
    import pymunk  # (in the peer's environment only: --help works without it)

    dt = float(z["dt"]) * T_
    sp = pymunk.Space(threaded=False)
    sp.gravity = (0.0, 0.0)
    sp.iterations = iterations
    d_mean = 2.0 * float(np.mean(z["radius"])) * L_
    sp.collision_slop = slop * d_mean
    sp.collision_bias = (1.0 - bias) ** (1.0 / dt)  # Chipmunk: the bias coefficient is 1 − collision_bias^dt
    rho_a = float(z["density"]) * float(z["thickness"]) * M_ / L_**2
    f_grain = math.sqrt(float(z["friction"]))
    pos, rot, rad = z["position"] * L_, z["rotation"], z["radius"] * L_
    polygonal = "vertices" in z.files
    grains = []
    for i in range(len(rad)):
        b = pymunk.Body()
        b.position = (float(pos[i, 0]), float(pos[i, 1]))
        b.angle = float(rot[i])
        if polygonal:
            v = z["vertices"][i, : int(z["n_vertices"][i])] * L_
            s = pymunk.Poly(b, [tuple(map(float, q)) for q in v], radius=0.0)
        else:
            s = pymunk.Circle(b, float(rad[i]))
        s.density, s.friction, s.elasticity = rho_a, f_grain, 0.0
        sp.add(b, s)
        grains.append(b)
    mass = sum(b.mass for b in grains)
    Lw, Rw, Bw, Tw = (float(x) * L_ for x in z["walls"])
    W, H = Rw - Lw, Tw - Bw
    rw, ext = 2.0, 0.5 * max(W, H)
    wf = pymunk.ShapeFilter(group=1)
    wall_mass = float(z["wall_mass"]) * mass

    def wall(kind, p, a, b):
        body = pymunk.Body(wall_mass, float("inf")) if kind == pymunk.Body.DYNAMIC else pymunk.Body(body_type=kind)
        body.position = p
        seg = pymunk.Segment(body, a, b, rw)
        seg.friction, seg.elasticity, seg.filter = 0.0, 0.0, wf
        sp.add(body, seg)
        return body

    bottom = wall(pymunk.Body.STATIC, (0.0, Bw), (Lw - ext, -rw), (Rw + ext, -rw))
    top = wall(pymunk.Body.KINEMATIC, (0.0, Tw), (Lw - ext, rw), (Rw + ext, rw))
    left = wall(pymunk.Body.DYNAMIC, (Lw, 0.0), (-rw, Bw - ext), (-rw, Tw + ext))
    right = wall(pymunk.Body.DYNAMIC, (Rw, 0.0), (rw, Bw - ext), (rw, Tw + ext))
    top.velocity = (0.0, -float(z["wall_speed"]) * L_ / T_)
    return sp, dt, (left, right, bottom, top), grains


def wall_forces(walls, dt) -> list[float]:
    """Normal force (N) on each wall (left, right, bottom, top) from the last step's impulses."""
    out = []
    for w, k in zip(walls, (0, 0, 1, 1)):
        f = [0.0]

        def acc(arb, f=f, k=k):  # frictionless walls: the impulse is along the wall's normal
            f[0] += abs(arb.total_impulse[k]) / dt

        w.each_arbiter(acc)
        out.append(f[0])
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sample")
    ap.add_argument("--iterations", type=int, default=100)
    ap.add_argument("--steps", type=int, default=500)
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument("--window", type=int, default=100)
    ap.add_argument("--slop", type=float, default=1e-3, help="collision_slop over the mean diameter")
    ap.add_argument("--bias", type=float, default=0.1, help="fraction of an overlap beyond slop corrected a step")
    a = ap.parse_args()
    z = np.load(a.sample)
    sp, dt, walls, grains = build(z, a.iterations, a.slop, a.bias)
    left, right, bottom, top = walls
    sig_t = float(z["lateral_stress"]) * float(z["thickness"]) * (M_ / T_**2)  # N per mm of wall

    def step():
        F = sig_t * (top.position.y - bottom.position.y)
        left.force, right.force = (F, 0.0), (-F, 0.0)
        sp.step(dt)

    for _ in range(a.warmup):
        step()
    clock, acc, n = 0.0, np.zeros(4), 0
    for k in range(a.steps):
        t = time.perf_counter()
        step()
        clock += time.perf_counter() - t
        if k >= a.steps - a.window:
            acc += wall_forces(walls, dt)
            n += 1
    F = acc / max(n, 1)
    W = right.position.x - left.position.x
    H = top.position.y - bottom.position.y
    depth = []

    def visit(arb):
        depth.extend(-p.distance for p in arb.contact_point_set.points)

    for b in grains:
        b.each_arbiter(visit)
    import pymunk

    d_mean = 2.0 * float(np.mean(z["radius"])) * L_
    print(
        json.dumps(
            {
                "engine": "pymunk",
                "pymunk": pymunk.version,
                "iterations": a.iterations,
                "steps": a.steps,
                "time_s": clock,
                "wall_force": F.tolist(),
                "width": W / L_,
                "height": H / L_,
                "worst_overlap_d": float(max(depth) / d_mean) if depth else 0.0,
            }
        ),
        flush=True,
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
