"""The paper's claims, judged on a store's ensembles (:mod:`gkin.analysis.ensemble`).

Each claim states the paper's words and a *paper region*: the values of the estimate that agree
with them, fixed here from the paper's text, not from gkin's results (a sign for
dilatant/contractant and stiffer; ±20 % of a value the paper reads off a figure, "about 50°";
±10° of a stated orientation; the stored radii either side of 2.3 D_m; above the discrepancy
threshold for "do not follow"). The estimate is the ensemble's, with its 95 % interval (Student
t over the replicas, or the bootstrap of :mod:`gkin.analysis.ensemble` for distances and peak
positions). The verdict is computed:

- *reproduced*: the interval lies inside the paper region;
- *contradicted*: the interval lies outside it;
- *not decided*: the interval overlaps it and its outside, or there is no interval (one
  replica), or the estimate depends on a numerical choice (the loading rate, measured in the
  store's rate families: :mod:`gkin.analysis.rate`) by more than the interval's half-width.

``judge(store)`` returns the rows (plain dicts, what the report writes to ``verdicts.json``).
"""

from __future__ import annotations

import math

import numpy as np

from gkin.analysis import rate as rate_mod

REFERENCES = ("boundary", "sample", "interior")
REFERENCE_WORDS = {"boundary": "the walls (the paper's)", "sample": "the sample's affine fit"}


def _material(params: dict) -> str:
    shape = params.get("sample", {}).get("shape", "disk")
    mat = {"disk": "disks", "polygon": "polygons", "elongated": "elongated"}.get(shape, shape)
    return f"{str(params.get('engine', 'dem')).upper()} {mat}"


def verdict(interval, region) -> str:
    """reproduced / contradicted / not decided of an interval (lo, hi) against a region
    (lo, hi) (either may be infinite); NaN in the interval: not decided."""
    lo, hi = interval
    a, b = region
    if math.isnan(lo) or math.isnan(hi):
        return "not decided"
    if a <= lo and hi <= b:
        return "reproduced"
    if hi < a or lo > b:
        return "contradicted"
    return "not decided"


def _summary(e):
    try:
        return e.analysis("summary")
    except Exception:
        return None


def _bootstrap(e):
    try:
        return e.analysis("bootstrap")
    except Exception:
        return None


def _row(claim, statement, paper, region, what, estimate, lo, hi, n, how, ens, reason=""):
    interval = (float(lo), float(hi))
    v = verdict(interval, region) if n >= 2 else "not decided"
    if n < 2:
        reason = (reason + "; " if reason else "") + "one realisation: no interval"
    return {
        "claim": claim,
        "statement": statement,
        "paper": paper,
        "paper_region": [float(region[0]), float(region[1])],
        "quantity": what,
        "estimate": float(estimate),
        "interval": [float(lo), float(hi)],
        "replicas": int(n),
        "interval_kind": how,
        "verdict": v,
        "reason": reason,
        "ensemble": ens.key if ens is not None else None,
        "material": _material(ens.params) if ens is not None else None,
    }


def _t(s, name, index=()):
    v = np.asarray(s[f"{name}_mean"])[index]
    return float(v), float(np.asarray(s[f"{name}_lo"])[index]), float(np.asarray(s[f"{name}_hi"])[index])


def _rate_dependence(runs, material: str, statistic: str, population: str):
    """The relative change of a rotation statistic between the two slowest speeds of the store's
    rate family of this material (None: no family)."""
    for fam in rate_mod.families(runs):
        if _material(fam["params"]) != material:
            continue
        for row in rate_mod.compare(fam):
            if row["statistic"] == statistic and row["population"] == population and row["change"]:
                return row["change"][-1], fam
    return None


def _with_dependence(row, change, what):
    """Marks a row not decided when a numerical choice moves the estimate by more than the
    interval's half-width."""
    if change is None:
        return row
    c, fam = change
    shift = abs(c * row["estimate"])
    half = 0.5 * (row["interval"][1] - row["interval"][0])
    note = f"{what}: {c:+.0%} from {fam['velocities'][-2]:g} to {fam['velocities'][-1]:g} m/s ({fam['params']['sample']['n_grains']} grains)"
    row["depends_on"] = {"choice": what, "relative_change": c, "shift": shift}
    if not np.isfinite(half) or shift > half:
        row["verdict"] = "not decided"
        row["reason"] = (
            row["reason"] + "; " if row["reason"] else ""
        ) + f"depends on the {note}, more than the interval"
    else:
        row["reason"] = (row["reason"] + "; " if row["reason"] else "") + f"{note}, within the interval"
    return row


