"""Evaluate every selected analysis on a stored run; results next to the trajectory.

Increments are consecutive frames (a, a+1), or (a, a+w) with w frames = ``strain_window`` /
``frame_every``. Every combination is an *entry*, stored in its own group under
``runs/<id>/analysis/`` with attrs ``status``, the signatures (plugin, plugin version, item
version, parameters) of every item it involves, and ``frames`` (I, 2) of its increments:

- ``distribution/<neighbours>/<variable>``: local normal and shear strain by orientation (I, bins)
  — count, mean, std —; and for each continuum *reference* (``REFERENCES``: ``boundary``, the
  walls, the paper's; ``sample``, the affine fit of every centre; ``interior``, the same away
  from the walls — :mod:`gkin.analysis.estimators`; their order is the scalar ``references``),
  the affine prediction δa l of its gradient over the same pairs binned the same way
  (``uniform_*_mean``, (I, reference, bins)), its continuum curves (``continuum_*``) and the
  discrepancy from it (``discrepancy``, both components, and ``discrepancy_normal``, the
  normal one alone: (I, reference)). A reference that cannot be formed on an increment (no
  grain away from the walls) is NaN there.
- ``estimate/<neighbours>/<variable>/<estimator>``: gradient (I, 2, 2) of each pair estimator.
- ``estimator/<estimator>``: gradient (I, 2, 2) of each frame estimator (+ its fields: per grain
  (I, N); per triangle, concatenated over the increments with ``triangle_offsets`` (I + 1,): the
  triangle's grains (T, 3), area (T,), gradient and strain (T, 2, 2)).
- ``run/<analysis>``: each whole-run analysis.

A variable defined on contacts only is paired with contact neighbour definitions only. An entry
already stored complete with the same signatures, and still holding every array its completion
recorded (attr ``arrays``: name → shape, written with the ``complete`` mark, last), is skipped,
so installing a plugin and running ``gkin analyze`` evaluates just what it adds. An entry that raises is stored ``failed`` with the
traceback; the others go on.
"""

from __future__ import annotations

import json
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from gkin.analysis import distributions as dist_mod
from gkin.analysis import plugins as plugins_mod
from gkin.analysis.increment import Increment, from_run
from gkin.core.config import ConfigError
from gkin.store import open_store
from gkin.store.entries import begin_entry, complete_entry, fail_entry, is_current
from gkin.store.integrity import check_run
from gkin.store.lease import StoreBusy, check_writer

REFERENCE = "boundary"  # the paper's continuum, the first reference
REFERENCES = ("boundary", "sample", "interior")


@dataclass
class Entry:
    """One stored result. ``per_increment(ctx)`` returns {name: (dims after 'increment', array)}
    for the increment ``ctx.k`` loaded in the context (``ctx.inc``), stacked along a leading
    'increment' axis; ``whole(ctx)`` returns {name: (dims, array)} computed once (run analyses,
    per-triangle fields, bin centres). At least one of the two is given."""

    path: str
    signature: dict
    per_increment: Callable | None = None
    whole: Callable | None = None

    def __post_init__(self):
        if not self.path or self.path.startswith("/"):
            raise ValueError(f"entry path = {self.path!r}: must be a non-empty relative path")
        if self.per_increment is None and self.whole is None:
            raise ValueError(f"entry {self.path!r}: needs per_increment or whole")


