"""Contact dynamics (Moreau–Jean): closed-form statics and dynamics of rigid grains.

All unit systems here share one compile-time shape (10 grains, up to 8 vertices, the same radius
bounds and region), so the kernels compile once per test process.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers import GRAV, N, R, mixed, parked, rectangle, square, system


@pytest.fixture()
def release():
    made = []
    yield made.append
    for s in made:
        s.release()


def test_disk_and_square_at_rest_on_floor(release):
    g = mixed(["disk", square()])
    x = parked(2)
    x[0] = (-0.02, R)
    x[1] = (0.0, R)
    sys = system(g)
    release(sys)
    sys.set_state(x)
    sys.advance(10_000)
    wc = sys.wall_contacts()
    for i in (0, 1):
        on = wc.grain == i
        assert wc.fn[on].sum() == pytest.approx(g.mass[i] * GRAV, rel=1e-6)
    assert np.count_nonzero(wc.grain == 1) == 2  # the square: two corners
    st = sys.state()
    assert np.abs(st.position[:2] - x[:2]).max() < 1e-12  # no drift, no growing penetration
    assert np.abs(st.rotation[:2]).max() < 1e-12


def test_column_of_ten_disks_carries_the_weight_above():
    g = mixed([])
    x = np.column_stack([np.zeros(N), R + 2 * R * np.arange(N)])
    sys = system(g, maxit=20000)
    try:
        sys.set_state(x)
        sys.advance(200)
        c = sys.contacts()
        m = g.mass[0]
        lower = c.pair.min(axis=1)
        assert len(c.pair) == N - 1
        np.testing.assert_allclose(c.fn[np.argsort(lower)], m * GRAV * np.arange(N - 1, 0, -1), rtol=1e-6)
        wc = sys.wall_contacts()
        assert wc.fn.sum() == pytest.approx(N * m * GRAV, rel=1e-6)
        assert sys.diagnostics()["residual"] < 1e-10
    finally:
        sys.release()


@pytest.mark.parametrize("on", ["wall", "grain"])
@pytest.mark.parametrize("angle", [20.0, 35.0])
def test_block_on_incline(on, angle, release):
    """A square on a plane inclined by θ (gravity turned by θ): sticks for tan θ < μ, else slides
    with a = g (sin θ − μ cos θ)."""
    mu = 0.5
    th = math.radians(angle)
    grav = (GRAV * math.sin(th), -GRAV * math.cos(th))
    if on == "wall":
        g = mixed([square()])
        x = parked(1)
        x[0] = (-0.03, R)
        sys = system(g, mu=0.0, wall_mu=mu, gravity=grav)
        fixed = np.arange(N) >= 1
    else:
        slab = rectangle(0.01, 2 * R)
        g = mixed([slab, square()])
        x = parked(2)
        x[0] = (-0.025, 0.004 + R)
        x[1] = (-0.028, 0.004 + 3 * R)
        sys = system(g, mu=mu, wall_mu=0.0, gravity=grav)
        fixed = np.arange(N) != 1
    release(sys)
    sys.set_fixed(fixed)
    sys.set_state(x)
    i = 0 if on == "wall" else 1
    sys.advance(10)
    v0 = sys.state().velocity[i].copy()
    steps = 200
    sys.advance(steps)
    st = sys.state()
    a = (st.velocity[i] - v0) / (steps * sys.dt)
    if math.tan(th) < mu:
        assert np.abs(st.velocity[i]).max() < 1e-12
        assert abs(st.position[i, 0] - x[i, 0]) < 1e-12
    else:
        expected = GRAV * (math.sin(th) - mu * math.cos(th))
        assert a[0] == pytest.approx(expected, rel=0.01)
        assert abs(a[1]) < 1e-6 * expected
        assert abs(st.spin[i]) < 1e-9


def test_polygon_lands_flat_without_rebound_or_spin(release):
    g = mixed([rectangle(3 * R, 1.5 * R)])
    x = parked(1)
    x[0] = (0.0, 0.75 * R + 5e-4)  # 0.5 mm above the floor, flat
    sys = system(g, dt=1e-5, tol=1e-12)
    release(sys)
    sys.set_state(x)
    vz, y = [], []
    for _ in range(150):
        sys.advance(10)
        vz.append(sys.state().velocity[0, 1])
        y.append(sys.state().position[0, 1])
    wc = sys.wall_contacts()
    mine = wc.grain == 0
    assert np.count_nonzero(mine) == 2
    assert wc.fn[mine].sum() == pytest.approx(g.mass[0] * GRAV, rel=1e-6)
    np.testing.assert_allclose(wc.fn[mine][0], wc.fn[mine][1], rtol=1e-6)
    st = sys.state()
    assert abs(st.spin[0]) < 1e-10 and abs(st.rotation[0]) < 1e-10
    assert min(vz) < -0.05  # it did fall
    assert abs(vz[-1]) < 1e-12  # restitution 0: no normal relative velocity after impact
    # the θ-scheme's interpenetration at impact, (1 − θ) h |v|, and never more after it
    assert 0.75 * R - y[-1] <= 0.5 * sys.dt * abs(min(vz)) * 1.01
    assert np.ptp(y[-20:]) < 1e-15


def test_disk_bounces_with_newton_restitution(release):
    g = mixed([])
    x = parked(1)
    x[0] = (0.0, R + 1e-3)
    sys = system(g, dt=1e-6, restitution=0.5, gravity=(0.0, -GRAV))
    release(sys)
    sys.set_state(x)
    prev = 0.0
    for _ in range(40000):
        sys.advance(1, diagnostics=False)
        v = float(sys.v[0][1])
        if v > 0 > prev:
            break
        prev = v
    assert v == pytest.approx(-0.5 * prev, rel=1e-3)