def judge(store, runs=None) -> list[dict]:
    """Every claim's row on the store's ensembles (module docstring)."""
    runs = list(store.runs()) if runs is None else runs
    ens = [e for e in store.ensembles(runs) if e.g is not None]
    members = {r.id for f in rate_mod.families(runs) for rs in f["runs"].values() for r in rs}
    main = [e for e in ens if e.parent is None and not ({r.id for r in e.members} & members)]
    branches = [e for e in ens if e.parent is not None]
    rows = []
    # 1. neighbour centres follow the continuum from r ≈ 2.3 D_m
    for e in main:
        b = _bootstrap(e)
        if b is None or "follows_radius" not in b:
            continue
        for i, ref in enumerate(REFERENCES[:2]):
            est, lo, hi = (float(x) for x in b["follows_radius"][i])
            rows.append(
                _row(
                    "centres_follow_from_2.3",
                    "neighbour centres follow the continuum from r ≈ 2.3 D_m",
                    "Fig. 3: from r ≤ 2.3 D_m the local field is the continuum's",
                    (2.0, 2.6),
                    f"smallest r/D_m from which D ≤ 0.1 (cumulative), against {REFERENCE_WORDS[ref]}",
                    est,
                    lo,
                    hi,
                    e.n,
                    "bootstrap 95 %",
                    e,
                )
            )
    # 2. contact points and centres of grains in contact do not
    for e in main:
        s = _summary(e)
        if s is None:
            continue
        for var, word in (
            ("centres", "centres of grains in contact"),
            ("contact_point_rate", "contact points (eq. 1)"),
        ):
            name = f"discrepancy_contact_{var}"
            if f"{name}_mean" in s:
                est, lo, hi = _t(s, name, 0)
                rows.append(
                    _row(
                        f"contacts_do_not_follow_{var}",
                        f"{word} do not follow the continuum",
                        "Figs. 3, 6, 7: contact neighbours stay far from the continuum",
                        (0.1, math.inf),
                        "discrepancy of their normal strain against the walls",
                        est,
                        lo,
                        hi,
                        e.n,
                        "t 95 %",
                        e,
                    )
                )
    # 3. rotation conditions: free dilatant; blocked and bonded contractant and stiffer
    by_cond: dict[str, list] = {}
    for e in branches:
        by_cond.setdefault(e.params["branch"]["condition"], []).append(e)
    words = {
        "free": ("free rotation is dilatant", (0.0, math.inf)),
        "blocked": ("blocked rotation is contractant", (-math.inf, 0.0)),
        "bonded": ("bonds are contractant", (-math.inf, 0.0)),
    }
    for cond, (statement, region) in words.items():
        for e in by_cond.get(cond, []):
            s = _summary(e)
            if s is not None and "dilatancy_rate_mean" in s:
                est, lo, hi = _t(s, "dilatancy_rate")
                rows.append(
                    _row(
                        f"{cond}_dilatancy",
                        statement,
                        "Section 5: the particular materials' response",
                        region,
                        f"Δε_v/Δε_a over the {e.params['branch']['increment']:.0%} increment",
                        est,
                        lo,
                        hi,
                        e.n,
                        "t 95 %",
                        e,
                    )
                )
    for cond in ("blocked", "bonded"):
        for e in by_cond.get(cond, []):
            free = [f for f in by_cond.get("free", []) if f.params["branch"]["frame"] == e.params["branch"]["frame"]]
            if not free:
                continue
            d = _paired_difference(e, free[0], "peak_friction_angle_deg")
            if d is not None:
                est, lo, hi, n, how = d
                rows.append(
                    _row(
                        f"{cond}_stiffer",
                        f"{'blocked rotation makes' if cond == 'blocked' else 'bonds make'} "
                        "the sample stiffer than free rotation",
                        "Section 5",
                        (0.0, math.inf),
                        "peak mobilised friction angle over the increment minus the free branch's (°)",
                        est,
                        lo,
                        hi,
                        n,
                        how,
                        e,
                    )
                )
    # 4. disks rotate more than polygons: about 50° and 15° (mean |θ| at 20 %)
    for e in main:
        s = _summary(e)
        if s is None or "rotation_mean_abs_deg_mean" not in s or e.params.get("engine") != "cd":
            continue
        shape = e.params["sample"].get("shape", "disk")
        value = {"disk": 50.0, "polygon": 15.0}.get(shape)
        if value is None:
            continue
        est, lo, hi = _t(s, "rotation_mean_abs_deg", 0)
        row = _row(
            f"rotation_{shape}",
            f"{'disks' if shape == 'disk' else 'polygons'} rotate by about {value:g}°",
            "Figs. 4–5: mean |rotation| at 20 % axial strain",
            (0.8 * value, 1.2 * value),
            "mean |rotation| of every grain at 20 % (°)",
            est,
            lo,
            hi,
            e.n,
            "t 95 %",
            e,
        )
        rows.append(
            _with_dependence(row, _rate_dependence(runs, _material(e.params), "mean_abs_deg", "all"), "loading rate")
        )
    disks = [e for e in main if e.params.get("engine") == "cd" and e.params["sample"].get("shape", "disk") == "disk"]
    polys = [e for e in main if e.params.get("engine") == "cd" and e.params["sample"].get("shape") == "polygon"]
    for stat, pop, word in (
        ("mean_abs_deg", 0, "mean |rotation| of every grain"),
        ("median_abs_deg", 1, "median |rotation| of the never-rattlers"),
    ):
        if disks and polys:
            d = _difference(disks[0], polys[0], f"rotation_{stat}", pop)
            if d is not None:
                est, lo, hi, n, how = d
                row = _row(
                    f"disks_rotate_more_{stat}",
                    "disks rotate more than polygons",
                    "Figs. 4–5",
                    (0.0, math.inf),
                    f"{word} at 20 %: disks minus polygons (°)",
                    est,
                    lo,
                    hi,
                    n,
                    how,
                    disks[0],
                )
                rows.append(_with_dependence(row, _rate_dependence(runs, "CD disks", stat, POPS[pop]), "loading rate"))
    # 5. sliding maxima near 30° and 150° (the DEM test, Fig. 8)
    for e in main:
        b = _bootstrap(e)
        if e.params.get("engine") != "dem" or b is None or "sliding_count_peaks" not in b:
            continue
        for h, centre in enumerate((30.0, 150.0)):
            est, lo, hi = (float(x) for x in b["sliding_count_peaks"][h])
            rows.append(
                _row(
                    f"sliding_peak_{centre:g}",
                    f"sliding contacts peak near {centre:g}°",
                    "Fig. 8: maxima near 30° and 150°",
                    (centre - 10, centre + 10),
                    "orientation of the largest bin of sliding contacts (°)",
                    est,
                    lo,
                    hi,
                    e.n,
                    "bootstrap 95 %",
                    e,
                )
            )
    return rows