class _Context:
    """The current increment and its caches (pairs, local variables, frame gradients)."""

    def __init__(self, run, increments, bins):
        self.run = run
        self.increments = increments
        self.bins = bins
        self.k: int | None = None
        self.inc: Increment | None = None

    def load(self, k):
        a, b = self.increments[k]
        self.k = k
        self.inc = from_run(self.run, a, b)
        self._pairs, self._dl, self._frame_grad, self._branches = {}, {}, {}, {}
        return self.inc

    def pairs(self, nd):
        if nd.label not in self._pairs:
            self._pairs[nd.label] = np.asarray(nd.item.find(self.inc), dtype=np.int64).reshape(-1, 2)
        return self._pairs[nd.label]

    def branch_geometry(self, nd):
        """The branches of ``nd``'s pairs binned by orientation, once per increment."""
        if nd.label not in self._branches:
            assert self.inc is not None, "load an increment first"
            self._branches[nd.label] = dist_mod.Branches(self.inc.branches(self.pairs(nd)), self.bins)
        return self._branches[nd.label]

    def dl(self, nd, var):
        key = (nd.label, var.label)
        if key not in self._dl:
            self._dl[key] = np.asarray(var.item.evaluate(self.inc, self.pairs(nd)), dtype=float)
        return self._dl[key]

    def frame_grad(self, est):
        """The frame estimator's gradient of the loaded increment (its refusal, a ValueError,
        raised again at every call without recomputing)."""
        if est.label not in self._frame_grad:
            try:
                self._frame_grad[est.label] = np.asarray(est.item.from_frame(self.inc), dtype=float)
            except ValueError as e:
                self._frame_grad[est.label] = e
        got = self._frame_grad[est.label]
        if isinstance(got, ValueError):
            raise got
        return got


def frame_spacing(params: dict) -> tuple[float, float]:
    """(frame_every, the strain the run covers) of a run's parameters: a branch's own (its
    increment, its frame_every or its parent's), else the compression's."""
    branch = params.get("branch") or {}
    frame_every = branch.get("frame_every") or params["compression"]["frame_every"]
    return frame_every, (branch["increment"] if branch else params["compression"]["axial_strain"])


def check_strain_window(strain_window: float | None, runs: dict[str, dict], where: str = "") -> None:
    """``strain_window`` for runs {id: parameters}: a whole number of frames of every run's
    frame_every (increments are whole frames: another window would be rounded to one), and no
    longer than every run (else there is no increment to evaluate). One-line ConfigError."""
    if strain_window is None or not runs:
        return
    for rid, params in runs.items():
        fe, _ = frame_spacing(params)
        n = strain_window / fe
        if abs(n - round(n)) > 1e-6 * max(1.0, n) or round(n) < 1:
            raise ConfigError(
                f"strain_window = {strain_window!r}{where}: run {rid} stores a frame every {fe:g} of "
                f"axial strain; the window must be a whole number of them"
            )
    longest = max(frame_spacing(p)[1] for p in runs.values())
    if strain_window > longest * (1 + 1e-9):
        raise ConfigError(
            f"strain_window = {strain_window!r}{where}: longer than every run (the longest covers "
            f"{longest:g} of axial strain): no increment to evaluate"
        )


def increments_of(run, strain_window: float | None = None) -> list[tuple[int, int]]:
    n = run.n_frames
    w = 1
    if strain_window is not None:
        w = max(1, int(round(strain_window / frame_spacing(run.params)[0])))
    return [(a, a + w) for a in range(0, n - w)]


def _sig(*regs) -> dict:
    return {f"{r.kind}:{r.label}": r.signature for r in regs}


