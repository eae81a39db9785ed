"""Whole-run statistics (built-in run analyses).

- ``rotation``: cumulative grain rotation since frame 0 (the start of compression), in degrees,
  not wrapped: mean |θ| versus axial strain (Fig. 5) — with the median |θ| and the number of
  grains past a full turn, since a few free-spinning grains (rattlers) can carry a large share
  of the mean — and the histogram of θ at a chosen axial
  strain (Fig. 4; default: the last frame) in 5° bins over [−180°, 180°] widened to cover every
  grain (a grain that turned 296° is in the 295–300° bin, not clipped into the last one).
  Per *population* (``POPULATIONS``), at every frame k over the window of frames 0…k: ``all``
  grains; ``never_rattler``, the grains that were not rattlers at any frame of the window (a
  rattler: fewer than 2 contacts, removed repeatedly, :func:`gkin.analysis.state.non_rattlers`;
  a free grain keeps its spin — rigid contacts dissipate nothing in rolling — so its θ grows
  with time, not with strain); ``interior``, the grains farther than 2 D_max from every wall at
  every frame of the window — the mean, median and 5 % trimmed mean (5 % of the grains cut at
  each end of the sorted |θ|) of |θ|, and the size of the population; and ``rattler_share``, the
  fraction of Σ|θ| carried by the grains that were rattlers at some frame of the window.
- ``sliding``: per frame and contact-normal orientation bin, the contact points sliding at the
  frame's step — one definition for both engines: the DEM's stored forces are the step's own, and
  a contact sliding is at the Coulomb limit (recomputed from them,
  :func:`gkin.core.mechanics.at_coulomb_limit`); contact dynamics stores mean forces over its
  averaging window, so its sliding contacts are those its solver found slipping at the frame's
  last step (the stored ``slipping``: at the limit and slipping) — their count (Fig. 8), the
  fraction of the bin's contacts, every contact per bin (the texture the counts follow), and
  overall; beside it ``at_limit``, the Coulomb test on the stored forces (for contact dynamics
  the contacts that slid the whole window the same way: about a tenth of those slipping).
- ``contact_changes``: between consecutive frames, the contacts lost and created **per grain
  pair** (a polygon pair passing from one contact point to two is neither), binned by the
  orientation of the pair's branch at the frame where the contact exists (lost: frame k, created:
  frame k + 1).
- ``volumetric``: ε_v = ln(A/A₀) and A/A₀ − 1 of the true area A = W·H between the walls
  (extension positive: dilatancy > 0) versus axial strain, and the dilatancy rate dε_v/dε_a over
  a stated window: the last ``window`` of axial strain (default 0.05) of a main run, the whole
  increment of a branch; dilatant when it is positive; and the same over each half of that
  window (a verdict that changes between the halves depends on the window, not only on the
  material).
"""

from __future__ import annotations

import numpy as np

from gkin.analysis.distributions import bin_centres, orientation
from gkin.analysis.items import RunAnalysis
from gkin.analysis.plugins import hookimpl
from gkin.analysis.state import non_rattlers, wall_contact_grains
from gkin.analysis.variables import pair_keys
from gkin.core.mechanics import at_coulomb_limit


def _bins(theta, bins):
    return np.minimum((theta / np.pi * bins).astype(np.int64), bins - 1)


def rotation_edges(rotation_deg, bin_deg: float = 5.0) -> np.ndarray:
    """Bin edges, multiples of bin_deg, over [−180°, 180°] or wider to cover every value."""
    r = np.asarray(rotation_deg, dtype=float)
    lo = min(-180.0, bin_deg * np.floor(r.min() / bin_deg)) if r.size else -180.0
    hi = max(180.0, bin_deg * (np.floor(r.max() / bin_deg) + 1)) if r.size else 180.0
    return np.linspace(lo, hi, int(round((hi - lo) / bin_deg)) + 1)


POPULATIONS = ("all", "never_rattler", "interior")
TRIM = 0.05  # the trimmed mean's cut at each end
INTERIOR_MARGIN = 2.0  # × D_max from every wall (as the ``interior`` reference)


def trimmed_mean(values, cut: float = TRIM) -> float:
    """The mean of ``values`` after removing the ``cut`` fraction at each end of their sorted
    order (scipy.stats.trim_mean); NaN when empty."""
    v = np.asarray(values, dtype=float)
    from scipy.stats import trim_mean  # (scipy.stats takes 0.5 s to import: every command paid it)

    return float(trim_mean(v, cut)) if v.size else float("nan")


