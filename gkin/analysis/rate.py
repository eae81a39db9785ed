"""Is a statistic the material's or the loading rate's? Runs of a store that differ only by
``compression.velocity`` (every other parameter the same, seeds included or not) form a *rate
family*; each rotation statistic of ``run/rotation`` (mean, median, 5 % trimmed mean of |θ|, per
population; and the rattlers' share of Σ|θ|) is compared at the family's common last axial
strain between its speeds, the mean over the seeds at each speed.

A statistic is *converged* when it changes by less than ``TOLERANCE`` (10 %) between the two
slowest speeds of the family (for 1×, 4×, 16× slower: between 4× and 16×); what it does between
the fastest and the next says how far the configured speed is from that.
"""

from __future__ import annotations

import numpy as np

from gkin.core.config import flatten

TOLERANCE = 0.10
STATISTICS = ("mean_abs_deg", "median_abs_deg", "trimmed_mean_abs_deg")


def families(runs) -> list[dict]:
    """The rate families of complete main runs with ``run/rotation``: [{"key": what they share
    (material and size, for a label), "velocities": sorted fastest first, "runs": {velocity:
    [runs, one per seed]}}], families of at least two speeds only."""
    groups: dict[tuple, dict] = {}
    for r in runs:
        if r.parent or not r.complete or "analysis/run/rotation" not in r.g:
            continue
        flat = flatten(r.params)
        v = float(flat.pop("compression.velocity"))
        flat.pop("seed", None)
        flat.pop("consolidation.rest_speed", None)
        key = tuple(sorted((k, repr(x)) for k, x in flat.items()))
        g = groups.setdefault(key, {"params": r.params, "runs": {}})
        g["runs"].setdefault(v, []).append(r)
    out = []
    for g in groups.values():
        if len(g["runs"]) >= 2:
            vel = sorted(g["runs"], reverse=True)
            out.append({"params": g["params"], "velocities": vel, "runs": g["runs"]})
    return out


def _value(run, stat: str, population: str, strain: float) -> float:
    d = run.analysis("run/rotation")
    ea = np.asarray(d["axial_strain"])
    k = int(np.argmin(np.abs(ea - strain)))
    if stat == "rattler_share":
        return float(d["rattler_share"][k])
    pops = str(d["populations"]).split(",")
    return float(np.asarray(d[stat])[pops.index(population), k])


def compare(family: dict, populations=("all", "never_rattler", "interior")) -> list[dict]:
    """One row per statistic: its value at each speed (mean over the seeds, and each seed's),
    the relative change between consecutive speeds, and whether it is converged (module
    docstring). Values at the last axial strain every run of the family reached."""
    runs = [r for rs in family["runs"].values() for r in rs]
    strain = min(float(r.series("axial_strain")[-1]) for r in runs)
    vel = family["velocities"]
    rows = []
    stats = [(s, p) for p in populations for s in STATISTICS] + [("rattler_share", "all")]
    for stat, pop in stats:
        per_seed = {v: [_value(r, stat, pop, strain) for r in family["runs"][v]] for v in vel}
        mean = [float(np.mean(per_seed[v])) for v in vel]
        change = [(b - a) / a if a else float("nan") for a, b in zip(mean[:-1], mean[1:])]
        rows.append(
            {
                "statistic": stat,
                "population": pop,
                "axial_strain": strain,
                "velocities": vel,
                "slowdown": [vel[0] / v for v in vel],
                "mean": mean,
                "per_seed": [per_seed[v] for v in vel],
                "change": change,
                "converged": bool(abs(change[-1]) < TOLERANCE) if change else False,
            }
        )
    return rows