def select(regs, plugins=None) -> list:
    """Restrict to the named items (label, name or plugin name); errors name what is wrong.

    Naming only variables or estimators keeps every neighbour definition to combine them with
    (and the reverse); the continuum references (``REFERENCES``) are always kept.
    """
    if not plugins:
        return regs
    known = {r.label for r in regs} | {getattr(r.item, "name", r.label) for r in regs} | {r.plugin for r in regs}
    for p in plugins:
        if p not in known:
            raise plugins_mod.PluginError(
                f"plugin = {p!r}: no such plugin or analysis (registered: {', '.join(sorted({r.label for r in regs}))})"
            )
    keep = set(plugins)
    chosen = [r for r in regs if {r.label, getattr(r.item, "name", ""), r.plugin} & keep]
    kinds = {r.kind for r in chosen}
    if kinds & {"variable", "estimator"} and "neighbours" not in kinds:
        chosen += [r for r in regs if r.kind == "neighbours"]
    if kinds & {"neighbours", "estimator"} and "variable" not in kinds:
        chosen += [r for r in regs if r.kind == "variable"]
    if "neighbours" in kinds:
        for v in (r for r in chosen if r.kind == "variable" and r.item.contacts_only):
            if not any(n.kind == "neighbours" and n.item.contacts for n in chosen):
                raise plugins_mod.PluginError(
                    f"variable = {v.label!r}: defined on contact pairs only, but no contact neighbour "
                    f"definition is selected (add 'contact')"
                )
    for name in REFERENCES:
        if not any(r.kind == "estimator" and r.label == name for r in chosen):
            chosen += [r for r in regs if r.kind == "estimator" and r.label == name]
    return chosen


def _gradient_result(g) -> dict:
    g = np.asarray(g, dtype=float)
    if g.shape != (2, 2):
        raise ValueError(f"estimator returned a gradient of shape {g.shape}, must be (2, 2)")
    return {"gradient": (("row", "col"), g), "strain": (("row", "col"), 0.5 * (g + g.T))}


def _against_references(ctx, refs, br, d, bins) -> dict:
    """The continuum curves, the binned affine prediction and the discrepancies of a
    distribution ``d`` of the branches ``br`` (:class:`~gkin.analysis.distributions.Branches`)
    against each reference (module docstring)."""
    curves = {k: np.full((len(refs), bins), np.nan) for k in ("cn", "cs", "un", "us")}
    disc, disc_n = np.full(len(refs), np.nan), np.full(len(refs), np.nan)
    for i, ref in enumerate(refs):
        try:
            g = ctx.frame_grad(ref)
        except ValueError:  # e.g. no grain away from the walls: this reference is undefined here
            continue
        c = dist_mod.continuum_curves(g, bins)
        u = br.prediction(g)
        curves["cn"][i], curves["cs"][i], curves["un"][i], curves["us"][i] = (
            c["normal"],
            c["shear"],
            u["normal"],
            u["shear"],
        )
        disc[i] = dist_mod.discrepancy(d, u)
        disc_n[i] = dist_mod.discrepancy(d, u, ("normal",))
    dims = ("reference", "bin")
    return {
        "continuum_normal": (dims, curves["cn"]),
        "continuum_shear": (dims, curves["cs"]),
        "uniform_normal_mean": (dims, curves["un"]),
        "uniform_shear_mean": (dims, curves["us"]),
        "discrepancy": (("reference",), disc),
        "discrepancy_normal": (("reference",), disc_n),
    }


