"""Helpers shared by several test modules (test modules never import each other)."""

from __future__ import annotations

import numpy as np

from gkin.engines.cd import ContactDynamics
from gkin.engines.shared import grains as G
from gkin.engines.shared.walls import BOTTOM, FIXED, LEFT, RIGHT, TOP


# --------------------------------------------------------------------------- store frames
def random_frame(n, m, k, rng) -> dict:
    """A frame in its nested dict form with random values: n grains, m contacts, 3 wall contacts."""
    return {
        "time": 0.1 * k,
        "step": 10 * k,
        "axial_strain": 0.01 * k,
        "strain": rng.normal(size=(2, 2)),
        "stress": rng.normal(size=(2, 2)),
        "stress_love": rng.normal(size=(2, 2)),
        "walls": rng.normal(size=4),
        "wall_velocity": rng.normal(size=4),
        "wall_force": rng.normal(size=4),
        "position": rng.normal(size=(n, 2)),
        "velocity": rng.normal(size=(n, 2)),
        "rotation": rng.normal(size=n),
        "spin": rng.normal(size=n),
        "contacts": {
            "pair": rng.integers(0, n, (m, 2)).astype(np.int32),
            "point": rng.normal(size=(m, 2)),
            "normal": rng.normal(size=(m, 2)),
            "fn": rng.normal(size=m),
            "ft": rng.normal(size=m),
            "sliding": rng.random(m) < 0.5,
            "slipping": rng.random(m) < 0.5,
            "bonded": rng.random(m) < 0.5,
        },
        "wall_contacts": {
            "grain": np.arange(3, dtype=np.int32),
            "wall": np.array([0, 1, 3], np.int8),
            "point": rng.normal(size=(3, 2)),
            "normal": rng.normal(size=(3, 2)),
            "fn": rng.normal(size=3),
            "ft": rng.normal(size=3),
        },
        "solver": {"unbalanced_ratio": 1e-3, "n_contacts": m},
    }


# --------------------------------------------------------------------------- stress from stored contacts
def love_weber_from_store(run, k) -> np.ndarray:
    """σ = (1/(W H t)) Σ_grains Σ_contacts (x_c − x_p) ⊗ f_c from the stored arrays alone: the
    grain contacts (both ends) and the wall contacts (tension positive)."""
    fr, c, wc = run.frame(k), run.contacts(k), run.wall_contacts(k)
    x = fr["position"]
    n, t = c["normal"], np.column_stack([-c["normal"][:, 1], c["normal"][:, 0]])
    f = c["fn"][:, None] * n + c["ft"][:, None] * t  # on pair[:, 0], by pair[:, 1]
    i, j = c["pair"][:, 0], c["pair"][:, 1]
    s = np.einsum("ka,kb->ab", c["point"] - x[i], f) + np.einsum("ka,kb->ab", c["point"] - x[j], -f)
    nw, tw = wc["normal"], np.column_stack([-wc["normal"][:, 1], wc["normal"][:, 0]])
    fw = wc["fn"][:, None] * nw + wc["ft"][:, None] * tw  # on the grain, by the wall
    s += np.einsum("ka,kb->ab", wc["point"] - x[wc["grain"]], fw)
    w = fr["walls"]
    return s / ((w[1] - w[0]) * (w[3] - w[2]) * run.params["sample"]["thickness"])


def check_love_weber_equals_walls(run, rtol=0.01):
    for k in range(run.n_frames):
        walls = run.frame(k)["stress"]
        love = love_weber_from_store(run, k)
        np.testing.assert_allclose(np.diag(love), np.diag(walls), rtol=rtol, err_msg=f"frame {k}")
        np.testing.assert_allclose(love, run.frame(k)["stress_love"], rtol=1e-9, atol=1e-9 * abs(walls).max())


# --------------------------------------------------------------------------- contact-dynamics unit systems
# All unit systems share one compile-time shape (10 grains, up to 8 vertices, the same radius
# bounds and region), so the kernels compile once per test process.
N = 10
R = 1e-3
RHO = 2650.0
GRAV = 9.81
REGION = (-0.05, -0.01, 0.05, 0.05)
ALERT = 2e-5


def square(side=2 * R):
    h = 0.5 * side
    return np.array([[-h, -h], [h, -h], [h, h], [-h, h]])


def rectangle(w, hgt):
    return np.array([[-w / 2, -hgt / 2], [w / 2, -hgt / 2], [w / 2, hgt / 2], [-w / 2, hgt / 2]])


