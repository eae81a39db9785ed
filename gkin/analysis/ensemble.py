"""Ensemble statistics: what the replicas of one physics (:mod:`gkin.store.ensembles`) say
together, with its uncertainty. Stored as the ensemble's entries (``ensembles/<key>/analysis/``),
recomputed when a replica is added or one of the entries they read changes.

Per replica first, then over the replicas (R of them):

- ``summary`` (:func:`summary`): each run's headline quantities and figure curves, derived
  from its stored entries and frames — rotation statistics per population at 20 % (or the
  last frame), the dilatancy rate over its window and halves, the peak friction angle, the
  discrepancy of the centres' normal strain per reference and radius (cumulative and shells) and
  of the contact neighbours, Figs. 3/6/7's curves per unit ΔH/H, Fig. 5's mean |θ| and the
  macro curves, Fig. 8's sliding counts, fraction and texture, the contacts lost and created.
  For every quantity q the entry holds ``q`` (replica, …) and, over the replicas, ``q_mean``,
  ``q_sem`` (s/√R) and the 95 % Student t interval ``q_lo``, ``q_hi`` (mean ∓ t₀.₉₇₅,R−1 s/√R;
  NaN below 2 replicas).
- ``bootstrap``: quantities derived from the ensemble's mean curves, where a t interval does not
  apply (a distance read off a curve, a peak position): their value on the mean over the
  replicas and a 95 % percentile interval over ``BOOTSTRAP`` resamples of the replicas with
  replacement (seed ``BOOTSTRAP_SEED``: the same interval every time) — from which radius the
  centres follow each reference (cumulative, shells; ∞ where the mean curve is never within
  the threshold up to the largest radius stored), where sliding counts and the fraction sliding
  peak in [0°, 90°) and [90°, 180°).
- ``run/<name>``: every run analysis, a plugin's included, array by array where the replicas'
  shapes agree (``<array>_mean``, ``_sem``, ``_lo``, ``_hi``): nothing to write for a new one.

With R = 3 an interval is wide and a bootstrap sees 10 distinct resamples: the numbers say so.
"""

from __future__ import annotations

import hashlib
import json
import math

import numpy as np

from gkin.analysis import continuum
from gkin.analysis.statistics import POPULATIONS

VERSION = "2"  # 2: ∞ a value of the bootstrap, nearest-rank percentiles
BOOTSTRAP = 2000
BOOTSTRAP_SEED = 0
LEVEL = 0.95
AT_STRAIN = 0.2
CURVE_COMBOS = (
    "contact/contact_point_rate",
    "contact/contact_point_linear",
    "contact/centres",
    "radius(c=2.3)/centres",
    "contact/contact_point",
)
REFERENCES = ("boundary", "sample", "interior")


# ---------------------------------------------------------------- statistics over replicas
def nanmean0(x) -> np.ndarray:
    """The mean over axis 0 without NaN, NaN (and no warning) where every value is NaN."""
    x = np.asarray(x, dtype=float)
    n = np.sum(np.isfinite(x), axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, np.nansum(x, axis=0) / np.maximum(n, 1), np.nan)


def t_interval(values, level: float = LEVEL) -> dict[str, np.ndarray]:
    """Mean, standard error and the Student t interval over axis 0 (the replicas), NaN-aware:
    a replica with NaN at an element is left out there; fewer than 2 finite values give NaN
    sem and interval."""
    from scipy import stats

    v = np.asarray(values, dtype=float)
    n = np.sum(np.isfinite(v), axis=0)
    mean = nanmean0(v)
    with np.errstate(invalid="ignore", divide="ignore"):
        dev = np.where(np.isfinite(v), v - mean, 0.0)
        sd = np.sqrt(np.sum(dev * dev, axis=0) / np.maximum(n - 1, 1))
        sem = np.where(n >= 2, sd / np.sqrt(np.maximum(n, 1)), np.nan)
        half = np.where(n >= 2, stats.t.ppf(0.5 + level / 2, np.maximum(n - 1, 1)) * sem, np.nan)
    return {"mean": mean, "sem": sem, "lo": mean - half, "hi": mean + half, "n": n}


def bootstrap(values, statistic, *, n: int = BOOTSTRAP, seed: int = BOOTSTRAP_SEED, level: float = LEVEL):
    """(statistic on all replicas, lo, hi): the percentile interval of ``statistic`` over ``n``
    resamples of the replicas (axis 0 of ``values``) with replacement; ``statistic`` maps a
    (replica, …) array to a number (NaN allowed: a resample where it is undefined counts as
    such, and the interval is then NaN if more than 1 − level of them are; ±∞ is a value)."""
    v = np.asarray(values, dtype=float)
    point = float(statistic(v))
    R = len(v)
    if R < 2:
        return point, float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    draws = np.array([statistic(v[rng.integers(0, R, R)]) for _ in range(n)], dtype=float)
    if np.mean(np.isnan(draws)) > 1 - level:  # (∞ is a value: beyond the largest radius stored)
        return point, float("nan"), float("nan")
    with np.errstate(invalid="ignore"):  # (∞ among the draws: a distance never reached)
        lo, hi = np.nanquantile(draws, [0.5 - level / 2, 0.5 + level / 2], method="nearest")
    return point, float(lo), float(hi)


