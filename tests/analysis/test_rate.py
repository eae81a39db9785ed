"""Rate families and the loading-rate convergence of rotation statistics (gkin.analysis.rate) on
hand-made runs whose statistics are known."""

from __future__ import annotations

import numpy as np
import pytest

from gkin.analysis import rate

POPS = "all,never_rattler,interior"


class RateRun:
    """The reader interface rate.families/compare use, with a stored run/rotation given by hand:
    every statistic of every population ``value`` at the last frame (0 at frame 0)."""

    def __init__(self, rid, velocity, seed, value, share=0.5, shape="disk", strain=0.1, extra=None):
        self.id, self.parent, self.complete = rid, None, True
        self.params = {
            "engine": "cd",
            "seed": seed,
            "sample": {"shape": shape, "n_grains": 500},
            "compression": {"velocity": velocity, "axial_strain": strain},
            "consolidation": {"rest_speed": 0.01},
            **(extra or {}),
        }
        self.g = {"analysis/run/rotation": True}
        ea = np.array([0.0, strain / 2, strain])
        v = np.zeros((3, 3))
        v[:, 1], v[:, 2] = value / 2, value
        self._d = {
            "axial_strain": ea,
            "populations": POPS,
            "mean_abs_deg": v,
            "median_abs_deg": 0.5 * v,
            "trimmed_mean_abs_deg": 0.8 * v,
            "rattler_share": np.array([0.0, share, share]),
        }

    def analysis(self, path):
        assert path == "run/rotation"
        return self._d

    def series(self, name):
        return self._d[name]


def test_runs_that_differ_only_by_the_speed_form_a_family():
    runs = [
        RateRun("a", 0.01, 1, 30.0),
        RateRun("b", 0.0025, 1, 31.0),
        RateRun("c", 0.01, 2, 30.0),
        RateRun("d", 0.0025, 2, 33.0),
        RateRun("p", 0.01, 1, 10.0, shape="polygon"),
        RateRun("q", 0.01, 1, 10.0, extra={"contact": {"friction": 0.5}}),
        RateRun("r", 0.0025, 1, 9.0, shape="polygon"),
    ]
    fams = rate.families(runs)
    assert len(fams) == 2  # disks (two seeds, two speeds) and polygons; the other friction has one speed
    disks = next(f for f in fams if f["params"]["sample"]["shape"] == "disk")
    assert disks["velocities"] == [0.01, 0.0025]  # fastest first
    assert sorted(r.id for r in disks["runs"][0.0025]) == ["b", "d"]


@pytest.mark.parametrize("slow,converged", [(31.5, True), (34.0, False), (26.5, False), (28.5, True)])
def test_a_statistic_is_converged_within_ten_percent_between_the_two_slowest(slow, converged):
    """Three speeds, two seeds: the statistic's mean over the seeds at each speed, the change
    between consecutive speeds; converged when the last change is below 10 %."""
    runs = [
        RateRun("a1", 0.01, 1, 20.0),
        RateRun("a2", 0.01, 2, 22.0),
        RateRun("b1", 0.0025, 1, 29.0),
        RateRun("b2", 0.0025, 2, 31.0),
        RateRun("c1", 0.000625, 1, slow - 1.0),
        RateRun("c2", 0.000625, 2, slow + 1.0),
    ]
    (fam,) = rate.families(runs)
    rows = {(r["statistic"], r["population"]): r for r in rate.compare(fam)}
    row = rows[("mean_abs_deg", "never_rattler")]
    np.testing.assert_allclose(row["mean"], [21.0, 30.0, slow])
    np.testing.assert_allclose(row["change"], [30.0 / 21.0 - 1, slow / 30.0 - 1])
    assert row["converged"] is converged and row["slowdown"] == [1.0, 4.0, 16.0]
    assert row["per_seed"][2] == [slow - 1.0, slow + 1.0]
    # the share carried by the rattlers is compared too (0.5 at every speed here)
    assert rows[("rattler_share", "all")]["converged"]