def population_masks(run) -> dict[str, np.ndarray]:
    """{population: (frames, N) mask} of the grains in each population over the window 0…k of
    every frame k (module docstring): never a rattler / always away from the walls so far."""
    n, F = run.n_grains, run.n_frames
    r = run.grains()["radius"]
    margin = INTERIOR_MARGIN * 2.0 * float(np.max(r))
    rattler = np.zeros((F, n), bool)
    near_wall = np.zeros((F, n), bool)
    for k in range(F):  # per frame, vectorised within it
        c = run.contacts(k)
        pairs = np.unique(np.sort(np.asarray(c["pair"], dtype=np.int64).reshape(-1, 2), axis=1), axis=0)
        rattler[k] = ~non_rattlers(pairs, wall_contact_grains(run.wall_contacts(k)), n)
        fr = run.frame(k)
        x, w = fr["position"], fr["walls"]
        near_wall[k] = ~(
            (x[:, 0] - w[0] > margin)
            & (w[1] - x[:, 0] > margin)
            & (x[:, 1] - w[2] > margin)
            & (w[3] - x[:, 1] > margin)
        )
    ever_rattler = np.logical_or.accumulate(rattler, axis=0)
    ever_near = np.logical_or.accumulate(near_wall, axis=0)
    return {
        "all": np.ones((F, n), bool),
        "never_rattler": ~ever_rattler,
        "interior": ~ever_near,
        "ever_rattler": ever_rattler,
    }


def rotation_statistics(run, at_strain: float | None = None, bin_deg: float = 5.0) -> dict:
    rot = run.series("rotation")
    rel = np.degrees(rot - rot[0])
    ea = run.series("axial_strain")
    k = len(ea) - 1 if at_strain is None else int(np.argmin(np.abs(ea - at_strain)))
    edges = rotation_edges(rel[k], bin_deg)
    hist, _ = np.histogram(rel[k], bins=edges)
    absr = np.abs(rel)
    masks = population_masks(run)
    P, F = len(POPULATIONS), len(ea)
    mean, median, trimmed = (np.full((P, F), np.nan) for _ in range(3))
    size = np.zeros((P, F), np.int64)
    for i, pop in enumerate(POPULATIONS):
        m = masks[pop]
        size[i] = m.sum(axis=1)
        for f in range(F):  # per frame: a sort of N values
            v = absr[f, m[f]]
            if v.size:
                mean[i, f], median[i, f], trimmed[i, f] = v.mean(), np.median(v), trimmed_mean(v)
    total = absr.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        share = np.where(total > 0, (absr * masks["ever_rattler"]).sum(axis=1) / total, np.nan)
    return {
        "populations": ((), ",".join(POPULATIONS)),  # the order of the 'population' axis
        "population_size": (("population", "frame"), size),
        "mean_abs_deg": (("population", "frame"), mean),
        "median_abs_deg": (("population", "frame"), median),
        "trimmed_mean_abs_deg": (("population", "frame"), trimmed),
        "rattler_share": (("frame",), share),
        "ever_rattler_fraction": (("frame",), masks["ever_rattler"].mean(axis=1)),
        "axial_strain": (("frame",), ea),
        "mean_abs_rotation_deg": (("frame",), np.mean(np.abs(rel), axis=1)),
        "median_abs_rotation_deg": (("frame",), np.median(np.abs(rel), axis=1)),
        "grains_beyond_360_deg": (("frame",), np.count_nonzero(np.abs(rel) > 360.0, axis=1)),
        "histogram_edges_deg": (("edge",), edges),
        "histogram": (("bin",), hist),
        "histogram_frame": ((), np.int64(k)),
    }


def sliding_definition(run) -> str:
    """What ``sliding`` counts for this run (the module docstring), in words for a figure."""
    if run.params.get("engine") == "cd":
        return "slipping at the frame's last step (the solver's status; stored forces are window means)"
    return "at the Coulomb limit at the frame's step (its stored forces)"


