"""From which distance do neighbour centres follow the continuum? Read from a run's stored
``distribution/…`` entries (what the figures draw and the report headlines; nothing recomputed
from the frames).

Every distribution entry holds, per increment and continuum *reference* (``boundary``: the
walls, the paper's; ``sample``: the affine fit of every centre; ``interior``: the same away from
the walls; :mod:`gkin.analysis.estimators`), the bin means of the local field and of the
reference's affine prediction over the same pairs. Here they are taken **per unit axial strain**
— each increment's bin means divided by its ΔH/H_a
(:func:`gkin.analysis.increment.increment_axial_strain`) — and averaged over the increments, as
Figs. 3, 6, 7 show them; the discrepancy D of the averaged curves is
:func:`gkin.analysis.distributions.discrepancy` (0: the continuum's field, 1: an error as large
as the field itself), of the normal component (the paper's criterion) or of both.

Distances: ``radius(c)`` entries are cumulative (every pair with r ≤ c D_m), ``shell(lo,hi)``
entries the pairs with lo D_m < r ≤ hi D_m (:mod:`gkin.analysis.neighbours`). The centres
*follow* the continuum from the smallest c whose discrepancy is at most ``THRESHOLD`` (10 % of
the continuum's field) and stays so at every larger c stored (:func:`follows_from`).
"""

from __future__ import annotations

import re

import numpy as np

from gkin.analysis.distributions import discrepancy
from gkin.analysis.increment import increment_axial_strain

THRESHOLD = 0.10
REFERENCE = "boundary"
_RADIUS = re.compile(r"radius\(c=([0-9.eE+-]+)\)")
_SHELL = re.compile(r"shell\(lo=([0-9.eE+-]+),hi=([0-9.eE+-]+)\)")


def distribution_entries(run) -> list[str]:
    """The complete distribution entries of a run: 'neighbours/variable' paths, sorted."""
    if "analysis/distribution" not in run.g:
        return []
    out = []
    for nd, sub in run.g["analysis/distribution"].groups():
        for var, e in sub.groups():
            if e.attrs.get("status") == "complete":
                out.append(f"{nd}/{var}")
    return sorted(out)


def _cache(run) -> dict:
    """What this module has read or computed of a run, kept on the run reader (a stored run's
    entries do not change while one reads them; a new reader starts empty)."""
    c = getattr(run, "_continuum_cache", None)
    if c is None:
        c = {}
        try:
            run._continuum_cache = c
        except AttributeError:  # a reader that takes no attribute: no cache
            pass
    return c


def entry(run, path):
    """A stored entry (``run.analysis``), or None when it is not stored; read once per reader."""
    c = _cache(run)
    if ("entry", path) not in c:
        from gkin.store.arrays import StoreError

        try:
            c[("entry", path)] = run.analysis(path)
        except (KeyError, StoreError):  # not stored
            c[("entry", path)] = None
    return c[("entry", path)]


def references(d) -> list[str]:
    """The continuum references of a distribution entry, in the order of its 'reference' axis."""
    refs = d.get("references")
    return str(refs).split(",") if refs else [REFERENCE]


def increment_strain(run, d) -> np.ndarray:
    """ΔH/H_a of each stored increment of an entry (its ``frames``)."""
    fr = np.asarray(d["frames"], dtype=np.int64)
    c = _cache(run)
    if "axial_strain" not in c:
        c["axial_strain"] = run.series("axial_strain")
    return increment_axial_strain(c["axial_strain"], fr[:, 0], fr[:, 1])


def _select(d, key, reference):
    v = np.asarray(d[key])
    if v.ndim == 3:  # (increment, reference, bin)
        refs = references(d)
        if reference not in refs:
            return None
        v = v[:, refs.index(reference)]
    elif reference != REFERENCE:  # an entry from before the references: the boundary's only
        return None
    return v


def mean_per_strain(run, d, key: str, reference: str | None = None, sel=None) -> np.ndarray | None:
    """The increment-averaged curve of an entry's (increment, [reference,] bin) array, each
    increment divided by its ΔH/H_a; ``sel`` a mask or indices of the increments (default all);
    None when the entry has no such reference."""
    v = np.asarray(d[key]) if reference is None else _select(d, key, reference)
    if v is None:
        return None
    dea = increment_strain(run, d)
    if sel is None:
        sel = np.ones(len(v), bool)
    v = v[sel] / dea[sel][:, None]
    if not len(v):
        return np.full(v.shape[1], np.nan)
    with np.errstate(invalid="ignore"):
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # an empty bin in every increment
            return np.nanmean(v, axis=0)