def entries_for(regs, bins: int = 36) -> list[Entry]:
    """Every increment entry of the registered items (see the module docstring)."""
    nds = [r for r in regs if r.kind == "neighbours"]
    vars_ = [r for r in regs if r.kind == "variable"]
    ests = [r for r in regs if r.kind == "estimator"]
    pair_ests = [e for e in ests if e.item.pairs is not None]
    frame_ests = [e for e in ests if e.item.frame is not None]
    refs = [e for name in REFERENCES for e in frame_ests if e.label == name]
    centres_deg = dist_mod.bin_centres(bins)
    out = []
    for nd in nds:
        for var in vars_:
            if not nd.item.pairs_with(var.item):
                continue

            def distribution(ctx, nd=nd, var=var):
                br = ctx.branch_geometry(nd)
                d = br.distribution(ctx.dl(nd, var))
                res: dict[str, tuple] = {
                    f"local_{k}": (("bin",), d[k])
                    for k in ("count", "normal_mean", "normal_std", "shear_mean", "shear_std")
                }
                res["pairs"] = ((), np.int64(len(br.length)))
                if refs:
                    res.update(_against_references(ctx, refs, br, d, bins))
                return res

            sig = _sig(nd, var, *refs)
            sig["bins"] = bins
            # (was: from the curves at the bin centres; then the boundary alone, with δε l)
            sig["discrepancy"] = "from each reference's affine prediction δa l binned over the same pairs"

            def whole(ctx, labels=",".join(r.label for r in refs)):  # noqa: B008 (bound at definition)
                return {"orientation_deg": (("bin",), centres_deg), "references": ((), labels)}

            out.append(Entry(f"distribution/{nd.label}/{var.label}", sig, per_increment=distribution, whole=whole))
            for est in (e for e in pair_ests if e.item.takes(nd.item, var.item)):

                def estimate(ctx, nd=nd, var=var, est=est):
                    p = ctx.pairs(nd)
                    if len(p) == 0:  # no pair at this increment (an empty shell): undefined, not an error
                        return _gradient_result(np.full((2, 2), np.nan))
                    return _gradient_result(est.item.from_pairs(ctx.inc.branches(p), ctx.dl(nd, var)))

                out.append(
                    Entry(f"estimate/{nd.label}/{var.label}/{est.label}", _sig(nd, var, est), per_increment=estimate)
                )
    for est in frame_ests:

        def frame_estimate(ctx, est=est):
            res = _gradient_result(ctx.frame_grad(est))
            if est.item.per_grain is not None:
                field = np.asarray(est.item.grain_field(ctx.inc), dtype=float)
                res["per_grain"] = (("grain",), field)
                res["per_grain_undefined"] = ((), np.int64(np.count_nonzero(~np.isfinite(field))))
            if est.item.per_triangle is not None:  # every array of the field: where, how large, the gradient
                simplices, area, grad = est.item.triangle_field(ctx.inc)
                grad = np.asarray(grad, dtype=float)
                res["triangle_grains"] = (("triangle", "vertex"), np.asarray(simplices, dtype=np.int64))
                res["triangle_area"] = (("triangle",), np.asarray(area, dtype=float))
                res["triangle_gradient"] = (("triangle", "row", "col"), grad)
                res["triangle_strain"] = (("triangle", "row", "col"), 0.5 * (grad + grad.transpose(0, 2, 1)))
            return res

        out.append(Entry(f"estimator/{est.label}", _sig(est), per_increment=frame_estimate))
    return out


def run_entries(regs) -> list[Entry]:
    return [
        Entry(f"run/{ra.label}", _sig(ra), whole=lambda ctx, ra=ra: ra.item.evaluate(ctx.run))
        for ra in regs
        if ra.kind == "run_analysis"
    ]


def _stack(parts: list[dict]) -> dict:
    """Per-increment results → arrays with a leading 'increment' axis; ragged ones (per
    triangle) → concatenated with an offsets array."""
    out = {}
    for name, (dims, _) in parts[0].items():
        arrs = [np.asarray(p[name][1]) for p in parts]
        if dims and dims[0] == "triangle":
            out[name] = (dims, np.concatenate(arrs))
            off = np.concatenate([[0], np.cumsum([len(a) for a in arrs])]).astype(np.int64)
            out.setdefault("triangle_offsets", (("increment_edge",), off))
        else:
            out[name] = (("increment", *dims), np.stack(arrs))
    return out


def pending(
    store_path: str, run_id: str, *, plugins=None, modules=(), strain_window=None, bins: int = 36, pm=None
) -> list[str]:
    """The entries :func:`evaluate_run` would compute on a complete run (nothing is written)."""
    pm = pm or plugins_mod.manager(modules)
    regs = select(plugins_mod.registered(pm), plugins)
    run = open_store(store_path, mode="r").run(run_id)
    if not run.complete:
        return []
    increments = increments_of(run, strain_window)
    entries = (entries_for(regs, bins) if increments else []) + run_entries(regs)
    frames = np.asarray(increments, dtype=np.int64).reshape(-1, 2).tolist()
    if "analysis" not in run.g:
        return [e.path for e in entries]
    root = run.g["analysis"]
    return [
        e.path
        for e in entries
        if not is_current(root, e.path, {"signature": json.loads(json.dumps(e.signature)), "increments": frames})
    ]


