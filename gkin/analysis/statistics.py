"""Whole-run statistics (built-in run analyses).

- ``rotation``: cumulative grain rotation since frame 0 (the start of compression), in degrees,
  not wrapped: mean |θ| versus axial strain (Fig. 5) — with the median |θ| and the number of
  grains past a full turn, since a few free-spinning grains (rattlers) can carry a large share
  of the mean — and the histogram of θ at a chosen axial
  strain (Fig. 4; default: the last frame) in 5° bins over [−180°, 180°] widened to cover every
  grain (a grain that turned 296° is in the 295–300° bin, not clipped into the last one).
- ``sliding``: per frame, the contact points at the Coulomb limit (recomputed from the stored
  forces) per contact-normal orientation bin: their count (Fig. 8) and fraction, and overall.
- ``contact_changes``: between consecutive frames, the contacts lost and created **per grain
  pair** (a polygon pair passing from one contact point to two is neither), binned by the
  orientation of the pair's branch at the frame where the contact exists (lost: frame k, created:
  frame k + 1).
- ``volumetric``: ε_v = ln(A/A₀) and A/A₀ − 1 of the true area A = W·H between the walls
  (extension positive: dilatancy > 0) versus axial strain, and the dilatancy rate dε_v/dε_a over
  a stated window: the last ``window`` of axial strain (default 0.05) of a main run, the whole
  increment of a branch; dilatant when it is positive.
"""

from __future__ import annotations

import numpy as np

from gkin.analysis.distributions import bin_centres, orientation
from gkin.analysis.items import RunAnalysis
from gkin.analysis.plugins import hookimpl
from gkin.analysis.variables import pair_keys
from gkin.mechanics import at_coulomb_limit


def _bins(theta, bins):
    return np.minimum((theta / np.pi * bins).astype(np.int64), bins - 1)


def rotation_edges(rotation_deg, bin_deg: float = 5.0) -> np.ndarray:
    """Bin edges, multiples of bin_deg, over [−180°, 180°] or wider to cover every value."""
    r = np.asarray(rotation_deg, dtype=float)
    lo = min(-180.0, bin_deg * np.floor(r.min() / bin_deg)) if r.size else -180.0
    hi = max(180.0, bin_deg * (np.floor(r.max() / bin_deg) + 1)) if r.size else 180.0
    return np.linspace(lo, hi, int(round((hi - lo) / bin_deg)) + 1)


def rotation_statistics(run, at_strain: float | None = None, bin_deg: float = 5.0) -> dict:
    rot = run.series("rotation")
    rel = np.degrees(rot - rot[0])
    ea = run.series("axial_strain")
    k = len(ea) - 1 if at_strain is None else int(np.argmin(np.abs(ea - at_strain)))
    edges = rotation_edges(rel[k], bin_deg)
    hist, _ = np.histogram(rel[k], bins=edges)
    return {
        "axial_strain": (("frame",), ea),
        "mean_abs_rotation_deg": (("frame",), np.mean(np.abs(rel), axis=1)),
        "median_abs_rotation_deg": (("frame",), np.median(np.abs(rel), axis=1)),
        "grains_beyond_360_deg": (("frame",), np.count_nonzero(np.abs(rel) > 360.0, axis=1)),
        "histogram_edges_deg": (("edge",), edges),
        "histogram": (("bin",), hist),
        "histogram_frame": ((), np.int64(k)),
    }


def sliding_statistics(run, bins: int = 36) -> dict:
    """Per frame and contact-normal orientation bin: the contacts, the sliding ones (at the
    Coulomb limit, recomputed from the stored f_n, f_t and the run's μ:
    :func:`gkin.mechanics.at_coulomb_limit`), their fraction; and overall. Contact dynamics'
    ``slipping`` contacts (at the limit and slipping) are counted apart where stored."""
    n = run.n_frames
    mu = float(run.params["contact"]["friction"])
    frac = np.full((n, bins), np.nan)
    count = np.zeros((n, bins))
    sliding = np.zeros((n, bins))
    slipping = np.zeros((n, bins))
    overall = np.full(n, np.nan)
    for k in range(n):  # per frame: vectorised within the frame
        c = run.contacts(k)
        idx = _bins(orientation(c["normal"]), bins)
        at_limit = at_coulomb_limit(c["fn"], c["ft"], mu, c["bonded"]).astype(float)
        count[k] = np.bincount(idx, minlength=bins)
        sliding[k] = np.bincount(idx, weights=at_limit, minlength=bins)
        if "slipping" in c:
            slipping[k] = np.bincount(idx, weights=c["slipping"].astype(float), minlength=bins)
        with np.errstate(invalid="ignore", divide="ignore"):
            frac[k] = np.where(count[k] > 0, sliding[k] / count[k], np.nan)
        if len(at_limit):
            overall[k] = at_limit.mean()
    return {"orientation_deg": (("bin",), bin_centres(bins)), "axial_strain": (("frame",), run.series("axial_strain")),
            "sliding": (("frame", "bin"), sliding), "slipping": (("frame", "bin"), slipping),
            "sliding_fraction": (("frame", "bin"), frac), "contacts": (("frame", "bin"), count),
            "sliding_fraction_all": (("frame",), overall)}