def curve_discrepancy(run, d, components=("normal", "shear"), reference: str = REFERENCE) -> float:
    """D of an entry's increment-averaged local curves from the reference's prediction over the
    same pairs (module docstring); NaN when the entry has no such reference."""
    pred = {c: mean_per_strain(run, d, f"uniform_{c}_mean", reference) for c in ("normal", "shear")}
    if pred["normal"] is None:
        return float("nan")
    local = {
        "count": np.asarray(d["local_count"]).sum(axis=0),
        "normal_mean": mean_per_strain(run, d, "local_normal_mean"),
        "shear_mean": mean_per_strain(run, d, "local_shear_mean"),
    }
    return discrepancy(local, pred, components)


def by_neighbours(
    run, components=("normal", "shear"), reference: str = REFERENCE, variable: str = "centres"
) -> dict[str, float]:
    """{neighbour definition: D} of every stored 'neighbours/``variable``' entry."""
    key = ("by_neighbours", tuple(components), reference, variable)
    c = _cache(run)
    if key in c:
        return dict(c[key])
    out = {}
    for combo in distribution_entries(run):
        nd, var = combo.split("/")
        if var != variable:
            continue
        d = entry(run, f"distribution/{combo}")
        if d is not None and "uniform_normal_mean" in d:
            out[nd] = curve_discrepancy(run, d, components, reference)
    c[key] = out
    return dict(out)


def versus_distance(
    run, components=("normal", "shear"), reference: str = REFERENCE, kind: str = "radius"
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(lo, hi, D) of the centres' ``radius(c)`` (cumulative: lo = 0, hi = c) or ``shell(lo,hi)``
    entries, in units of D_m, sorted by hi."""
    pts = []
    for nd, v in by_neighbours(run, components, reference).items():
        if kind == "radius" and (m := _RADIUS.fullmatch(nd)):
            pts.append((0.0, float(m.group(1)), v))
        elif kind == "shell" and (m := _SHELL.fullmatch(nd)):
            pts.append((float(m.group(1)), float(m.group(2)), v))
        elif kind not in ("radius", "shell"):
            raise ValueError(f"kind = {kind!r}: must be 'radius' or 'shell'")
    pts.sort(key=lambda p: p[1])
    return tuple(np.array([p[i] for p in pts]) for i in range(3))  # type: ignore[return-value]


def follows_from(hi, d, threshold: float = THRESHOLD) -> float | None:
    """The smallest distance ``hi`` from which every stored D is at most ``threshold`` (None:
    not within the distances stored)."""
    hi, d = np.asarray(hi, dtype=float), np.asarray(d, dtype=float)
    ok = np.isfinite(d)
    hi, d = hi[ok], d[ok]
    if not len(d):
        return None
    above = np.flatnonzero(d > threshold)
    if not len(above):
        return float(hi[0])
    k = above[-1] + 1
    return float(hi[k]) if k < len(hi) else None


def at(hi, d, c: float) -> float:
    """D at distance ``c`` (NaN when not stored)."""
    hi = np.asarray(hi, dtype=float)
    k = np.flatnonzero(np.isclose(hi, c))
    return float(np.asarray(d)[k[0]]) if len(k) else float("nan")


def shear_ratio(run, reference: str = "sample") -> np.ndarray | None:
    """ε_xy / (ΔH/H_a) of each increment of the stored ``estimator/<reference>`` entry: the
    shear the sample follows and the walls cannot see (None when not stored)."""
    d = entry(run, f"estimator/{reference}")
    if d is None or "strain" not in d:
        return None
    return np.asarray(d["strain"])[:, 0, 1] / increment_strain(run, d)


def references_of_run(run) -> list[str]:
    """The continuum references of a run's centres entries (those of its first stored one)."""
    for combo in distribution_entries(run):
        if combo.endswith("/centres"):
            d = entry(run, f"distribution/{combo}")
            if d is not None:
                return references(d)
    return []