def mixed(shapes) -> G.Grains:
    """Grains from a list of 'disk' (radius R) or vertex arrays, padded to N with disks."""
    shapes = list(shapes) + ["disk"] * (N - len(shapes))
    polys = [s for s in shapes if not isinstance(s, str)]
    pg = G.polygons(polys, RHO) if polys else None
    radius, mass, inertia = np.zeros(N), np.zeros(N), np.zeros(N)
    shape = np.zeros(N, np.int8)
    verts = np.zeros((N, 8, 2))
    nv = np.zeros(N, np.int32)
    d = G.disks([R], RHO)
    k = 0
    for i, s in enumerate(shapes):
        if isinstance(s, str):
            radius[i], mass[i], inertia[i] = d.radius[0], d.mass[0], d.inertia[0]
        else:
            radius[i], mass[i], inertia[i] = pg.radius[k], pg.mass[k], pg.inertia[k]
            shape[i] = G.POLYGON
            nv[i] = pg.n_vertices[k]
            verts[i, : pg.vertices.shape[1]] = pg.vertices[k]
            k += 1
    return G.Grains(radius, mass, inertia, shape, verts, nv)


def system(grains, *, dt=1e-4, mu=0.3, wall_mu=0.3, tol=1e-12, maxit=2000, gravity=(0.0, -GRAV), **kw):
    sys = ContactDynamics.create(grains, region=REGION, skin=2e-4, alert=ALERT, r_bounds=(0.4 * R, 6e-3), vmax=8)
    sys.set_solver(dt=dt, alert=ALERT, tolerance=tol, max_iterations=maxit, check_every=1, **kw)
    sys.set_friction(mu)
    sys.set_walls(mass=1.0, mu=wall_mu)
    for k, p in zip((LEFT, RIGHT, BOTTOM, TOP), (-0.045, 0.045, 0.0, 0.045)):
        sys.set_wall(k, mode=FIXED, pos=p)
    sys.set_gravity(gravity)
    return sys


def parked(n_used: int) -> np.ndarray:
    """Positions resting on the floor, far right, for the grains a test does not use."""
    x = np.zeros((N, 2))
    x[n_used:, 0] = 0.02 + 3 * R * np.arange(N - n_used)
    x[n_used:, 1] = R
    return x


# --------------------------------------------------------------------------- waiting on observable state
def wait_for(predicate, timeout: float, what: str, interval: float = 0.05):
    """Poll ``predicate()`` until it returns something truthy (returned) or ``timeout`` seconds
    pass (AssertionError naming ``what``): tests synchronise on state they can observe, never
    on a fixed sleep. An exception in ``predicate`` counts as not yet (a store being created)."""
    import time

    deadline = time.monotonic() + timeout
    while True:
        try:
            got = predicate()
        except Exception:
            got = None
        if got:
            return got
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")
        time.sleep(interval)


def mid_run(store) -> str | None:
    """The id of a run of ``store`` that is running and has written at least one frame."""
    import gkin

    for r in gkin.open(store, mode="r").runs():
        if r.status == "running" and r.n_frames >= 1:
            return r.id
    return None


def ctrl_c_mid_run(args, store, cwd) -> tuple[int, str]:
    """Start ``gkin ARGS`` writing into ``store``, press Ctrl-C (SIGINT) once one of its runs is
    executing (running, a frame written), and return its exit status and stderr.

    The child gets SIGINT's default disposition, as from a terminal: pytest started as a
    background job of a non-interactive shell (as a CI script may start it) ignores SIGINT, an
    ignored SIGINT is inherited, and Python then installs no KeyboardInterrupt handler."""
    import signal
    import subprocess
    import sys

    proc = subprocess.Popen(
        [sys.executable, "-m", "gkin.cli", *map(str, args)],
        cwd=cwd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    wait_for(lambda: mid_run(store), 180, "a run to be executing")
    assert proc.poll() is None, "the command ended before it could be interrupted"
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    return proc.returncode, err


def free_port() -> int:
    """A TCP port of 127.0.0.1 nobody listens on (now)."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


_WITHOUT = r"""
import importlib.abc, sys
BLOCKED = set(sys.argv[1].split(","))

class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)

sys.meta_path.insert(0, Block())
sys.argv = ["gkin", *sys.argv[2:]]
from gkin.cli import main
main()
"""


def gkin_without(*packages: str) -> list[str]:
    """The command line of ``gkin`` in a Python where ``packages`` cannot be imported (as if not
    installed): append the command's arguments."""
    import sys

    return [sys.executable, "-c", _WITHOUT, ",".join(packages)]