# ---------------------------------------------------------------- one replica's quantities
def _frame_at(ea, strain=AT_STRAIN) -> int:
    return int(np.argmin(np.abs(np.asarray(ea) - strain)))


def _peaks(theta, y) -> np.ndarray:
    """The bin centres of the largest values in [0°, 90°) and [90°, 180°)."""
    y = np.nan_to_num(np.asarray(y, dtype=float), nan=-np.inf)
    h = len(y) // 2
    if not np.isfinite(y).any():
        return np.full(2, np.nan)
    return np.array([theta[int(np.argmax(y[:h]))], theta[h + int(np.argmax(y[h:]))]])


def summary(run) -> dict:
    """One run's headline quantities and figure curves: {name: (dims, array)} (module docstring);
    what a run does not hold (a branch's rotation histogram, a DEM's slipping) is left out."""
    out: dict = {}
    ea = run.series("axial_strain")
    s = -np.asarray(run.series("stress"))
    with np.errstate(invalid="ignore", divide="ignore"):
        q = (s[:, 1, 1] - s[:, 0, 0]) / (s[:, 1, 1] + s[:, 0, 0])
        out["stress_ratio"] = (("frame",), s[:, 1, 1] / s[:, 0, 0])
    out["mobilised_friction_deg"] = (("frame",), np.degrees(np.arcsin(np.clip(q, -1, 1))))
    phi = out["mobilised_friction_deg"][1]
    out["peak_friction_angle_deg"] = ((), float(np.nanmax(phi)) if np.isfinite(phi).any() else float("nan"))
    out["axial_strain"] = (("frame",), ea)
    rot = continuum.entry(run, "run/rotation")
    if rot is not None and "mean_abs_deg" in rot:
        at = _frame_at(rot["axial_strain"])
        pops = str(rot["populations"]).split(",")
        order = [pops.index(p) for p in POPULATIONS]
        for stat in ("mean_abs_deg", "median_abs_deg", "trimmed_mean_abs_deg"):
            out[f"rotation_{stat}"] = (("population",), np.asarray(rot[stat])[order, at])
        out["rotation_rattler_share"] = ((), float(rot["rattler_share"][at]))
        out["rotation_strain"] = ((), float(rot["axial_strain"][at]))
        out["mean_abs_rotation_deg"] = (("frame",), np.asarray(rot["mean_abs_rotation_deg"]))
    vol = continuum.entry(run, "run/volumetric")
    if vol is not None:
        out["volumetric_strain"] = (("frame",), np.asarray(vol["volumetric_strain"]))
        out["dilatancy_rate"] = ((), float(vol["dilatancy_rate"]))
        if "half_dilatancy_rate" in vol:
            out["half_dilatancy_rate"] = (("half",), np.asarray(vol["half_dilatancy_rate"], dtype=float))
    refs = continuum.references_of_run(run)
    if refs:
        _, c, _ = continuum.versus_distance(run, ("normal",), refs[0], "radius")
        lo, hi, _ = continuum.versus_distance(run, ("normal",), refs[0], "shell")
        out["radius_c"] = (("radius",), c)
        out["shell_lo"], out["shell_hi"] = (("shell",), lo), (("shell",), hi)
        for kind, n in (("radius", len(c)), ("shell", len(hi))):
            arr = np.full((len(REFERENCES), n), np.nan)
            for i, ref in enumerate(REFERENCES):
                if ref in refs:
                    d = continuum.versus_distance(run, ("normal",), ref, kind)[2]
                    if len(d) == n:
                        arr[i] = d
            out[f"discrepancy_{kind}"] = (("reference", kind), arr)
        for var in ("centres", "contact_point_rate"):
            out[f"discrepancy_contact_{var}"] = (
                ("reference",),
                np.array(
                    [
                        continuum.by_neighbours(run, ("normal",), ref, var).get("contact", np.nan)
                        if ref in refs
                        else np.nan
                        for ref in REFERENCES
                    ]
                ),
            )
    present = set(continuum.distribution_entries(run))
    combos = [c for c in CURVE_COMBOS if c in present]
    if combos:
        curves: dict[str, list] = {k: [] for k in ("normal", "shear")}
        for combo in combos:
            d = continuum.entry(run, f"distribution/{combo}")
            for k in curves:
                curves[k].append(continuum.mean_per_strain(run, d, f"local_{k}_mean"))
        for k in curves:
            out[f"strain_{k}"] = (("combo", "bin"), np.array(curves[k]))
        d = continuum.entry(run, f"distribution/{combos[0]}")
        for k in ("normal", "shear"):
            out[f"continuum_{k}"] = (
                ("reference", "bin"),
                np.array(
                    [
                        continuum.mean_per_strain(run, d, f"continuum_{k}", ref)
                        if ref in continuum.references(d)
                        else np.full(len(d["orientation_deg"]), np.nan)
                        for ref in REFERENCES
                    ]
                ),
            )
        out["orientation_deg"] = (("bin",), np.asarray(d["orientation_deg"]))
        out["combos"] = ((), ",".join(combos))
        ratio = continuum.shear_ratio(run, "sample")
        out["shear_ratio"] = (
            (),
            float(np.nanmean(ratio)) if ratio is not None else float("nan"),
        )
    sl = continuum.entry(run, "run/sliding")
    if sl is not None and run.n_frames > 1:
        th = np.asarray(sl["orientation_deg"])
        out.setdefault("orientation_deg", (("bin",), th))
        cnt = np.asarray(sl["contacts"])[1:]
        sliding = np.asarray(sl["sliding"])[1:]
        with np.errstate(invalid="ignore", divide="ignore"):
            frac = sliding.sum(axis=0) / cnt.sum(axis=0)
        allc = cnt.sum(axis=0)
        out["sliding_count"] = (("bin",), sliding.mean(axis=0))
        out["sliding_fraction"] = (("bin",), frac)
        out["contact_texture"] = (("bin",), allc / allc.mean() if allc.mean() > 0 else allc)
        out["sliding_peaks"] = (("half",), _peaks(th, sliding.mean(axis=0)))
        out["sliding_fraction_peaks"] = (("half",), _peaks(th, frac))
    cc = continuum.entry(run, "run/contact_changes")
    if cc is not None:
        out.setdefault("orientation_deg", (("bin",), np.asarray(cc["orientation_deg"])))
        span = float(ea[-1] - ea[0])
        present_c = np.asarray(cc["contacts"]).mean(axis=0)
        with np.errstate(invalid="ignore", divide="ignore"):
            for k in ("lost", "created"):
                out[f"{k}_rate"] = (
                    ("bin",),
                    np.where(present_c > 0, np.asarray(cc[k]).sum(axis=0) / present_c, np.nan) / span,
                )
    return out