def contact_changes(run, bins: int = 36) -> dict:
    """Per increment (k, k+1) and branch-orientation bin: grain pairs in contact at k and not at
    k + 1 (lost, binned at k), at k + 1 and not at k (created, binned at k + 1); and the pairs in
    contact at k (``contacts``), the denominator of a rate."""
    n = run.n_grains
    F = run.n_frames
    lost = np.zeros((max(F - 1, 0), bins))
    created = np.zeros((max(F - 1, 0), bins))
    present = np.zeros((max(F - 1, 0), bins))

    def pairs_of(k):
        keys = np.unique(pair_keys(run.contacts(k)["pair"], n))
        x = run.frame(k)["position"]
        l = x[keys % n] - x[keys // n]
        return keys, _bins(orientation(l), bins)

    prev, prev_bin = pairs_of(0) if F else (None, None)
    for k in range(1, F):
        cur, cur_bin = pairs_of(k)
        lost[k - 1] = np.bincount(prev_bin[~np.isin(prev, cur)], minlength=bins)
        created[k - 1] = np.bincount(cur_bin[~np.isin(cur, prev)], minlength=bins)
        present[k - 1] = np.bincount(prev_bin, minlength=bins)
        prev, prev_bin = cur, cur_bin
    return {"orientation_deg": (("bin",), bin_centres(bins)), "lost": (("increment", "bin"), lost),
            "created": (("increment", "bin"), created), "contacts": (("increment", "bin"), present)}


def volumetric_statistics(run, window: float = 0.05) -> dict:
    """ε_v = ln(A/A₀), A = W·H the true area between the walls (extension positive: dilatancy
    > 0; finite strain, not the trace of the engineering strains), and A/A₀ − 1, versus axial
    strain; the dilatancy rate Δε_v/Δε_a from the frame nearest ε_a,end − ``window`` to the last
    one (a branch: over its whole increment, the paper's "for the strain increment analysed"),
    both logarithmic — Δε_a = ln(H_start/H_end), as ε_v is — so that their ratio is a finite-strain
    one (over the engineering Δε_a of the last 5 % of a test to 20 % it was 1.2× too large), and
    the change of ε_v over that window."""
    w = run.series("walls")
    area = (w[:, 1] - w[:, 0]) * (w[:, 3] - w[:, 2])
    ev = np.log(area / area[0])
    ea = run.series("axial_strain")
    start = 0 if run.params.get("branch") else int(np.argmin(np.abs(ea - (ea[-1] - window))))
    span = float(np.log((1.0 - ea[start]) / (1.0 - ea[-1])))  # ln(H_start/H_end), ε_a = (H₀ − H)/H₀
    slope = float((ev[-1] - ev[start]) / span) if span != 0 else 0.0
    return {"axial_strain": (("frame",), ea), "volumetric_strain": (("frame",), ev),
            "area_change": (("frame",), area / area[0] - 1.0),
            "dilatancy_rate": ((), np.float64(slope)), "dilatant": ((), np.bool_(slope > 0)),
            "dilatancy_from_strain": ((), np.float64(ea[start])), "dilatancy_to_strain": ((), np.float64(ea[-1])),
            "volumetric_change": ((), np.float64(ev[-1] - ev[start]))}


@hookimpl
def gkin_run_analyses():
    return [
        RunAnalysis("rotation", rotation_statistics, params={"bin_deg": 5.0}, version="3",
                    doc="mean |rotation| vs axial strain, rotation histogram (Figs. 4–5)"),
        RunAnalysis("sliding", sliding_statistics, params={"bins": 36}, version="2",
                    doc="sliding contacts (Coulomb limit) by orientation: count (Fig. 8) and fraction"),
        RunAnalysis("contact_changes", contact_changes, params={"bins": 36}, version="2",
                    doc="grain pairs whose contact is lost or created between frames, by branch orientation"),
        RunAnalysis("volumetric", volumetric_statistics, params={"window": 0.05}, version="5",  # 5: log Δε_a
                    doc="true-area volumetric strain vs axial strain; dilatant or contractant"),
    ]
