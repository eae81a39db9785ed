"""Contact-dynamics throughput on the Tab. II samples, one JSON object per line.

For each material of Tab. II (2000 rigid disks, polygons, elongated polygons; ``configs/
cd_tab2_*.toml``) the consolidated sample is taken from frame 0 of that run in ``--store`` (the
store ``gkin sweep workflows/rotation.toml`` writes), or generated and consolidated here when
the store does not hold it; then ``--reps`` timed advances of ``--steps`` steps of the biaxial
compression (kernels compiled before the clock starts). Printed per material: the best
repetition and the spread of

- ``contact_iterations_per_s``: force-carrying contact points × sweeps × steps / time, the
  peer's measure (Chipmunk's arbiters' points × iterations × steps / time);
- ``candidate_iterations_per_s``: every pair within the alert distance, the same way;

with the peer, pymunk 7.3.1 (Chipmunk2D, ``../shared/peers/pymunk_cd/run.sh``, 100 iterations a
step, same grains), run ``--reps`` times from this process tree in the same sitting (disks and
polygons: the peer has no elongated grains). Then, for each Tab. II run the store holds
complete, its wall time to 20 % axial strain and their sum.

    python benchmarks/cd.py --store out/rotation.zarr
    python benchmarks/cd.py --steps 200 --shapes disks --no-peer

What limits it: the Gauss–Seidel sweeps, sequential by nature and bound by the latency of the
two bodies' velocities each contact reads and writes (the next contact often shares one); the
sweeps between two full ones visit only the contacts carrying an impulse. For polygons the
detection (separating axes, 5–8 × 5–8 vertices per pair, every step) costs about a third.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHAPES = ("disks", "polygons", "elongated")


def peer(reps: int) -> dict:
    """Best of ``reps`` runs of the pymunk peer, by shape ({} when it cannot run here)."""
    import re
    import subprocess

    script = ROOT.parent / "shared" / "peers" / "pymunk_cd" / "run.sh"
    best: dict = {}
    for _ in range(reps):
        out = subprocess.run(["bash", str(script)], capture_output=True, text=True)
        for line in out.stdout.splitlines():
            if re.match(r'\{"engine": "pymunk"', line):
                d = json.loads(line)
                best.setdefault(d["shape"], []).append(d)
    return {k: {"rate": max(x["contact_iterations_per_s"] for x in v),
                "spread": [min(x["contact_iterations_per_s"] for x in v), max(x["contact_iterations_per_s"] for x in v)],
                "reps": len(v), "contacts": v[0]["contacts"]} for k, v in best.items()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--store", default=str(ROOT / "out" / "rotation.zarr"))
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--reps", type=int, default=3, help="timed repetitions a figure (the best is reported)")
    ap.add_argument("--shapes", nargs="*", default=list(SHAPES), choices=SHAPES)
    ap.add_argument("--no-peer", action="store_true", help="do not run the pymunk peer")
    args = ap.parse_args(argv)

    from gkin import config
    from gkin.engines import backend
    from gkin.engines.biaxial import BiaxialTest
    from gkin.store import open_store

    backend.init("cpu", 1, "f64")
    peers = {} if args.no_peer else peer(args.reps)
    store = None
    if Path(args.store).exists():
        store = open_store(args.store, mode="r")
    walls = []
    for shape in args.shapes:
        cfg = config.load(ROOT / "configs" / f"cd_tab2_{shape}.toml")
        rid = cfg.run_id()
        run = store.run(rid) if store is not None and rid in store else None
        test = BiaxialTest(cfg)
        info = {}
        if run is not None and run.n_frames > 0:
            test.restore(run.grains(), run.attrs["reference"], run.state(0))
            test.sys.set_condition(cfg.compression.condition)
            info["sample"] = f"frame 0 of {rid}"
        else:
            t0 = time.perf_counter()
            test.prepare()
            info.update(sample="prepared here", consolidate_s=round(time.perf_counter() - t0, 1),
                        consolidation_steps=test.prepared["steps"])
        test.sys.advance(5)  # compile, warm start
        per_contact, per_candidate, sweeps, steps_s = [], [], [], []
        for _ in range(args.reps):
            t0 = time.perf_counter()
            d = test.sys.advance(args.steps)
            el = time.perf_counter() - t0
            ips = d["mean_iterations"]
            per_contact.append(ips * d["n_contacts"] * args.steps / el)
            per_candidate.append(ips * d["candidates"] * args.steps / el)
            sweeps.append(ips)
            steps_s.append(args.steps / el)
        k = max(range(args.reps), key=lambda q: per_contact[q])
        out = {
            "engine": "cd", "shape": cfg.sample.shape, "n": cfg.sample.n_grains, "threads": 1, "arch": "cpu",
            "steps": args.steps, "reps": args.reps, "contacts": d["n_contacts"], "candidates": d["candidates"],
            "contact_iterations_per_s": float(f"{per_contact[k]:.3g}"),
            "spread": [float(f"{min(per_contact):.3g}"), float(f"{max(per_contact):.3g}")],
            "candidate_iterations_per_s": float(f"{per_candidate[k]:.3g}"),
            "sweeps_per_step": round(sweeps[k], 1), "steps_per_s": round(steps_s[k], 2),
            "unconverged_steps": d["unconverged_steps"], **info,
        }
        p = peers.get(shape)
        if p is not None:
            out.update(peer="pymunk 7.3.1 (Chipmunk2D), 100 iterations a step", peer_contact_iterations_per_s=p["rate"],
                       peer_spread=p["spread"], ratio_to_peer=round(per_contact[k] / p["rate"], 2))
        out["limited_by"] = ("Gauss-Seidel sweeps: each contact reads and writes its two bodies' velocities, "
                             "which the next contact often shares (latency-bound, sequential)"
                             + ("; the polygons' detection about a third of a step" if shape != "disks" else ""))
        print(json.dumps(out), flush=True)
        test.release()
        if run is not None and run.complete:
            t = run.attrs.get("timings", {})
            walls.append(t.get("wall_s", float("nan")))
            print(json.dumps({"tab2_run": shape, "run_id": rid, "wall_s": round(t.get("wall_s", float("nan")), 1),
                              "consolidate_s": round(t.get("consolidate_s", float("nan")), 1),
                              "compress_s": round(t.get("compress_s", float("nan")), 1),
                              "steps": t.get("steps"), "worker": run.attrs.get("worker")}), flush=True)
    if len(walls) == len(SHAPES):
        print(json.dumps({"tab2_runs_total_wall_s": round(sum(walls), 1),
                          "note": "sum of the three runs' own wall times; a sweep on 2 workers overlaps them"}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