# ---------------------------------------------------------------- over an ensemble
def _stack(parts: list[dict]) -> dict:
    """{name: (dims, (replica, …) array)} of the names every replica has with one shape."""
    out: dict = {}
    for name, (dims, _) in parts[0].items():
        arrs = [p[name][1] for p in parts if name in p]
        if len(arrs) != len(parts):
            continue
        if isinstance(arrs[0], str):
            out[name] = ((), arrs[0]) if all(a == arrs[0] for a in arrs) else None
            continue
        arrs = [np.asarray(a, dtype=float) for a in arrs]
        if len({a.shape for a in arrs}) != 1:
            continue
        out[name] = (dims, np.stack(arrs))
    return {k: v for k, v in out.items() if v is not None}


def _with_stats(stacked: dict, coords=("axial_strain", "orientation_deg", "radius_c", "shell_lo", "shell_hi")) -> dict:
    res: dict = {}
    for name, (dims, v) in stacked.items():
        if isinstance(v, str):
            res[name] = ((), v)
            continue
        if name in coords:  # the same for every replica: kept once
            res[name] = (dims, v[0])
            continue
        res[name] = (("replica", *dims), v)
        st = t_interval(v)
        for k in ("mean", "sem", "lo", "hi"):
            res[f"{name}_{k}"] = (dims, st[k])
    return res


def _follows(hi, threshold=continuum.THRESHOLD):
    def stat(d):  # from which radius the mean curve stays within the threshold
        f = continuum.follows_from(hi, nanmean0(d), threshold)
        return np.inf if f is None else f  # never within the radii stored: beyond the largest

    return stat


def bootstrap_quantities(stacked: dict) -> dict:
    """The ``bootstrap`` entry (module docstring) from the stacked summaries."""
    res: dict = {}
    if "discrepancy_radius" in stacked:
        for kind, coord in (("radius", "radius_c"), ("shell", "shell_hi")):
            _, v = stacked[f"discrepancy_{kind}"]
            hi = stacked[coord][1][0]
            arr = np.full((len(REFERENCES), 3), np.nan)
            for i in range(len(REFERENCES)):
                arr[i] = bootstrap(v[:, i], _follows(hi))
            res[f"follows_{kind}"] = (("reference", "estimate"), arr)
    for name in ("sliding_count", "sliding_fraction"):
        if name in stacked:
            _, v = stacked[name]
            th = stacked["orientation_deg"][1][0]
            arr = np.full((2, 3), np.nan)
            for h in range(2):
                arr[h] = bootstrap(v, lambda x, h=h: _peaks(th, nanmean0(x))[h])
            res[f"{name}_peaks"] = (("half", "estimate"), arr)
    res["estimates"] = ((), "value on the mean over the replicas,bootstrap low,bootstrap high")
    return res


