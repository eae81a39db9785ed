"""The state of the sample at every stored frame (the built-in run analysis ``state``).

What a PFC2D or LMGC90 user checks before reading any result, computed from the stored arrays
only (positions, rotations, grain shapes, walls, contacts; nothing the engine reported is
trusted):

- ``solid_fraction`` φ = Σ A_p / (W H), A_p the grains' true areas (π R², or the polygon's own),
  W, H the distances between the walls; ``aspect_ratio`` H/W.
- ``coordination`` Z = 2 M / N, M the grain pairs in contact (a polygon pair touching edge to
  edge counts once); ``coordination_no_rattlers`` Z* = 2 M* / N* without the rattlers: grains with
  fewer than 2 contacts (grains or walls), removed repeatedly (a removal can make new ones);
  ``rattler_fraction`` = 1 − N*/N. The pairs are the stored contacts: the DEM's overlapping
  pairs; contact dynamics' pairs with a positive mean normal impulse over the frame's averaging
  window, some of them up to the alert distance apart at the frame's configuration;
  ``coordination_touching`` counts only the pairs whose gap is below ``TOUCH_GAP`` = 1e-3 d
  (the two agree for the DEM).
- ``fabric_anisotropy`` a = 2 |⟨e^{2iθ}⟩| over the contact normals θ of the pairs, and its
  direction ``fabric_direction_deg`` = ½ arg⟨e^{2iθ}⟩ in [0°, 180°) from the x axis (90°: the
  axial direction); for a density of normals (1/π)(1 + a cos 2(θ − θ_a)).
- ``fabric_order_6`` |⟨e^{6iθ}⟩| over the same normals: their 6-fold texture, the trace a
  partly crystalline packing of disks leaves in every orientation histogram (≈ 1/√M for M random
  normals, about 0.02 for a few thousand; 1 for a perfect triangular lattice's normals).
- ``long_axis_anisotropy`` |⟨e^{2iφ}⟩| over the grains' long axes φ (polygons; NaN for disks)
  and ``long_axis_direction_deg``.
- ``hexatic_order`` ⟨|ψ₆|⟩ over the grains, ψ₆ = (1/n) Σ_k e^{6iθ_k} over each grain's Delaunay
  neighbours (edges longer than 2 (R_i + R_j), the hull's slivers, left out); about 1 in a
  triangular crystal, ~0.3–0.5 in a random packing (disks; NaN when the sample has polygons).
- ``inertial_number`` I = ε̇ d √(ρ/p): ε̇ = |v_top − v_bottom| / H the axial strain rate from the
  walls' stored velocities, d the mean diameter (d_min + d_max)/2, ρ the grain density, p the
  mean stress (σ₁ + σ₃)/2 of the walls (compressive): GDR MiDi's pressure, which grows with the
  deviator. The value stored with each run (``attrs["loading"]``) is the loading's, set before
  the test: the same with σ₃ for p (√((σ₁+σ₃)/(2σ₃)) larger: 1.4× at σ₁/σ₃ = 3).
- ``mean_velocity``, ``rms_spin``: the grains' mass-mean velocity |Σ m v|/Σ m and rms spin × radius
  sqrt(⟨(ω R)²⟩) (:func:`gkin.core.mechanics.rest_measures`, lab frame) over the loading's wall speed
  ``compression.velocity``: at frame 0 whether the sample starts at rest (the preparation holds
  them below 1 % and 5 %); while compressing, the affine flow adds about ½ to the first (bottom
  wall fixed, top wall at the loading speed).
- ``mean_gap``, ``worst_gap``: mean and least signed gap of the contact pairs at the stored
  configuration, divided by the mean diameter (:func:`gkin.core.geometry.pair_gaps`: exact for disks,
  separating axes for polygons; negative is overlap: the DEM's soft overlap, the contact
  dynamics' interpenetration).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import Delaunay

from gkin.analysis.items import RunAnalysis
from gkin.analysis.plugins import hookimpl
from gkin.core import geometry
from gkin.core.mechanics import rest_measures

TOUCH_GAP = 1e-3  # × the mean diameter: a stored contact whose grains touch
QUANTITIES = (
    "solid_fraction",
    "aspect_ratio",
    "coordination",
    "coordination_no_rattlers",
    "coordination_touching",
    "rattler_fraction",
    "fabric_anisotropy",
    "fabric_direction_deg",
    "fabric_order_6",
    "long_axis_anisotropy",
    "long_axis_direction_deg",
    "hexatic_order",
    "inertial_number",
    "mean_gap",
    "worst_gap",
    "mean_stress",
    "mean_velocity",
    "rms_spin",
)


def _direction(z: complex | np.number) -> float:
    return float(np.degrees(0.5 * np.angle(z)) % 180.0)


def wall_contact_grains(wall_contacts: dict) -> np.ndarray:
    """The grain of each (grain, wall) contact, once: a polygon lying edge-on on a wall is stored
    as two rows (its two points) but is one contact, as a grain pair touching at two points is."""
    g = np.asarray(wall_contacts["grain"], dtype=np.int64)
    w = np.asarray(wall_contacts["wall"], dtype=np.int64)
    return np.unique(g * 4 + w) // 4


def non_rattlers(pairs: np.ndarray, wall_grains: np.ndarray, n: int, min_contacts: int = 2) -> np.ndarray:
    """Mask (N,) of the grains left when those with fewer than ``min_contacts`` contacts (grain
    pairs, and ``wall_grains``: a grain's entry per wall it touches, :func:`wall_contact_grains`)
    are removed, repeatedly."""
    keep = np.ones(n, bool)
    walls = np.bincount(np.asarray(wall_grains, dtype=np.int64), minlength=n)
    while True:
        live = keep[pairs[:, 0]] & keep[pairs[:, 1]]
        z = np.bincount(pairs[live].ravel(), minlength=n) + walls
        drop = keep & (z < min_contacts)
        if not drop.any():
            return keep
        keep &= ~drop


def hexatic_order(position: np.ndarray, radius: np.ndarray) -> float:
    """⟨|ψ₆|⟩ over the grains, Delaunay neighbours (module docstring)."""
    if len(position) < 3:
        return float("nan")
    s = Delaunay(position).simplices
    e = np.unique(np.sort(np.concatenate([s[:, [0, 1]], s[:, [1, 2]], s[:, [2, 0]]]), axis=1), axis=0)
    d = position[e[:, 1]] - position[e[:, 0]]
    e = e[np.linalg.norm(d, axis=1) <= 2 * (radius[e[:, 0]] + radius[e[:, 1]])]
    d = position[e[:, 1]] - position[e[:, 0]]
    z = np.exp(6j * np.arctan2(d[:, 1], d[:, 0]))  # the same for both ends (6θ and 6(θ+π))
    n = len(position)
    cnt = np.bincount(e.ravel(), minlength=n)
    psi = (
        np.bincount(e[:, 0], weights=z.real, minlength=n)
        + np.bincount(e[:, 1], weights=z.real, minlength=n)
        + 1j * (np.bincount(e[:, 0], weights=z.imag, minlength=n) + np.bincount(e[:, 1], weights=z.imag, minlength=n))
    )
    ok = cnt > 0
    return float(np.mean(np.abs(psi[ok] / cnt[ok])))


def frame_state(frame: dict, contacts: dict, wall_contacts: dict, grains: dict, params: dict) -> dict:
    """The quantities of the module docstring for one stored frame (scalars)."""
    x, rot = frame["position"], frame["rotation"]
    r = grains["radius"]
    n = len(r)
    nv = grains.get("n_vertices")
    verts = grains.get("vertices")
    if nv is not None:
        nv = np.where(np.asarray(grains["shape"]) == 0, 0, nv)
    w = frame["walls"]
    W, H = w[1] - w[0], w[3] - w[2]
    s = params["sample"]
    d_mean = 0.5 * (s["d_min"] + s["d_max"])
    pairs = np.unique(np.sort(np.asarray(contacts["pair"], dtype=np.int64).reshape(-1, 2), axis=1), axis=0)
    out = {
        "solid_fraction": geometry.grain_areas(r, nv, verts).sum() / (W * H),
        "aspect_ratio": H / W,
        "coordination": 2 * len(pairs) / n,
    }
    keep = non_rattlers(pairs, wall_contact_grains(wall_contacts), n)
    live = keep[pairs[:, 0]] & keep[pairs[:, 1]]
    out["coordination_no_rattlers"] = 2 * live.sum() / keep.sum() if keep.any() else 0.0
    out["rattler_fraction"] = 1.0 - keep.mean()
    # one normal per pair (the rows of one pair share it)
    if len(pairs):
        key = np.sort(np.asarray(contacts["pair"], dtype=np.int64), axis=1)
        _, first = np.unique(key, axis=0, return_index=True)
        nrm = np.asarray(contacts["normal"])[first]
        zf = np.mean(np.exp(2j * np.arctan2(nrm[:, 1], nrm[:, 0])))
        out["fabric_anisotropy"], out["fabric_direction_deg"] = 2 * abs(zf), _direction(zf)
        out["fabric_order_6"] = abs(np.mean(np.exp(6j * np.arctan2(nrm[:, 1], nrm[:, 0]))))
        gaps = geometry.pair_gaps(pairs, x, rot, r, nv, verts) / d_mean
        out["mean_gap"], out["worst_gap"] = float(gaps.mean()), float(gaps.min())
        out["coordination_touching"] = 2 * int(np.count_nonzero(gaps < TOUCH_GAP)) / n
    else:
        out["fabric_anisotropy"] = out["fabric_direction_deg"] = out["mean_gap"] = out["worst_gap"] = np.nan
        out["fabric_order_6"] = np.nan
        out["coordination_touching"] = 0.0
    if nv is not None and verts is not None and np.any(nv > 0):
        sel = nv > 0
        za = np.mean(np.exp(2j * geometry.long_axis_angles(verts[sel], nv[sel], rot[sel])))
        out["long_axis_anisotropy"], out["long_axis_direction_deg"] = abs(za), _direction(za)
        out["hexatic_order"] = np.nan
    else:
        out["long_axis_anisotropy"] = out["long_axis_direction_deg"] = np.nan
        out["hexatic_order"] = hexatic_order(x, r)
    stress = -np.asarray(frame["stress"])  # compressive positive
    p = 0.5 * (stress[0, 0] + stress[1, 1])
    v = frame["wall_velocity"]  # along each wall's axis (docs/conventions.md)
    rate = abs(v[3] - v[2]) / H
    out["mean_stress"] = p
    v_load = (params.get("compression") or {}).get("velocity")
    if v_load and all(k in frame for k in ("velocity", "spin")) and "mass" in grains:
        drift, spin = rest_measures(frame["velocity"], frame["spin"], grains["mass"], r)
        out["mean_velocity"], out["rms_spin"] = drift / float(v_load), spin / float(v_load)
    else:  # a trajectory without velocities, masses or a loading speed
        out["mean_velocity"] = out["rms_spin"] = np.nan
    out["inertial_number"] = rate * d_mean * np.sqrt(s["density"] / p) if p > 0 else np.nan
    return {k: float(v) for k, v in out.items()}


def state_statistics(run) -> dict:
    grains = run.grains()
    params = run.params
    rows = [
        frame_state(run.frame(k), run.contacts(k), run.wall_contacts(k), grains, params) for k in range(run.n_frames)
    ]  # per frame; each frame vectorised
    out = {"axial_strain": (("frame",), run.series("axial_strain"))}
    for q in QUANTITIES:
        out[q] = (("frame",), np.array([row[q] for row in rows]))
    return out


@hookimpl
def gkin_run_analyses():
    return [
        RunAnalysis(
            "state",
            state_statistics,
            version="3",  # 3: rest; 2: a (grain, wall) contact counted once
            doc="the sample's state per frame: solid fraction, "
            "coordination (with and without rattlers), H/W, fabric and long-axis anisotropy, "
            "hexatic order, inertial number, gaps",
        )
    ]


def state_at(run, k: int = 0) -> dict:
    """The state of frame ``k`` of a stored run: from its ``run/state`` entry when that is
    stored complete, else computed now from the frame (the same function)."""
    try:
        d = run.analysis("run/state")
        if d["attrs"].get("status") == "complete" and all(len(d[q]) == run.n_frames for q in QUANTITIES):
            kk = k % run.n_frames
            return {q: float(d[q][kk]) for q in QUANTITIES}
    except (KeyError, ValueError):
        pass
    return frame_state(run.frame(k), run.contacts(k), run.wall_contacts(k), run.grains(), run.params)


# the columns a table of samples shows: (quantity, heading, format)
SUMMARY = (
    ("solid_fraction", "φ", "{:.3f}"),
    ("coordination", "Z", "{:.2f}"),
    ("coordination_no_rattlers", "Z*", "{:.2f}"),
    ("coordination_touching", "Z (gap < 1e-3 d)", "{:.2f}"),
    ("aspect_ratio", "H/W", "{:.3f}"),
    ("fabric_anisotropy", "a", "{:.3f}"),
    ("long_axis_anisotropy", "|⟨e²ⁱᵠ⟩|", "{:.3f}"),
    ("hexatic_order", "|ψ₆|", "{:.2f}"),
    ("fabric_order_6", "|⟨e⁶ⁱᶿ⟩|", "{:.3f}"),
    ("inertial_number", "I", "{:.1e}"),
    ("mean_gap", "gap/d", "{:+.1e}"),
    ("worst_gap", "worst/d", "{:+.1e}"),
    ("mean_velocity", "drift/v", "{:.1e}"),
    ("rms_spin", "ωR/v", "{:.1e}"),
)


def summary_cells(state: dict) -> list[str]:
    """The SUMMARY columns of a state as text (blank where not defined: NaN)."""
    return ["" if not np.isfinite(state[q]) else fmt.format(state[q]) for q, _, fmt in SUMMARY]