def evaluate_run(
    store_path: str, run_id: str, *, plugins=None, modules=(), strain_window=None, bins: int = 36, pm=None
) -> list[dict]:
    """Evaluate the selected analyses on one complete run; one row per entry: name, status."""
    pm = pm or plugins_mod.manager(modules)
    regs = select(plugins_mod.registered(pm), plugins)
    store = open_store(store_path)
    run = store.run(run_id)
    if not run.complete:
        return [{"name": "*", "status": "skipped", "error": f"run is {run.status}"}]
    damaged = [p for p in check_run(run.g, digests=False) if not p.startswith("no manifest")]
    if damaged:  # never analyse what a missing chunk would read as (zeros)
        more = f" and {len(damaged) - 3} more" if len(damaged) > 3 else ""
        return [
            {
                "name": "*",
                "status": "failed",
                "error": f"run {run_id} is damaged: {'; '.join(damaged[:3])}{more} (gkin verify {store_path})",
            }
        ]
    increments = increments_of(run, strain_window)
    entries = (entries_for(regs, bins) if increments else []) + run_entries(regs)
    root = run.g.require_group("analysis")
    frames = np.asarray(increments, dtype=np.int64).reshape(-1, 2)
    rows: dict[str, dict] = {}
    todo = []
    for e in entries:
        want = {"signature": json.loads(json.dumps(e.signature)), "increments": frames.tolist()}
        if is_current(root, e.path, want):
            rows[e.path] = {"name": e.path, "status": "skipped"}
        else:
            todo.append((e, want))
    ctx = _Context(run, increments, bins)
    parts: dict[str, list] = {e.path: [] for e, _ in todo if e.per_increment is not None}
    errors: dict[str, str] = {}
    spent = dict.fromkeys(parts, 0.0)  # seconds per entry (the frames' reading is counted apart)
    load_s = 0.0
    if parts:
        for k in range(len(increments)):
            t = time.perf_counter()
            ctx.load(k)
            load_s += time.perf_counter() - t
            for e, _ in todo:
                if e.per_increment is None or e.path in errors:
                    continue
                try:
                    t = time.perf_counter()
                    parts[e.path].append(e.per_increment(ctx))
                    spent[e.path] += time.perf_counter() - t
                except (Exception, SystemExit) as exc:  # a plugin failure (even sys.exit) fails its entry only
                    errors[e.path] = traceback.format_exc()
                    rows[e.path] = {"name": e.path, "status": "failed", "error": f"{type(exc).__name__}: {exc}"}
    for e, want in todo:
        check_writer(store_path)  # a worker whose sweep lost the store's lease writes nothing more
        g = begin_entry(root, e.path, want)
        if e.path in errors:
            fail_entry(g, errors[e.path])
            continue
        try:
            t = time.perf_counter()
            res = {}
            if e.per_increment is not None:
                res.update(_stack(parts[e.path]))
                res["frames"] = (("increment", "end"), frames)
            if e.whole is not None:
                res.update(e.whole(ctx))
            wall_s = spent.get(e.path, 0.0) + time.perf_counter() - t
            check_writer(store_path)
            complete_entry(g, res, wall_s=wall_s)
            rows[e.path] = {"name": e.path, "status": "complete", "wall_s": wall_s}
        except StoreBusy:
            raise
        except (Exception, SystemExit) as exc:
            fail_entry(g, traceback.format_exc())
            rows[e.path] = {"name": e.path, "status": "failed", "error": f"{type(exc).__name__}: {exc}"}
    if load_s:
        root.attrs["frames_read_s"] = load_s  # the last evaluation's reading of the increments' frames
    return [rows[e.path] for e in entries]
