"""Whole-run statistics (built-in run analyses).

- ``rotation``: cumulative grain rotation since frame 0 (the start of compression):
  mean |θ| (degrees) versus axial strain (Fig. 5) and the histogram of θ at a chosen axial
  strain (Fig. 4; default: the last frame), 5° bins on [−180°, 180°].
- ``sliding``: per frame, the contacts at the Coulomb limit (recomputed from the stored forces)
  per contact-normal orientation bin: their count (Fig. 8) and fraction, and overall.
- ``contact_changes``: between consecutive frames, the contacts lost and created, by the
  orientation of their branch (at the frame where they exist), per bin.
- ``volumetric``: ε_v = ln(A/A₀) of the true area between the walls (extension positive:
  dilatancy > 0) versus axial strain, and whether the run ends dilatant (dε_v/dε_a > 0 over the
  last quarter; a branch: over its whole increment) or contractant.
"""

from __future__ import annotations

import numpy as np

from gkin.analysis.distributions import bin_centres, orientation
from gkin.analysis.items import RunAnalysis
from gkin.analysis.plugins import hookimpl
from gkin.mechanics import at_coulomb_limit


def _bins(theta, bins):
    return np.minimum((theta / np.pi * bins).astype(np.int64), bins - 1)


def rotation_statistics(run, at_strain: float | None = None, bin_deg: float = 5.0) -> dict:
    rot = run.series("rotation")
    rel = np.degrees(rot - rot[0])
    ea = run.series("axial_strain")
    k = len(ea) - 1 if at_strain is None else int(np.argmin(np.abs(ea - at_strain)))
    edges = np.arange(-180.0, 180.0 + bin_deg, bin_deg)
    hist, _ = np.histogram(np.clip(rel[k], -180, 180), bins=edges)
    return {
        "axial_strain": (("frame",), ea),
        "mean_abs_rotation_deg": (("frame",), np.mean(np.abs(rel), axis=1)),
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


def _keys(pair, n):
    p = np.sort(np.asarray(pair, dtype=np.int64), axis=1)
    return p[:, 0] * n + p[:, 1]


def contact_changes(run, bins: int = 36) -> dict:
    n = run.n_grains
    F = run.n_frames
    lost = np.zeros((max(F - 1, 0), bins))
    created = np.zeros((max(F - 1, 0), bins))
    prev = run.contacts(0)
    for k in range(1, F):
        cur = run.contacts(k)
        ka, kb = _keys(prev["pair"], n), _keys(cur["pair"], n)
        gone = ~np.isin(ka, kb)
        new = ~np.isin(kb, ka)
        lost[k - 1] = np.bincount(_bins(orientation(prev["normal"][gone]), bins), minlength=bins)
        created[k - 1] = np.bincount(_bins(orientation(cur["normal"][new]), bins), minlength=bins)
        prev = cur
    return {"orientation_deg": (("bin",), bin_centres(bins)), "lost": (("increment", "bin"), lost),
            "created": (("increment", "bin"), created)}


def volumetric_statistics(run) -> dict:
    """ε_v = ln(A/A₀), A = W·H the true area between the walls (extension positive: dilatancy
    > 0; finite strain, not the trace of the engineering strains), versus axial strain, and
    whether the run ends dilatant: dε_v/dε_a > 0 over the last quarter of its frames — over the
    whole increment for a branch (the paper's "for the strain increment analysed")."""
    w = run.series("walls")
    area = (w[:, 1] - w[:, 0]) * (w[:, 3] - w[:, 2])
    ev = np.log(area / area[0])
    ea = run.series("axial_strain")
    q = len(ea) - 1 if run.params.get("branch") else max(len(ea) // 4, 1)
    slope = float((ev[-1] - ev[-1 - q]) / (ea[-1] - ea[-1 - q])) if 0 < q < len(ea) and ea[-1] != ea[-1 - q] else 0.0
    return {"axial_strain": (("frame",), ea), "volumetric_strain": (("frame",), ev),
            "dilatancy_rate": ((), np.float64(slope)), "dilatant": ((), np.bool_(slope > 0)),
            "dilatancy_from_strain": ((), np.float64(ea[-1 - q] if 0 < q < len(ea) else ea[0]))}


@hookimpl
def gkin_run_analyses():
    return [
        RunAnalysis("rotation", rotation_statistics, params={"bin_deg": 5.0},
                    doc="mean |rotation| vs axial strain, rotation histogram (Figs. 4–5)"),
        RunAnalysis("sliding", sliding_statistics, params={"bins": 36}, version="2",
                    doc="sliding contacts (Coulomb limit) by orientation: count (Fig. 8) and fraction"),
        RunAnalysis("contact_changes", contact_changes, params={"bins": 36},
                    doc="contacts lost and created by orientation between frames"),
        RunAnalysis("volumetric", volumetric_statistics, version="3",
                    doc="true-area volumetric strain vs axial strain; dilatant or contractant"),
    ]
