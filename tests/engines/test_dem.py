"""DEM contact law against closed forms: contact duration, restitution, Coulomb sliding, bonds."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import two_disks


def _collide(beta_n: float = 0.0, v0: float = 0.1):
    r = 1e-3
    sys, g = two_disks(r, normal_damping=beta_n, local_damping=0.0, ks=1e8, mu=0.0)
    gap = 1e-6
    sys.set_state(np.array([[-r - gap / 2, 0.0], [r + gap / 2, 0.0]]), velocity=np.array([[v0, 0.0], [-v0, 0.0]]))
    in_contact = 0
    started = False
    for _ in range(20000):
        d = sys.advance(1)
        if d["n_contacts"] > 0:
            started = True
            in_contact += 1
        elif started:
            break
    st = sys.state()
    sys.release()
    m_eff = g.mass[0] / 2
    return in_contact * sys.dt, st.velocity, m_eff


def test_contact_duration_and_elastic_restitution():
    duration, v, m_eff = _collide()
    expected = math.pi * math.sqrt(m_eff / 1e8)
    assert duration == pytest.approx(expected, rel=0.01)
    e = (v[1, 0] - v[0, 0]) / (2 * 0.1)
    assert e == pytest.approx(1.0, abs=1e-3)
    assert abs(v[0, 1]) < 1e-12 and abs(v[1, 1]) < 1e-12


@pytest.mark.parametrize("beta", [0.05, 0.2])
def test_viscous_restitution(beta):
    duration, v, m_eff = _collide(beta)
    e = (v[1, 0] - v[0, 0]) / (2 * 0.1)
    expected = math.exp(-math.pi * beta / math.sqrt(1 - beta * beta))
    assert e == pytest.approx(expected, rel=0.01)
    omega_d = math.sqrt(1e8 / m_eff) * math.sqrt(1 - beta * beta)
    assert duration == pytest.approx(math.pi / omega_d, rel=0.01)


def test_tangential_spring_then_coulomb_sliding():
    r, kn, ks, mu = 1e-3, 1e8, 1e8, 0.3
    sys, g = two_disks(r, kn=kn, ks=ks, mu=mu, dt=1e-7, local_damping=0.0)
    delta0 = 1e-6
    vx = 1e-3
    sys.set_state(np.array([[0.0, 0.0], [0.0, 2 * r - delta0]]), velocity=np.array([[0.0, 0.0], [vx, 0.0]]))
    sys.set_fixed([True, True])  # both driven: grain 1 slides over grain 0 at vx
    fn = kn * delta0
    u_limit = mu * fn / ks
    steps_elastic = int(0.5 * u_limit / (vx * sys.dt))
    sys.advance(steps_elastic)
    c = sys.contacts()
    u = vx * sys.dt * steps_elastic
    assert c.fn[0] == pytest.approx(fn, rel=1e-4)
    # shear force on grain 0 along t = ẑ × n, n from grain 1 to grain 0: t = +x (dragged along)
    assert c.ft[0] == pytest.approx(ks * u, rel=1e-3)
    assert not c.slipping[0]
    sys.advance(3 * steps_elastic)
    c = sys.contacts()
    assert c.slipping[0]
    # ft was clipped with f_n of the last force evaluation, one step before this geometry
    assert abs(c.ft[0]) == pytest.approx(mu * c.fn[0], rel=1e-6)
    sys.release()


def test_bond_carries_tension_and_is_never_lost():
    r, kn = 1e-3, 1e8
    sys, g = two_disks(r, kn=kn, dt=1e-7, local_damping=0.0)
    sys.set_state(np.array([[0.0, 0.0], [2 * r - 1e-7, 0.0]]), velocity=np.array([[0.0, 0.0], [0.01, 0.0]]))
    sys.set_fixed([True, True])
    assert sys.set_condition("bonded") == 1
    sys.advance(2000)  # grain 1 has moved 2e-6 m away: a gap of ~1.9e-6 m
    c = sys.contacts()
    assert len(c.fn) == 1 and c.bonded[0]
    gap = np.linalg.norm(sys.state().position[1]) - 2 * r
    assert gap > 1e-6
    assert c.fn[0] == pytest.approx(-kn * gap, rel=1e-9)
    # pulled far beyond the neighbour-list skin, the bond is still there
    sys.advance(40000)
    c = sys.contacts()
    assert len(c.fn) == 1 and c.bonded[0] and c.fn[0] < 0
    sys.release()


def test_unbonded_pair_separates():
    r = 1e-3
    sys, g = two_disks(r, dt=1e-7, local_damping=0.0)
    sys.set_state(np.array([[0.0, 0.0], [2 * r - 1e-7, 0.0]]), velocity=np.array([[0.0, 0.0], [0.01, 0.0]]))
    sys.set_fixed([True, True])
    sys.advance(2000)
    assert len(sys.contacts().fn) == 0
    sys.release()


def test_blocked_rotation_keeps_spins_zero():
    r = 1e-3
    sys, g = two_disks(r, dt=1e-7, local_damping=0.0)
    # an oblique impact would spin both grains if rotation were free
    pos = np.array([[0.0, 0.0], [2 * r + 1e-7, 0.5 * r]])
    vel = np.array([[0.0, 0.0], [-0.5, 0.0]])
    sys.set_state(pos, velocity=vel)
    sys.advance(3000)
    free_spin = np.abs(sys.state().spin).max()
    assert free_spin > 1.0
    sys.set_state(pos, velocity=vel)
    sys.set_condition("blocked")
    sys.advance(3000)
    st = sys.state()
    assert np.all(st.spin == 0.0) and np.all(st.rotation == 0.0)
    sys.release()


def test_wall_friction_spring_then_coulomb():
    from gkin.engines.shared.walls import BOTTOM, FIXED

    r, kw, mu_w = 1e-3, 1e8, 0.4
    sys, g = two_disks(r, dt=1e-7, local_damping=0.0)
    sys.set_walls(kn=kw, ks=kw, mu=mu_w)
    delta0, vx = 1e-6, 1e-3
    # grain 0 pressed into the bottom wall by delta0 and dragged along it; grain 1 far away
    sys.set_state(np.array([[0.0, -0.5 + r - delta0], [0.4, 0.4]]), velocity=np.array([[vx, 0.0], [0.0, 0.0]]))
    sys.set_fixed([True, True])
    sys.set_wall(BOTTOM, mode=FIXED, pos=-0.5)
    fn = kw * delta0
    steps = int(0.5 * mu_w * fn / kw / (vx * sys.dt))
    sys.advance(steps)
    wc = sys.wall_contacts()
    assert list(wc.wall) == [BOTTOM]
    assert wc.fn[0] == pytest.approx(fn, rel=1e-9)
    # wall normal n = +y, t = ẑ × n = (−1, 0); slip rate along t is −vx, so ft = +k_s vx t > 0:
    # a force along (−1, 0), against the motion
    assert wc.ft[0] == pytest.approx(kw * vx * sys.dt * steps, rel=1e-6)
    sys.advance(4 * steps)
    wc = sys.wall_contacts()
    assert abs(wc.ft[0]) == pytest.approx(mu_w * fn, rel=1e-9)
    sys.release()