POPS = ("all", "never_rattler", "interior")


def _values(e, name, index=()):
    s = _summary(e)
    if s is None or name not in s:
        return None, None
    v = np.asarray(s[name], dtype=float)  # (replica, …)
    return v[(slice(None), *np.atleast_1d(index))] if index != () else v, [
        int(r.params.get("seed", 0)) for r in e.members
    ]


def _interval_of(d):
    from gkin.analysis.ensemble import t_interval

    st = t_interval(np.asarray(d, dtype=float))
    return float(st["mean"]), float(st["lo"]), float(st["hi"]), int(st["n"])


def _paired_difference(a, b, name, index=()):
    """a − b over the replicas they share a seed with (paired: branches of one parent replica),
    else Welch's difference of means; (estimate, lo, hi, n, how)."""
    va, sa = _values(a, name, index)
    vb, sb = _values(b, name, index)
    if va is None or vb is None:
        return None
    common = sorted(set(sa) & set(sb))
    if common:
        d = np.array([float(va[sa.index(s)]) - float(vb[sb.index(s)]) for s in common])
        m, lo, hi, n = _interval_of(d)
        return m, lo, hi, n, "paired t 95 %"
    return _difference(a, b, name, index)


def _difference(a, b, name, index=()):
    """Welch's 95 % interval of the difference of the two ensembles' means (unpaired)."""
    from scipy import stats

    va, _ = _values(a, name, index)
    vb, _ = _values(b, name, index)
    if va is None or vb is None:
        return None
    va, vb = np.asarray(va, float).ravel(), np.asarray(vb, float).ravel()
    m = float(va.mean() - vb.mean())
    na, nb = len(va), len(vb)
    if na < 2 or nb < 2:
        return m, float("nan"), float("nan"), min(na, nb), "Welch t 95 %"
    sa2, sb2 = va.var(ddof=1) / na, vb.var(ddof=1) / nb
    se = math.sqrt(sa2 + sb2)
    dof = (sa2 + sb2) ** 2 / (sa2**2 / (na - 1) + sb2**2 / (nb - 1)) if se > 0 else max(na + nb - 2, 1)
    half = float(stats.t.ppf(0.975, dof)) * se
    return m, m - half, m + half, min(na, nb), "Welch t 95 %"
