"""Contact dynamics by the step it needs: does the Tab. II answer move with the time step h or
the NLGS tolerance by more than the spread between samples?

Reads a store holding ``workflows/cd_steps.toml`` (the Tab. II disk and polygon tests, seed 1,
at h = 1e-4, 2e-4, 4e-4 s and tolerance 1.666e-4, 1.666e-3), where present
``workflows/cd_steps_fine.toml`` (h = 5e-5 s, tolerance 1.666e-5) and the replicas of
``workflows/rotation_replicas.toml``. For every material and variant it prints
the answer — peak friction angle, plateau (mean mobilised friction over 10–20 % axial strain),
mean |θ| of every grain and median |θ| of the never-rattlers at 20 %, dilatancy rate over the
last 5 % — its change from the reference choice (h = 1e-4 s, tolerance 1.666e-4: the Tab. II
files') on the same sample, and that change over the half-width of the replicas' 95 % interval
(Student t; the same seed, so the change is the choice's alone). A variant is *as good* when
every change is within the half-width. Also per variant its cost: compression seconds, steps,
mean NLGS sweeps per step, steps that hit max_iterations, the worst interpenetration.

    gkin sweep workflows/rotation_replicas.toml                          # the replicas' intervals
    gkin sweep workflows/cd_steps.toml --store out/rotation.zarr       # ~15 min on 2 cores
    gkin sweep workflows/cd_steps_fine.toml --store out/rotation.zarr  # ~35 min
    python benchmarks/cd_steps.py out/rotation.zarr [--json]
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

REFERENCE = {"dt": 1.0e-4, "tolerance": 1.666e-4}
PLATEAU = (0.10, 0.20)
QUANTITIES = (
    "peak_friction_deg",
    "plateau_friction_deg",
    "mean_abs_rotation_deg",
    "never_rattler_median_deg",
    "dilatancy_rate",
)


def answer(run) -> dict:
    """The quantities of one run (module docstring), from its stored frames and entries."""
    from gkin.analysis import ensemble
    from gkin.analysis.statistics import POPULATIONS

    s = ensemble.summary(run)
    ea = np.asarray(s["axial_strain"][1])
    phi = np.asarray(s["mobilised_friction_deg"][1])
    window = (ea >= PLATEAU[0] - 1e-9) & (ea <= PLATEAU[1] + 1e-9)
    out = {
        "peak_friction_deg": float(s["peak_friction_angle_deg"][1]),
        "plateau_friction_deg": float(np.nanmean(phi[window])) if window.any() else math.nan,
        "dilatancy_rate": float(s["dilatancy_rate"][1]) if "dilatancy_rate" in s else math.nan,
    }
    if "rotation_mean_abs_deg" in s:
        out["mean_abs_rotation_deg"] = float(s["rotation_mean_abs_deg"][1][POPULATIONS.index("all")])
        out["never_rattler_median_deg"] = float(s["rotation_median_abs_deg"][1][POPULATIONS.index("never_rattler")])
    return out


def cost(run) -> dict:
    t = run.attrs.get("timings", {})
    out = {
        "compress_s": float(t.get("compress_s", math.nan)),
        "steps": int(t.get("steps", 0)),
        "consolidation_steps": int(t.get("consolidation_steps", 0)),
        "wall_s": float(t.get("wall_s", math.nan)),
    }
    try:
        it = np.asarray(run.series("solver/mean_iterations"), dtype=float)[1:]
        out["sweeps_per_step"] = float(np.nanmean(it))
        out["unconverged_steps"] = int(np.sum(np.asarray(run.series("solver/unconverged_steps"))[1:]))
    except (KeyError, ValueError):
        out["sweeps_per_step"], out["unconverged_steps"] = math.nan, -1
    try:
        st = run.analysis("run/state")
        out["worst_gap_d"] = float(np.nanmin(st["worst_gap"]))
    except Exception:
        out["worst_gap_d"] = math.nan
    return out


def _material(p) -> str:
    return p.get("sample", {}).get("shape", "disk")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("store", nargs="?", default="out/rotation.zarr")
    ap.add_argument("--json", action="store_true")
    ap.add_argument(
        "--half-widths",
        metavar="FILE.json",
        help="the replicas' half-widths, {material: {quantity: half-width}}, where the store holds no "
        "replicas (benchmarks/results/cd_steps_half_widths.json: those of the 2026-12-22 sitting)",
    )
    a = ap.parse_args(argv)
    recorded = json.loads(open(a.half_widths).read()) if a.half_widths else {}
    from gkin.analysis.ensemble import t_interval
    from gkin.store import open_store
    from gkin.store.ensembles import ensemble_key

    st = open_store(a.store, mode="r")
    runs = [
        r
        for r in st.runs()
        if r.complete and r.params.get("engine") == "cd" and not r.params.get("branch") and r.n_grains == 2000
    ]
    by_key: dict[str, list] = {}
    for r in runs:
        by_key.setdefault(ensemble_key(r.params), []).append(r)
    rows = []
    for mat in ("disk", "polygon"):
        of = [r for r in runs if _material(r.params) == mat]
        ref = [
            r
            for r in of
            if math.isclose(r.params["cd"]["dt"], REFERENCE["dt"])
            and math.isclose(r.params["cd"]["tolerance"], REFERENCE["tolerance"], rel_tol=1e-3)
        ]
        base = next((r for r in ref if r.params.get("seed") == 1), None)
        if base is None:
            print(f"{mat}: no reference run (h = 1e-4, tolerance 1.666e-4, seed 1) in {a.store}")
            continue
        reps = by_key[ensemble_key(base.params)]
        rep_values = {q: [answer(r).get(q, math.nan) for r in reps] for q in QUANTITIES}
        half = {
            q: float((t_interval(v)["hi"] - t_interval(v)["lo"]) / 2)
            if len(v) >= 2
            else float(recorded.get(mat, {}).get(q, math.nan))
            for q, v in rep_values.items()
        }
        source = (
            f"{len(reps)} replica(s)"
            if len(reps) >= 2
            else f"half-widths from {a.half_widths}"
            if recorded
            else "no replicas"
        )
        b = answer(base)
        variants = [
            r
            for r in of
            if r.params.get("seed") == 1
            and ensemble_key(r.params) != ensemble_key(base.params)
            and r.params["compression"] == base.params["compression"]
        ]
        variants.sort(
            key=lambda r: (
                r.params["cd"]["tolerance"] != REFERENCE["tolerance"],
                r.params["cd"]["dt"],
                r.params["cd"]["tolerance"],
            )
        )
        for r in [base] + variants:
            v = answer(r)
            row = {
                "material": mat,
                "run": r.id,
                "dt": r.params["cd"]["dt"],
                "tolerance": r.params["cd"]["tolerance"],
                "replicas": len(reps),
                **v,
                **cost(r),
            }
            for q in QUANTITIES:
                row[f"{q}_change"] = v.get(q, math.nan) - b.get(q, math.nan)
                row[f"{q}_over_half"] = row[f"{q}_change"] / half[q] if half[q] > 0 else math.nan
            ratios = [abs(row[f"{q}_over_half"]) for q in QUANTITIES if math.isfinite(row[f"{q}_over_half"])]
            row["as_good"] = (
                "reference" if r is base else "no interval" if not ratios else "yes" if max(ratios) <= 1.0 else "no"
            )
            rows.append(row)
        if not a.json:
            print(
                f"\n{mat}s: reference run {base.id[:8]}, {source}; half-widths of the replicas' 95 % "
                "intervals: " + ", ".join(f"{q} {half[q]:.3g}" for q in QUANTITIES)
            )
            print(
                f"{'h (s)':>8} {'tol':>9} {'peak°':>7} {'plat°':>7} {'<|θ|>°':>7} {'med°':>6} {'dil':>7} "
                f"{'max |Δ|/half':>12} {'as good':>7} {'comp s':>7} {'steps':>7} {'sweeps':>7} {'unconv':>6} {'worst gap/d':>11}"
            )
            for row in rows:
                if row["material"] != mat:
                    continue
                ratios = [abs(row[f"{q}_over_half"]) for q in QUANTITIES if math.isfinite(row[f"{q}_over_half"])]
                worst = max(ratios) if ratios else math.nan
                good = {"reference": "ref", "no interval": "n/a"}.get(row["as_good"], row["as_good"])
                print(
                    f"{row['dt']:>8.1e} {row['tolerance']:>9.3e} {row['peak_friction_deg']:>7.2f} "
                    f"{row['plateau_friction_deg']:>7.2f} {row.get('mean_abs_rotation_deg', math.nan):>7.1f} "
                    f"{row.get('never_rattler_median_deg', math.nan):>6.1f} {row['dilatancy_rate']:>+7.3f} "
                    f"{worst:>12.2f} {good:>7} {row['compress_s']:>7.0f} {row['steps']:>7d} "
                    f"{row['sweeps_per_step']:>7.1f} {row['unconverged_steps']:>6d} {row['worst_gap_d']:>11.1e}"
                )
    if a.json:
        for row in rows:
            print(json.dumps(row))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
