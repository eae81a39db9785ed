"""Which preparation of the Tab. I disks (1.8–2.2 mm) gives an amorphous sample? Each variant
of ``[preparation]`` is prepared (no compression) and its frame-0 state printed, one JSON object
per line: solid fraction φ, coordination Z and Z*, hexatic order ⟨|ψ₆|⟩ (1: a triangular
crystal), the 6-fold contact-normal order |⟨e^{6iθ}⟩| (≈ 0.02 for random normals), the largest
5° bin of the contact normals over the mean bin, the anisotropy a, and the rest measures
(mean velocity and rms spin·R over the loading speed, the velocity resets it took).

The criterion (issue 30): amorphous when |ψ₆| < 0.5 and the 6-fold order < 0.03.

    python benchmarks/preparations.py                 # every variant, ~6 min on 1 core
    python benchmarks/preparations.py --only growth_mu03

Measured here (2026-12-21, `benchmarks/results/tab1_preparations.jsonl`): no variant is
amorphous by that criterion. The frictionless ones (the main job's ``walls`` at 1/s, 10/s,
radius growth) are dense (φ 0.843–0.848) and ordered (|ψ₆| 0.78–0.82; 6-fold 0.07–0.37, a faster
compaction growing larger crystals); friction while compacting lowers the order (|ψ₆| 0.58 at
best, radius growth with μ = 0.3; 6-fold 0.010 with μ = 1 between closing walls) but leaves a
loose sample (φ 0.79–0.82, Z 3.2–3.6), which contracts instead of dilating: another material
than the paper's dense one.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
VARIANTS = {
    "base": {},
    "rate10": {"preparation": {"strain_rate": 10.0}},
    "growth": {"preparation": {"method": "radius_growth"}},
    "walls_mu1": {"preparation": {"friction": 1.0}},
    "rate10_mu03": {"preparation": {"strain_rate": 10.0, "friction": 0.3}},
    "growth_mu01": {"preparation": {"method": "radius_growth", "friction": 0.1}},
    "growth_mu03": {"preparation": {"method": "radius_growth", "friction": 0.3}},
    "growth_mu05": {"preparation": {"method": "radius_growth", "friction": 0.5}},
    "growth_mu1": {"preparation": {"method": "radius_growth", "friction": 1.0}},
}


def measure(label: str, over: dict) -> dict:
    from gkin.analysis.state import frame_state
    from gkin.core import config
    from gkin.engines.shared.biaxial import BiaxialTest

    d = config.to_dict(config.load(ROOT / "configs" / "pfc2d_tab1.toml"))
    for sec, vals in over.items():
        d.setdefault(sec, {}).update(vals)
    cfg = config.from_dict(d)
    test = BiaxialTest(cfg)
    t0 = time.perf_counter()
    test.prepare()
    f = test.frame()
    frame = {
        "position": f.position,
        "rotation": f.rotation,
        "walls": f.walls,
        "stress": f.stress,
        "wall_velocity": f.wall_velocity,
        "velocity": f.velocity,
        "spin": f.spin,
    }
    contacts = {k: getattr(f.contacts, k) for k in ("pair", "normal", "point")}
    walls = {k: getattr(f.wall_contacts, k) for k in ("grain", "wall")}
    st = frame_state(frame, contacts, walls, test.grain_arrays(), config.to_dict(cfg))
    th = np.degrees(np.mod(np.arctan2(f.contacts.normal[:, 1], f.contacts.normal[:, 0]), np.pi))
    h, _ = np.histogram(th, bins=36, range=(0, 180))
    test.release()
    return {
        "label": label,
        "over": over,
        "prep_s": round(time.perf_counter() - t0, 1),
        **{
            k: round(st[k], 4)
            for k in (
                "solid_fraction",
                "coordination",
                "coordination_no_rattlers",
                "hexatic_order",
                "fabric_order_6",
                "fabric_anisotropy",
                "aspect_ratio",
                "mean_velocity",
                "rms_spin",
            )
        },
        "max_bin_over_mean": round(float(h.max() / h.mean()), 2),
        "rest_resets": test.prepared.get("rest_resets"),
        "amorphous": bool(st["hexatic_order"] < 0.5 and st["fabric_order_6"] < 0.03),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="*", choices=sorted(VARIANTS), help="these variants only")
    args = ap.parse_args(argv)
    from gkin.engines.shared import backend

    backend.init("cpu", 1, "f64")
    for label in args.only or VARIANTS:
        print(json.dumps(measure(label, VARIANTS[label])), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