def _digest(members, paths) -> str:
    """What an ensemble's entries were computed from: its members and the signature of each
    entry of theirs that is read (a replica recomputed or added changes it)."""
    sig = {}
    for r in members:
        mine = {}
        for p in paths:
            key = f"analysis/{p}"
            if key in r.g:
                a = r.g[key].attrs
                mine[p] = [a.get("status"), a.get("signature"), a.get("increments")]
        sig[r.id] = mine
    return hashlib.sha256(json.dumps(sig, sort_keys=True, default=str).encode()).hexdigest()


def _member_paths(members) -> list[str]:
    """Every entry path all members hold complete."""
    common = None
    for r in members:
        paths = {e["path"] for e in r.entries() if e["status"] == "complete"}
        common = paths if common is None else common & paths
    return sorted(common or ())


def evaluate_ensemble(store_path: str, ensemble) -> list[dict]:
    """Every ensemble entry of ``ensemble`` not current (one row per entry: name, status)."""
    from gkin.store import open_store
    from gkin.store.entries import begin_entry, complete_entry, entry_dims, fail_entry, is_current
    from gkin.store.lease import check_writer

    store = open_store(store_path)
    members = ensemble.members
    paths = _member_paths(members)
    base = {
        "version": VERSION,
        "members": [r.id for r in members],
        "level": LEVEL,
        "bootstrap": [BOOTSTRAP, BOOTSTRAP_SEED],
    }
    entries = [("summary", paths), ("bootstrap", paths)] + [(p, [p]) for p in paths if p.startswith("run/")]
    g = store.ensemble_group(ensemble.key)
    g.attrs.update({"key": ensemble.key, "members": [r.id for r in members]})
    root = g.require_group("analysis")
    rows, stacked = [], None
    for path, reads in entries:
        want = {"signature": {**base, "inputs": _digest(members, reads)}, "increments": []}
        if is_current(root, path, want):
            rows.append({"name": path, "status": "skipped"})
            continue
        check_writer(store_path)  # a worker whose sweep lost the store's lease writes nothing more
        e = begin_entry(root, path, want)
        try:
            if path in ("summary", "bootstrap"):
                if stacked is None:
                    stacked = _stack([summary(r) for r in members])
                res = _with_stats(stacked) if path == "summary" else bootstrap_quantities(stacked)
            else:
                parts = [_named(r.analysis(path), entry_dims(r, path)) for r in members]
                res = _with_stats(_stack(parts), coords=("axial_strain", "orientation_deg", "histogram_edges_deg"))
            res["replicas"] = ((), len(members))
            complete_entry(e, res)
            rows.append({"name": path, "status": "complete"})
        except Exception as exc:  # one entry's failure fails it only
            import traceback

            fail_entry(e, traceback.format_exc())
            rows.append({"name": path, "status": "failed", "error": f"{type(exc).__name__}: {exc}"})
    return rows


def _named(entry: dict, dims: dict) -> dict:
    """{name: (dims, values)} of the numeric arrays and scalars of a read entry (its strings
    too, kept when every replica has the same)."""
    out: dict = {}
    for name, v in entry.items():
        if name in ("attrs", "frames"):
            continue
        if isinstance(v, str):
            out[name] = ((), v)
            continue
        a = np.asarray(v)
        if a.dtype.kind not in "fiub":
            continue
        out[name] = (tuple(dims.get(name, tuple(f"dim_{i}" for i in range(a.ndim)))), a.astype(float))
    return out


def evaluate_ensembles(store_path: str, keys=None) -> dict[str, list[dict]]:
    """:func:`evaluate_ensemble` for every ensemble of the store (or those of ``keys``)."""
    from gkin.store import open_store

    store = open_store(store_path, mode="r")
    out = {}
    for e in store.ensembles():
        if keys is None or e.key in keys:
            out[e.key] = evaluate_ensemble(store_path, e)
    return out


def interval_text(mean, lo, hi, fmt="{:.2f}") -> str:
    """'m [lo, hi]' (or 'm' when the interval is NaN)."""
    if lo is None or not (math.isfinite(lo) and math.isfinite(hi)):
        return fmt.format(mean)
    return f"{fmt.format(mean)} [{fmt.format(lo)}, {fmt.format(hi)}]"
