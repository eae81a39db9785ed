"""The soft-contact DEM's contact law (PFC2D's linear model) and its damping, as Taichi functions
of the contact's kinematics alone: what a schedule does with the force is
:mod:`gkin.engines.dem.schedules`', the rest of the step :mod:`gkin.engines.dem.system`'s.

- Contact (i, j), normal n from j to i, t = ẑ × n, overlap δ = R_i + R_j − |x_i − x_j|:
  F_n = k_n δ − c_n u̇_n (viscous part optional), repulsive along n on i; a bond carries tension.
- Slip rate of i on j at the contact u̇_s = (v_i − v_j)·t − (R_i ω_i + R_j ω_j); incremental shear
  spring F_s ← F_s − k_s u̇_s Δt, then |F_s| ≤ μ max(F_n, 0) unless bonded (at the limit the
  contact is *sliding*); the viscous shear part −c_s u̇_s only while not sliding.
- c = 2β sqrt(m* k), m* = m_i m_j/(m_i + m_j): a head-on collision's restitution is then
  e = exp(−πβ/√(1−β²)) (tests/engines/test_dem.py checks it and the contact duration).
- Local non-viscous damping (PFC): F ← F − α |F| sign(v), per component and for the moment.
"""

import taichi as ti


@ti.func
def linear_contact(overlap, un_dot, us_dot, spring, bonded, meff, kn, ks, mu, bn, bs, dt):
    """One contact's forces: (F_n, the shear spring after this step, the shear force F_s applied,
    1 if sliding). ``overlap`` δ, ``un_dot`` (v_i − v_j)·n, ``us_dot`` u̇_s, ``spring`` the shear
    spring before, ``bonded`` nonzero for a bond, ``meff`` m*, ``kn``, ``ks``, ``mu``, the damping
    ratios ``bn``, ``bs`` and the time step ``dt`` (module docstring)."""
    fn = kn * overlap
    if bn > 0.0:
        fn -= 2.0 * bn * ti.sqrt(meff * kn) * un_dot
    fs = spring - ks * us_dot * dt
    sliding = 0
    if not bonded:
        limit = mu * ti.max(fn, 0.0)
        if ti.abs(fs) >= limit:
            fs = ti.math.sign(fs) * limit
            sliding = 1
    stored = fs
    if bs > 0.0 and sliding == 0:
        fs -= 2.0 * bs * ti.sqrt(meff * ks) * us_dot
    return fn, stored, fs, sliding


@ti.func
def local_damping(force, velocity, alpha):
    """PFC's local damping F − α |F| sign(v), per component, by selects (the bits of the product
    with sign(v) ∈ {−1, 0, 1}, in fewer instructions than the sign's comparisons and conversions)."""
    a = alpha * ti.abs(force)
    return force - ti.select(velocity > 0.0, a, ti.select(velocity < 0.0, -a, 0.0 * a))