def sliding_statistics(run, bins: int = 36) -> dict:
    """Per frame and contact-normal orientation bin: the contacts, the sliding ones at the
    frame's step (the module docstring: the DEM's Coulomb test on its stored forces, contact
    dynamics' slipping flag), their fraction, and overall; the Coulomb test on the stored
    forces (``at_limit``) and the stored ``slipping`` flags apart."""
    n = run.n_frames
    mu = float(run.params["contact"]["friction"])
    cd = run.params.get("engine") == "cd"
    frac = np.full((n, bins), np.nan)
    count, sliding, at_limit, slipping = (np.zeros((n, bins)) for _ in range(4))
    overall = np.full(n, np.nan)
    for k in range(n):  # per frame: vectorised within the frame
        c = run.contacts(k)
        idx = _bins(orientation(c["normal"]), bins)
        limit = at_coulomb_limit(c["fn"], c["ft"], mu, c["bonded"]).astype(float)
        slip = c["slipping"].astype(float) if "slipping" in c else np.zeros(len(idx))
        now = slip if cd else limit
        count[k] = np.bincount(idx, minlength=bins)
        sliding[k] = np.bincount(idx, weights=now, minlength=bins)
        at_limit[k] = np.bincount(idx, weights=limit, minlength=bins)
        slipping[k] = np.bincount(idx, weights=slip, minlength=bins)
        with np.errstate(invalid="ignore", divide="ignore"):
            frac[k] = np.where(count[k] > 0, sliding[k] / count[k], np.nan)
        if len(now):
            overall[k] = now.mean()
    return {
        "orientation_deg": (("bin",), bin_centres(bins)),
        "axial_strain": (("frame",), run.series("axial_strain")),
        "sliding": (("frame", "bin"), sliding),
        "at_limit": (("frame", "bin"), at_limit),
        "slipping": (("frame", "bin"), slipping),
        "sliding_fraction": (("frame", "bin"), frac),
        "contacts": (("frame", "bin"), count),
        "sliding_fraction_all": (("frame",), overall),
        "definition": ((), sliding_definition(run)),
    }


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

    none = np.zeros(0, np.int64)  # (no frame: the loop below does not run)
    prev, prev_bin = pairs_of(0) if F else (none, none)
    for k in range(1, F):
        cur, cur_bin = pairs_of(k)
        lost[k - 1] = np.bincount(prev_bin[~np.isin(prev, cur)], minlength=bins)
        created[k - 1] = np.bincount(cur_bin[~np.isin(cur, prev)], minlength=bins)
        present[k - 1] = np.bincount(prev_bin, minlength=bins)
        prev, prev_bin = cur, cur_bin
    return {
        "orientation_deg": (("bin",), bin_centres(bins)),
        "lost": (("increment", "bin"), lost),
        "created": (("increment", "bin"), created),
        "contacts": (("increment", "bin"), present),
    }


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
    end = len(ea) - 1

    def rate(a, b):  # Δε_v / ln(H_a/H_b), ε_a = (H₀ − H)/H₀
        span = float(np.log((1.0 - ea[a]) / (1.0 - ea[b])))
        return float((ev[b] - ev[a]) / span) if span != 0 else 0.0

    slope = rate(start, end)
    mid = start + (end - start) // 2  # the window's halves (frames between them: the verdict's dependence)
    halves = [(start, mid), (mid, end)] if end - start >= 2 else [(start, end), (start, end)]
    return {
        "axial_strain": (("frame",), ea),
        "volumetric_strain": (("frame",), ev),
        "area_change": (("frame",), area / area[0] - 1.0),
        "dilatancy_rate": ((), np.float64(slope)),
        "dilatant": ((), np.bool_(slope > 0)),
        "dilatancy_from_strain": ((), np.float64(ea[start])),
        "dilatancy_to_strain": ((), np.float64(ea[-1])),
        "volumetric_change": ((), np.float64(ev[-1] - ev[start])),
        "half_from_strain": (("half",), np.array([ea[a] for a, _ in halves])),
        "half_to_strain": (("half",), np.array([ea[b] for _, b in halves])),
        "half_dilatancy_rate": (("half",), np.array([rate(a, b) for a, b in halves])),
        "half_volumetric_change": (("half",), np.array([ev[b] - ev[a] for a, b in halves])),
    }


@hookimpl
def gkin_run_analyses():
    return [
        RunAnalysis(
            "rotation",
            rotation_statistics,
            params={"bin_deg": 5.0},
            version="4",  # 4: populations
            doc="mean |rotation| vs axial strain, rotation histogram (Figs. 4–5)",
        ),
        RunAnalysis(
            "sliding",
            sliding_statistics,
            params={"bins": 36},
            version="3",  # 3: CD's per step
            doc="contacts sliding at the frame's step by orientation: count (Fig. 8), fraction, all contacts",
        ),
        RunAnalysis(
            "contact_changes",
            contact_changes,
            params={"bins": 36},
            version="2",
            doc="grain pairs whose contact is lost or created between frames, by branch orientation",
        ),
        RunAnalysis(
            "volumetric",
            volumetric_statistics,
            params={"window": 0.05},
            version="6",  # 6: halves; 5: log Δε_a
            doc="true-area volumetric strain vs axial strain; dilatant or contractant",
        ),
    ]
