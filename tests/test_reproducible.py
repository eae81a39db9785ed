"""Behaviour is unchanged by refactoring: two small runs (a DEM run and a contact-dynamics run of
polygons) have the content digest (:func:`gkin.store.integrity.content_digest`: decoded arrays and
parameters) recorded with the code before the engines, the store and the plugins were reorganised
(commit 27b71a5, issue 13).

The DEM digest was re-recorded once since, on purpose (issue 15, speed): its grains are now
re-ordered along the cells at every list rebuild (so forces sum in another order) and the local
damping is computed branch-free (one rounding more than the fused multiply-add of the branches).
The evidence that only the summation order changed: every closed-form DEM test (contact duration,
restitution, Coulomb sliding, bonds, static equilibrium) and the bitwise restart pass unchanged,
and the Tab. I test's frame-0 state and curves agree to their scatter (closing note of issue 15).
The contact-dynamics digest too: the solver's sweeps between two full ones visit only the contacts
carrying an impulse (the same convergence criterion, over every candidate, on the full sweeps)
and multiply by a stored 1/det; every contact-dynamics test (Signorini, Coulomb, restitution,
static equilibrium, the cross-engine friction angle) passes unchanged.
Both were re-recorded a second time (issue 15, the parallel contact-dynamics solver): the gas's
grains are numbered along the box's longer side (the same placed grains, other labels), so both
engines visit them in another order. The refactoring of that change (the detection's warm start
and the update split into per-contact and per-body parts) was checked first to give both old
digests with the old numbering. The DEM digest once more after that: a stored contact point is
now computed symmetrically in the pair's two grains ((x_i + x_j)/2 + (R_j − R_i)/2 n, the same
point as x_i − (R_i − δ/2) n), so that it does not depend on which grain the list holds first.
Both once more (issue 15): Taichi now compiles with IEEE arithmetic (``fast_math`` off,
:mod:`gkin.engines.shared.backend`), so LLVM no longer reassociates sums and products; the same
formulas, rounded as written. The DEM change committed with it (the local damping by selects,
the walls' mass division only where a damped contact needs it) was checked to give this new
DEM digest with the code before it, under IEEE arithmetic: it changed no bit.

Both once more (issue 30, samples that start at rest): a static sample that still drifts or
spins has its velocities zeroed and re-equilibrates (contact dynamics at the tighter
``cd.rest_tolerance``), and contact dynamics' isotropic compaction now ends at its stated
tolerance (it was 10 ×): the DEM case took two resets, the polygons one. The code before this
change gave the old digests on this machine (2026-12-21, the avx2/fma one below, where they had
been recorded on an avx512 one), so the new digests differ by the preparation alone; the
closed-form tests of both engines pass unchanged.

Floating-point results may still depend on the machine code Taichi's LLVM emits for this CPU
(the libm it calls, vector width), so the digests are asserted on the CPU features and library
versions they were recorded with, and the test says so and skips elsewhere.
"""

from __future__ import annotations

import platform
from importlib.metadata import version

import pytest
import zarr

from gkin.core import config
from gkin.store.integrity import content_digest
from gkin.study import execute

CASES = {
    "dem": (
        {
            "seed": 5,
            "sample": {"n_grains": 150},
            "consolidation": {"equilibrium_ratio": 5e-3},
            "compression": {"velocity": 0.05, "axial_strain": 0.01, "frame_every": 0.005},
        },
        "b73cce634e7dcafa7cceb065ecd562c6870ed4252d68a52c90928f09637a4285",
    ),
    "cd-polygons": (
        {
            "engine": "cd",
            "seed": 4,
            "sample": {"n_grains": 120, "shape": "polygon"},
            "cd": {"dt": 5e-5},
            "consolidation": {"check_every": 500},
            "compression": {"velocity": 0.05, "axial_strain": 0.006, "frame_every": 0.003},
        },
        "ad68eb57bea2c600329f5bed8b976c58dd0386c159075de254f0c34b53776f1b",
    ),
}
# where the digests were computed (the previous ones were the same on both of these machines)
RECORDED_ON = ({"machine": "x86_64", "cpu_flags": ("avx2", "fma"), "taichi": "1.7.4"},)


def _platform() -> dict:
    flags = ()
    try:
        with open("/proc/cpuinfo") as f:
            line = next(ln for ln in f if ln.startswith("flags"))
        have = set(line.split(":", 1)[1].split())
        flags = tuple(sorted(have & {"avx2", "avx512dq", "avx512f", "fma"}))
    except (OSError, StopIteration):
        pass
    return {"machine": platform.machine(), "cpu_flags": flags, "taichi": version("taichi")}


@pytest.mark.parametrize("case", list(CASES), ids=list(CASES))
def test_a_small_run_is_bitwise_what_it_was_before_the_reorganisation(case, tmp_path):
    here = _platform()
    if here not in RECORDED_ON:
        pytest.skip(f"digests recorded on {RECORDED_ON}; this machine is {here}")
    cfg_dict, recorded = CASES[case]
    path = str(tmp_path / "r.zarr")
    rid = execute.run(config.from_dict(cfg_dict), path).run_id
    got = content_digest(zarr.open_group(path, mode="r")["runs"][rid])
    assert got == recorded


def test_the_digest_sees_one_changed_value(tmp_path):
    """The digest is not blind: one rotation changed by one ulp changes it."""
    import numpy as np

    path = str(tmp_path / "r.zarr")
    rid = execute.run(config.from_dict(CASES["dem"][0]), path).run_id
    g = zarr.open_group(path, mode="a")["runs"][rid]
    before = content_digest(g)
    rot = g["frames/rotation"]
    v = rot[1, 0]
    rot[1, 0] = np.nextafter(v, np.inf)
    assert content_digest(g) != before
    rot[1, 0] = v
    assert content_digest(g) == before
