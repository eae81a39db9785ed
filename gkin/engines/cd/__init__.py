"""Contact dynamics (Moreau–Jean, non-smooth) for rigid disks and convex polygons, as Taichi kernels.

Assumptions and method (Moreau 1994; Jean 1999; the scheme LMGC90 users know)
- Perfectly rigid grains: no contact stiffness, no overlap law. Bodies: the N grains (2
  translations, 1 rotation; mass, centroid and inertia of their own shape, see
  :mod:`gkin.engines.shared.grains`) and the four walls (one translation along their normal each; a
  wall is *fixed*, *driven* at a prescribed velocity, or *pressure-controlled*: a body of mass
  m_w pushed by σ·L·t, the way LMGC90 and PFC users load a rigid sample). Grains with inverse
  mass 0 are fixed and move with their prescribed velocity.
- θ-method, θ = 1/2 by default. In one step of length h:
  1. middle configuration q_m = q⁻ + (1 − θ) h v⁻ (positions and orientations);
  2. free velocities v_free = v⁻ + h M⁻¹ F_ext (gravity, the wall pressures);
  3. detection at q_m: every pair whose gap g is below the *alert distance* becomes a contact
     α with normal n (from j to i), tangent t = ẑ × n and lever arms r = x_c − x (body);
     local velocity u_α = H_αᵀ v, u = (v_i + ω_i ẑ × r_i) − (v_j + ω_j ẑ × r_j) on (n, t);
  4. unknown impulses r_α = (r_n, r_t) over the step such that v⁺ = v_free + M⁻¹ Σ_α H_α r_α and,
     at each contact,
       - Signorini at velocity level on the anticipated gap: the next detection happens at
         q_m + h v⁺, where the gap is g + h u_n⁺ to first order, so
         u_n⁺ ≥ u_min ⊥ r_n ≥ 0 with u_min = −g/h if g > 0 (the contact may close, but not
         beyond contact, by the next detection; at the end of the step the gap is still
         ≥ (1 − θ) g ≥ 0), and u_min = max(e·max(−u_n⁻, 0), −β g/h) if g ≤ 0 (Newton restitution
         e, 0 by default; ``gap_correction`` β removes that fraction of an interpenetration per
         step: 0.1 by default, 1 while preparing). Without it (β = 0) the interpenetration left by
         the solver's tolerance drifts: measured 7e-3 d in 500 steps of a loaded 600-disk sample
         at tolerance 1.666e-4; with β = 0.1 the worst stays below 5e-4 d and 5 % of compression
         takes 2.6× the time of β = 0 and a quarter of that of β = 1 (more sweeps per step).
         This correction is not Moreau–Jean's (which leaves an interpenetration as the solver
         made it): it is a Baumgarte-like stabilisation, a push-out velocity β|g|/h that the
         impulses must supply. Its size: with the Tab. II files' β = 0.1, h = 1e-4 s and an
         interpenetration kept below ``max_interpenetration`` = 2.5e-4 d (5e-7 m for d = 2 mm),
         at most 5e-4 m/s, 5 % of the 0.01 m/s wall speed, at the deepest contacts;
       - exact Coulomb friction: |r_t| ≤ μ r_n; |r_t| < μ r_n ⇒ u_t⁺ = 0; otherwise r_t = −μ r_n
         sign(u_t⁺) (the contact *slides*);
       - a bonded contact is bilateral: u_n⁺ = u_t⁺ = 0, r unbounded;
  5. q⁺ = q_m + θ h v⁺.
- Non-linear Gauss–Seidel: sweep the contacts, solving each local problem exactly with the others
  frozen. With W_αα = H_αᵀ M⁻¹ H_α (2×2; W_nt ≠ 0 for polygons) and u_loc = u − W_αα r_α the
  local velocity without α's own impulse: open if u_loc,n ≥ u_min; else sticking
  r = −W_αα⁻¹ (u_loc − (u_min, 0)) if it lies inside the cone; else sliding, r_t = −σ μ r_n with
  r_n = (u_min − u_loc,n)/(W_nn − σ μ W_nt), σ the sign of the slip. The body velocities are
  updated with each Δr at once, so W_αβ (α ≠ β) is never assembled.
  Convergence ("Quad" norm of LMGC90): every ``check_every`` sweeps, the sweep's relative impulse
  change ‖Δr‖/‖r‖ = sqrt(Σ_α |Δr_α|² / Σ_α |r_α|²) < ``tolerance``; at most ``max_iterations``
  sweeps. The impulses are warm-started from the previous step (per grain pair and point slot).
  Iterations and residual of each step, and the steps that did not converge, are reported.
  Sweep order: forward, backward, alternating (symmetric Gauss–Seidel) or a shuffled (strided)
  permutation; the result does not depend on it beyond the tolerance (tested).
- Forces reported: f = r̄ / h with r̄ the mean impulse over the last ``average_steps`` K steps
  of an advance (a frame's, or a consolidation check's): the wall forces and the contact forces
  are time averages, as a rigid contact's impulses fluctuate from step to step; a contact is
  stored when it is a candidate at the last step and r̄_n > 0 (or bonded): a pair within the
  alert distance that carried an impulse during the window, some of them open by up to the alert
  distance at the stored configuration (the ``state`` analysis counts them apart: Z of the pairs
  whose gap is below 1e-3 d). The unbalanced force
  of a grain is its momentum change over the same K steps over K h. A contact is *slipping*
  when |r_t| = μ r_n at the last step and it slips (|u_t⁺| > 1e-6 alert/h): rigid contacts can
  hold self-equilibrated tangential impulses at the Coulomb limit without slipping (a square
  resting on two corners). *Sliding* (at the Coulomb limit, the one meaning of both engines) is
  decided by the protocol from the stored forces (:func:`gkin.core.mechanics.at_coulomb_limit`); for
  contact dynamics those are window means, so Fig. 8 (``run/sliding``) counts the contacts
  slipping at the frame's last step instead, the per-step test the DEM's stored forces make.
- Rotation conditions: free; blocked (ω ≡ 0: infinite inertia); bonded (bilateral contacts at
  every contact carrying force when the condition starts).

Code: :mod:`~gkin.engines.cd.system` (the step), :mod:`~gkin.engines.cd.bodies`,
:mod:`~gkin.engines.cd.detection`, :mod:`~gkin.engines.cd.nlgs`, :mod:`~gkin.engines.cd.contacts`,
:mod:`~gkin.engines.cd.parameters` (named slots).

Speed (:meth:`ContactDynamics.kernel_for`): one thread, or fewer than ``PARALLEL_MIN_GRAINS``
grains: one serialized kernel runs many steps (detection, NLGS and update), the sweeps
sequential. On a CPU's threads from ``PARALLEL_MIN_GRAINS`` grains, and on a GPU, the parallel
solver of :mod:`~gkin.engines.cd.parallel`: contacts coloured by blocks so that no two of a colour
share a grain, Gauss–Seidel across the colours and parallel within (the ``threads`` and
``colours`` kernels). It is the same method (non-linear Gauss–Seidel, the same local solutions
and convergence criterion) in another sweep order: a frictionless step's velocities agree with
the serial kernel's within the tolerance; a frictional run's response as closely as another sweep
order's (tests/engines/test_cd_parallel.py).
"""

from gkin.engines.cd.parameters import SWEEP_ORDERS  # noqa: F401
from gkin.engines.cd.system import ContactDynamics  # noqa: F401
