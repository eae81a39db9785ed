"""Are the contact-point curves converged with increment size? (built-in run analysis)

Eq. 1 is a statement about an infinitesimal increment; stored frames are finite apart, and
grains turn tens of degrees between them. ``increment_convergence`` computes the local normal
and shear strain of the contact points versus branch orientation (as Figs. 3, 6, 7) **per unit
axial strain** — each increment's bin means divided by its Δε_a, then averaged over the
increments — from increments of ``windows`` frames (default 1, 5 and 25: 0.02 %, 0.1 % and
0.5 % for a branch recording every 0.02 %), all over the same span of frames, for three forms of
the variable:

- ``exact``: eq. 1 with the exact finite rotations (:func:`gkin.analysis.variables.contact_point`);
- ``linear``: eq. 1 as printed, first order in the rotations;
- ``rate``: the rate form at each increment's first frame (velocities and spins), × its duration.

Its ``difference`` (form, window) is the relative RMS distance of each curve from the exact
curve at the finest window, over the bins with contacts and both components (normal, shear):
sqrt(Σ_b |m_b − m_b,ref|²) / sqrt(Σ_b |m_b,ref|²) — 0 when converged.
"""

from __future__ import annotations

import numpy as np

from gkin.analysis.distributions import bin_centres, orientation_distribution
from gkin.analysis.increment import from_run
from gkin.analysis.items import RunAnalysis
from gkin.analysis.plugins import hookimpl
from gkin.analysis.variables import contact_point, contact_point_linear, contact_point_rate, pair_keys

FORMS = {"exact": contact_point, "linear": contact_point_linear, "rate": contact_point_rate}


def _contact_pairs(inc):
    keys = np.unique(pair_keys(inc.contact_pairs(), inc.n))
    return np.column_stack([keys // inc.n, keys % inc.n])


def curves_per_unit_strain(run, window: int, span: int, bins: int = 36) -> dict[str, np.ndarray]:
    """For each form: (normal (bins,), shear (bins,)) per unit axial strain, averaged over the
    increments (a, a + window) tiling frames [0, span]."""
    ea = run.series("axial_strain")
    acc = {f: [np.zeros(bins), np.zeros(bins), np.zeros(bins)] for f in FORMS}  # Σ normal, Σ shear, n
    for a in range(0, span, window):
        inc = from_run(run, a, a + window)
        dea = float(ea[a + window] - ea[a])
        p = _contact_pairs(inc)
        if len(p) == 0 or dea == 0:
            continue
        l = inc.branches(p)
        for form, f in FORMS.items():
            d = orientation_distribution(l, f(inc, p), bins)
            ok = d["count"] > 0
            acc[form][0][ok] += d["normal_mean"][ok] / dea
            acc[form][1][ok] += d["shear_mean"][ok] / dea
            acc[form][2][ok] += 1
    out = {}
    for form, (sn, ss, n) in acc.items():
        with np.errstate(invalid="ignore", divide="ignore"):
            out[form] = (np.where(n > 0, sn / n, np.nan), np.where(n > 0, ss / n, np.nan))
    return out


def _distance(curve, ref) -> float:
    ok = np.isfinite(curve[0]) & np.isfinite(ref[0])
    if not ok.any():
        return float("nan")
    num = np.sum((curve[0][ok] - ref[0][ok]) ** 2 + (curve[1][ok] - ref[1][ok]) ** 2)
    den = np.sum(ref[0][ok] ** 2 + ref[1][ok] ** 2)
    return float(np.sqrt(num / den)) if den > 0 else float("nan")


def increment_convergence(run, windows=(1, 5, 25), bins: int = 36) -> dict:
    windows = sorted(int(w) for w in windows)
    n_inc = run.n_frames - 1
    fit = [w for w in windows if w <= n_inc]
    span = (n_inc // fit[-1]) * fit[-1] if fit else 0
    ea = run.series("axial_strain")
    W = len(windows)
    normal = np.full((len(FORMS), W, bins), np.nan)
    shear = np.full((len(FORMS), W, bins), np.nan)
    size = np.full(W, np.nan)
    for j, w in enumerate(windows):
        if w not in fit:
            continue
        size[j] = float(np.mean(ea[w:span + 1:w] - ea[0:span + 1 - w:w]))
        c = curves_per_unit_strain(run, w, span, bins)
        for i, form in enumerate(FORMS):
            normal[i, j], shear[i, j] = c[form]
    ref = (normal[0, 0], shear[0, 0])
    diff = np.array([[_distance((normal[i, j], shear[i, j]), ref) for j in range(W)] for i in range(len(FORMS))])
    return {"orientation_deg": (("bin",), bin_centres(bins)), "windows": (("window",), np.asarray(windows, np.int64)),
            "forms": ((), ",".join(FORMS)),  # the order of the 'form' axis
            "increment_strain": (("window",), size),
            "normal_per_strain": (("form", "window", "bin"), normal),
            "shear_per_strain": (("form", "window", "bin"), shear),
            "difference": (("form", "window"), diff),
            "span_frames": ((), np.int64(span))}


@hookimpl
def gkin_run_analyses():
    return [RunAnalysis("increment_convergence", increment_convergence, params={"windows": [1, 5, 25], "bins": 36},
                        doc="contact-point curves per unit axial strain at several increment sizes; "
                            "exact, first-order and rate forms of eq. 1")]
