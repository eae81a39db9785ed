"""Are the contact-point curves converged with increment size? (built-in run analysis)

Eq. 1 is a statement about an infinitesimal increment; stored frames are finite apart, and
grains turn tens of degrees between them. ``increment_convergence`` computes the local normal
and shear strain of the contact points versus branch orientation (as Figs. 3, 6, 7) **per unit
axial strain** — each increment's bin means divided by its axial strain ΔH/H_a
(:func:`gkin.analysis.increment.increment_axial_strain`), then averaged over the
increments — from increments of ``windows`` frames (default 1, 5 and 25: 0.02 %, 0.1 % and
0.5 % for a branch recording every 0.02 %), all over the same span of frames (a multiple of
every window measured: :func:`covered_span`), for three forms of the variable:

- ``exact``: eq. 1 with the exact finite rotations (:func:`gkin.analysis.variables.contact_point`);
- ``linear``: eq. 1 as printed, first order in the rotations;
- ``rate``: the rate form at each increment's first frame (velocities and spins), × its duration.

Per form, ``difference_normal`` and ``difference_shear`` (form, window) are the RMS distance
over the bins of its curve at each window from its own curve at the finest window, divided by
the RMS of the continuum's curve of that component (the boundary strain per unit ΔH/H_a,
``continuum_normal``, ``continuum_shear``: a contact-point normal curve near 0 is compared with
the scale of the strain field, not with itself) — 0 when converged; ``form_gap_normal`` and
``form_gap_shear`` (form,) the same distance of each form from the exact one at the finest
window. Both forms of eq. 1 have the same limit; they differ by terms of second order in the
rotations, which per unit strain vanish as the increment does — how fast is what this measures.
"""

from __future__ import annotations

import math

import numpy as np

from gkin.analysis.distributions import (
    bin_centres,
    continuum_curves,
    orientation_distribution,
)
from gkin.analysis.estimators import boundary
from gkin.analysis.increment import from_run, increment_axial_strain
from gkin.analysis.items import RunAnalysis
from gkin.analysis.neighbours import canonical_pairs
from gkin.analysis.plugins import hookimpl
from gkin.analysis.variables import (
    contact_point,
    contact_point_linear,
    contact_point_rate,
)

FORMS = {"exact": contact_point, "linear": contact_point_linear, "rate": contact_point_rate}


def curves_per_unit_strain(run, window: int, span: int, bins: int = 36) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """For each form, and for the continuum (key ``"continuum"``): (normal (bins,), shear
    (bins,)) per unit axial strain, averaged over the increments (a, a + window) tiling frames
    [0, span]."""
    ea = run.series("axial_strain")
    acc = {f: [np.zeros(bins), np.zeros(bins), np.zeros(bins)] for f in (*FORMS, "continuum")}  # Σ normal, Σ shear, n
    for a in range(0, span, window):
        inc = from_run(run, a, a + window)
        dea = float(increment_axial_strain(ea, a, a + window))  # ΔH/H_a, as the figures
        p = canonical_pairs(inc.contact_pairs())
        if len(p) == 0 or dea == 0:
            continue
        l = inc.branches(p)
        c = continuum_curves(boundary(inc), bins)
        acc["continuum"][0] += c["normal"] / dea
        acc["continuum"][1] += c["shear"] / dea
        acc["continuum"][2] += 1
        for form, f in FORMS.items():
            d = orientation_distribution(l, f(inc, p), bins)
            ok = d["count"] > 0
            acc[form][0][ok] += d["normal_mean"][ok] / dea
            acc[form][1][ok] += d["shear_mean"][ok] / dea
            acc[form][2][ok] += 1
    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for form, (sn, ss, n) in acc.items():
        with np.errstate(invalid="ignore", divide="ignore"):
            out[form] = (np.where(n > 0, sn / n, np.nan), np.where(n > 0, ss / n, np.nan))
    return out


def _rms_distance(a, b, scale) -> float:
    ok = np.isfinite(a) & np.isfinite(b)
    den = np.sqrt(np.mean(scale**2)) if np.all(np.isfinite(scale)) else np.nan
    return float(np.sqrt(np.mean((a[ok] - b[ok]) ** 2)) / den) if ok.any() and den > 0 else float("nan")


def covered_span(windows, n_inc: int) -> tuple[list[int], int]:
    """(the windows measured, the span of frames they all tile): the smallest windows whose least
    common multiple L fits in the run's ``n_inc`` increments, over the largest multiple of L —
    the same frames [0, span] for every window (for nested windows, 1, 5, 25, the largest's)."""
    fit = [w for w in sorted(windows) if w <= n_inc]
    while fit and math.lcm(*fit) > n_inc:
        fit.pop()
    return fit, ((n_inc // math.lcm(*fit)) * math.lcm(*fit) if fit else 0)


def increment_convergence(run, windows=(1, 5, 25), bins: int = 36) -> dict:
    windows = sorted(int(w) for w in windows)
    if not windows or windows[0] < 1:
        raise ValueError(f"windows = {windows!r}: must be one or more whole numbers of frames, each ≥ 1")
    n_inc = run.n_frames - 1
    fit, span = covered_span(windows, n_inc)
    ea = run.series("axial_strain")
    W = len(windows)
    normal = np.full((len(FORMS), W, bins), np.nan)
    shear = np.full((len(FORMS), W, bins), np.nan)
    size = np.full(W, np.nan)
    cont = np.full((2, bins), np.nan)
    for j, w in enumerate(windows):
        if w not in fit:
            continue
        size[j] = float(np.mean(ea[w : span + 1 : w] - ea[0 : span + 1 - w : w]))
        c = curves_per_unit_strain(run, w, span, bins)
        for i, form in enumerate(FORMS):
            normal[i, j], shear[i, j] = c[form]
        if j == 0:
            cont = np.asarray(c["continuum"])
    F = range(len(FORMS))
    diff_n = np.array([[_rms_distance(normal[i, j], normal[i, 0], cont[0]) for j in range(W)] for i in F])
    diff_s = np.array([[_rms_distance(shear[i, j], shear[i, 0], cont[1]) for j in range(W)] for i in F])
    gap_n = np.array([_rms_distance(normal[i, 0], normal[0, 0], cont[0]) for i in F])
    gap_s = np.array([_rms_distance(shear[i, 0], shear[0, 0], cont[1]) for i in F])
    return {
        "orientation_deg": (("bin",), bin_centres(bins)),
        "windows": (("window",), np.asarray(windows, np.int64)),
        "forms": ((), ",".join(FORMS)),  # the order of the 'form' axis
        "increment_strain": (("window",), size),
        "normal_per_strain": (("form", "window", "bin"), normal),
        "shear_per_strain": (("form", "window", "bin"), shear),
        "difference_normal": (("form", "window"), diff_n),
        "difference_shear": (("form", "window"), diff_s),
        "form_gap_normal": (("form",), gap_n),
        "form_gap_shear": (("form",), gap_s),
        "continuum_normal": (("bin",), cont[0]),
        "continuum_shear": (("bin",), cont[1]),
        "span_frames": ((), np.int64(span)),
    }


@hookimpl
def gkin_run_analyses():
    return [
        RunAnalysis(
            "increment_convergence",
            increment_convergence,
            params={"windows": [1, 5, 25], "bins": 36},
            version="5",  # 5: per unit ΔH/H_a; 4: windows that do not nest tile one span
            doc="contact-point curves per unit axial strain at several increment sizes; "
            "exact, first-order and rate forms of eq. 1",
        )
    ]
