"""``gkin report STORE --out DIR``: every figure the store's runs allow and a static index.html.

Headline numbers (each stated with its definition on the page, each from a stored analysis):
- frame 0 at rest: the grains' mean velocity and rms spin·R over the loading speed (``run/state``);
- |rotation| at 20 % axial strain per main run and population (every grain, never rattlers,
  away from the walls): mean, median, 5 % trimmed mean, the rattlers' share of Σ|θ|; which of
  these statistics are converged with the loading rate, from the store's rate families
  (:mod:`gkin.analysis.rate`), the converged one quoted first;
- dilatant or contractant per run/condition: the sign of Δε_v/Δε_a over the last 5 % of axial
  strain of a main run, or over the whole increment of a branch, and over each half of that
  window (ε_v = ln(A/A₀) of the true area between the walls, extension positive), from
  ``run/volumetric``;
- from which distance the centres' normal strain follows each continuum reference (the walls;
  the sample's affine fit, with its ε_xy/ε_a; the interior's), cumulative and in shells
  (:mod:`gkin.analysis.continuum`);
- where sliding contacts, the fraction sliding and all contacts peak (Fig. 8 and the texture);
- the convergence of the contact-point curves with increment size (``run/increment_convergence``);
- the samples: their state at frame 0 and at the last frame (``gkin.analysis.state``).
"""

from __future__ import annotations

import html
import math
import traceback
from datetime import UTC, datetime
from pathlib import Path

import jinja2
import numpy as np
from markupsafe import Markup

from gkin.analysis import continuum as cont
from gkin.analysis import rate as rate_mod
from gkin.analysis.verdicts import judge
from gkin.core.config import ConfigError, flatten
from gkin.outputs import figures
from gkin.outputs.describe import distinguishing, material
from gkin.store import open_store
from gkin.version import __version__, commit

TOLERANCE = 0.10


def _save(fig, out: Path, name: str) -> list[str]:
    """The figure as PNG and, for line figures, SVG too ([png, the file to link]): a snapshot's
    thousands of grains and chains make an SVG of megabytes that takes seconds to write and to
    draw, so it links its PNG."""
    files = []
    for ext in ("png",) if name.startswith("snapshot") else ("png", "svg"):
        p = out / f"{name}.{ext}"
        fig.savefig(p)
        files.append(p.name)
    return files if len(files) == 2 else files * 2


def _complete_entry(run, path: str) -> bool:
    key = f"analysis/{path}"
    return key in run.g and run.g[key].attrs.get("status") == "complete"


def smallest_matching_distance(
    run, tolerance: float = TOLERANCE, components=("normal", "shear"), reference: str = "boundary"
):
    c, d = figures.radius_discrepancy(run, components, reference)
    ok = np.isfinite(d)
    if not ok.any():
        return None
    c, d = c[ok], d[ok]
    best = d.min()
    k = int(np.argmax(d <= (1 + tolerance) * best))
    return {
        "c": float(c[k]),
        "discrepancy": float(d[k]),
        "best_c": float(c[np.argmin(d)]),
        "best": float(best),
        "largest_c": float(c.max()),
        "contact": figures.discrepancy_by_neighbours(run, components, reference).get("contact"),
    }


def _distance_phrase(m) -> str:
    """Where the discrepancy stops improving with distance, or that it had not by the largest
    radius stored (the best c the largest: the smallest matching c then says little)."""
    if m["best_c"] < m["largest_c"]:
        return (
            f"<b>{m['best']:.2f}</b> at best (r ≤ {m['best_c']:g} D<sub>m</sub>), within {TOLERANCE:.0%} of it "
            f"from <b>r ≤ {m['c']:g} D<sub>m</sub></b> ({m['discrepancy']:.2f})"
        )
    within = (
        f", within {TOLERANCE:.0%} of it from r ≤ {m['c']:g} D<sub>m</sub> ({m['discrepancy']:.2f})"
        if m["c"] < m["best_c"]
        else ""
    )
    return (
        f"<b>{m['best']:.2f}</b> at r ≤ {m['best_c']:g} D<sub>m</sub>, the largest radius stored, still "
        f"decreasing there (no plateau within the radii stored){within}"
    )


def _plugin_items(run) -> dict[str, dict[str, set]]:
    """{plugin: {entry kind: {entry path}}} of the run's complete entries made with items of
    plugins that are not gkin's built-ins (from the entries' signatures)."""
    from gkin.analysis.plugins import BUILTIN_MODULES

    out: dict[str, dict[str, set]] = {}
    for e in run.entries():
        if e["status"] != "complete":
            continue
        sig = run.g[f"analysis/{e['path']}"].attrs.get("signature", {})
        for key, s in sig.items():
            if not isinstance(s, dict) or s.get("plugin") in BUILTIN_MODULES or ":" not in key:
                continue
            kind, label = key.split(":", 1)
            out.setdefault(s["plugin"], {}).setdefault(kind, set()).add((label, e["path"]))
    return out


def check_items(items, known: set[str], where: str = "") -> None:
    """Every name of ``items`` (``--items``, [report] items) must be a plugin item's label or a
    plugin's name among ``known``: a misspelt one would silently leave every plugin's section out.
    One-line ConfigError naming the first unknown and what is known."""
    for name in items or ():
        if name not in known:
            have = ", ".join(sorted(known)) if known else "none: no analysis of a plugin beside gkin's own"
            raise ConfigError(f"items = {name!r}{where}: not a plugin item or plugin name (known: {have})")


def stored_plugin_names(runs) -> set[str]:
    """The plugin names and item labels of the runs' complete plugin entries (``items`` may name)."""
    out: set[str] = set()
    for r in runs:
        for plugin, kinds in _plugin_items(r).items():
            out.add(plugin)
            out.update(label for got in kinds.values() for label, _ in got)
    return out


def plugin_sections(runs, items=None) -> list[tuple[str, str, callable]]:
    """A section per plugin (or only the ``items``: labels or plugin names): its strain-versus-
    orientation curves with their discrepancy, and its per-grain fields on the last increment's
    grains."""
    out = []
    for r in runs:
        for plugin, kinds in sorted(_plugin_items(r).items()):

            def wanted(label):
                return items is None or plugin in items or label in items

            combos = sorted(
                {
                    path.split("/", 1)[1]
                    for kind, got in kinds.items()
                    for label, path in got
                    if path.startswith("distribution/") and wanted(label)
                }
            )
            if combos:
                disc = []
                for c in combos:
                    d = r.analysis(f"distribution/{c}")
                    if "discrepancy" in d:
                        disc.append(f"{c}: {float(np.nanmean(np.atleast_1d(d['discrepancy']))):.2f}")
                out.append(
                    (
                        f"plugin_{_slug(plugin)}_strain_{r.id}",
                        f"Plugin {plugin} — local strain versus orientation, run {figures.run_label(r)} "
                        f"(discrepancy from the continuum: {'; '.join(disc) or 'n/a'})",
                        lambda r=r, combos=combos: figures.strain_vs_orientation(r, combos=combos),
                    )
                )
            estimates = sorted(
                {
                    path
                    for label, path in kinds.get("estimator", set())
                    if wanted(label) and path.startswith("estimate/")
                }
            )
            if estimates:
                out.append(
                    (
                        f"plugin_{_slug(plugin)}_estimates_{r.id}",
                        f"Plugin {plugin} — its strain estimates per unit ΔH/H against the boundary's, "
                        f"run {figures.run_label(r)}",
                        lambda r=r, paths=estimates: figures.estimates(r, paths),
                    )
                )
            fields = sorted(
                {
                    path
                    for label, path in kinds.get("estimator", set())
                    if wanted(label) and "per_grain" in r.g[f"analysis/{path}"].attrs.get("arrays", {})
                }
            )
            for path in fields:
                out.append(
                    (
                        f"plugin_{_slug(plugin)}_{_slug(path)}_{r.id}",
                        f"Plugin {plugin} — {path} per grain, last increment of {figures.run_label(r)}",
                        lambda r=r, path=path: figures.snapshot(r, -1, "entry", entry=path),
                    )
                )
    return out


def _slug(text: str) -> str:
    import re

    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_")


def plan(store, items=None) -> list[tuple[str, str, callable]]:
    """(file stem, caption, () -> Figure) for every figure the store's runs allow — of the runs
    outside its rate families (:func:`study_runs`; the rate table and figure show those);
    ``items`` (labels or plugin names) chooses which plugins' items get a section (default: all)."""
    every = [r for r in store.runs() if r.complete and r.n_frames >= 2]
    runs = study_runs(every)
    main = [r for r in runs if not r.parent]
    with_analysis = [r for r in runs if "analysis" in r.g]
    chosen = items
    items = []
    if runs:
        items.append(
            (
                "macro",
                "Stress ratio and volumetric strain versus axial strain (dilatancy at a glance)",
                lambda: figures.macro_response(runs),
            )
        )
    rot = [r for r in main if "analysis/run/rotation" in r.g]
    if rot:
        items.append(
            (
                "rotation_histogram",
                "Fig. 4 — distribution of grain rotations at 20 % (or the last frame); "
                "of an ensemble, the mean fraction per bin over its replicas with the 95 % band",
                lambda: figures.rotation_histogram(rot, at_strain=0.2),
            )
        )
        items.append(
            ("mean_rotation", "Fig. 5 — mean |rotation| versus axial strain", lambda: figures.mean_rotation(rot))
        )
        items.append(
            (
                "rotation_populations",
                "|rotation| per population (every grain, never rattlers, away from "
                "the walls): mean, median, 5 % trimmed mean",
                lambda: figures.rotation_populations(rot),
            )
        )
    sl = [r for r in with_analysis if "analysis/run/sliding" in r.g]
    if sl:
        items.append(
            (
                "sliding",
                "Fig. 8 — contacts sliding at the frame's step versus contact orientation "
                "(DEM: |f_t| ≥ μ f_n from its stored forces; contact dynamics: slipping at its last step, "
                "its stored forces being window means); the fraction of each bin's contacts that slide; "
                "every contact normal per bin over the mean bin (the texture the counts follow)",
                lambda: figures.sliding_vs_orientation(sl),
            )
        )
    cc = [r for r in with_analysis if "analysis/run/contact_changes" in r.g]
    if cc:
        items.append(
            ("contact_changes", "Contacts lost and created versus orientation", lambda: figures.contact_changes(cc))
        )
    dd = [r for r in with_analysis if len(figures.radius_discrepancy(r)[0])]
    if dd:
        items.append(
            (
                "discrepancy",
                "Discrepancy of the centres' normal strain from each continuum reference "
                "versus r/D_m: cumulative (r ≤ c) above, in shells below",
                lambda: figures.discrepancy_vs_distance(dd),
            )
        )
    grps = figures.groups(with_analysis)
    for grp in (g for g in grps if g.band):
        items.append(
            (
                f"strain_ensemble_{grp.id}",
                f"Figs. 3/6/7 — local strain versus orientation, {grp.label}",
                lambda grp=grp: figures.strain_vs_orientation_band(grp),
            )
        )
    firsts = [g.runs[0] for g in grps]  # an ensemble's per-run figures: its first replica's
    for r in (g.runs[0] for g in grps if not g.band):
        if figures.distribution_entries(r):
            items.append(
                (
                    f"strain_{r.id}",
                    f"Figs. 3/6/7 — local strain versus orientation, run {figures.run_label(r)}",
                    lambda r=r: figures.strain_vs_orientation(r),
                )
            )
            items.append(
                (
                    f"strain_polar_{r.id}",
                    f"The same as rose diagrams, run {figures.run_label(r)}",
                    lambda r=r: figures.strain_vs_orientation(r, polar=True),
                )
            )
    for r in (r for r in firsts if _complete_entry(r, "run/increment_convergence")):
        items.append(
            (
                f"convergence_{r.id}",
                f"Contact-point curves (eq. 1) versus increment size, run {figures.run_label(r)}",
                lambda r=r: figures.increment_convergence(r),
            )
        )
    if rate_mod.families(every):
        items.append(
            (
                "rotation_rate",
                "Rotation statistics against the loading rate (rate families: runs that differ "
                "only by the loading speed), at their last common axial strain, mean over the seeds",
                lambda: figures.rotation_rate(every),
            )
        )
    items.extend(plugin_sections([r for r in firsts if "analysis" in r.g], chosen))
    for r in (r for r in firsts if not r.parent):
        items.append(
            (
                f"snapshot_rotation_{r.id}",
                f"Last frame of {figures.run_label(r)}: rotations and force chains",
                lambda r=r: figures.snapshot(r, -1, "rotation"),
            )
        )
        items.append(
            (
                f"snapshot_nonaffine_{r.id}",
                f"Last frame of {figures.run_label(r)}: non-affine displacement",
                lambda r=r: figures.snapshot(r, -1, "nonaffine"),
            )
        )
    return items


def build(
    store_path: str, out: str | Path, *, progress: bool = True, console=None, items=None, movie: bool = False
) -> Path:
    """Write every figure and ``index.html`` into ``out``; returns the index path. ``items``:
    the item labels or plugin names given a section (default: every plugin's); ``movie``: an
    animated GIF of every main run's frames, coloured by rotation, shown in the page."""
    store = open_store(store_path, mode="r")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    items = plan(store, items)
    made, errors = [], []
    bar = None
    if progress:
        from rich.progress import Progress

        bar = Progress(console=console)
        bar.start()
        task = bar.add_task("figures", total=len(items))
    try:
        for stem, caption, make in items:
            try:
                fig = make()
                made.append((stem, caption, _save(fig, out, stem)))
            except Exception:
                errors.append((stem, traceback.format_exc().splitlines()[-1]))
            if bar:
                bar.advance(task)
    finally:
        if bar:
            bar.stop()
    movies = []
    if movie:
        for r in (r for r in store.runs() if r.complete and not r.parent and r.n_frames >= 2):
            name = f"movie_rotation_{r.id}.gif"
            try:
                figures.movie(r, out / name)
                movies.append((name, f"{figures.run_label(r)}: the {r.n_frames} frames, coloured by rotation"))
            except Exception:
                errors.append((name, traceback.format_exc().splitlines()[-1]))
    index = out / "index.html"
    verdicts = judge(store)
    import json

    (out / "verdicts.json").write_text(json.dumps({"store": store.path, "verdicts": verdicts}, indent=1, default=float))
    index.write_text(render(store, made, errors, movies, verdicts))
    if console is not None:
        for msg in store.broken.values():
            console.print(f"warning: {msg}; not in the report")
    return index


def _fmt(x, spec=".2f") -> str:
    return "n/a" if x is None or not np.isfinite(x) else format(x, spec)


def discrepancy_lines(runs) -> list[str]:
    """Per analysed run: from which distance the centres' normal strain follows each continuum
    reference (D ≤ THRESHOLD at every larger radius stored), cumulative and in shells, with D at
    the paper's 2.3 D_m and at the largest radius, and the sample's ε_xy/ε_a (the shear the walls
    cannot see)."""
    e = html.escape
    out = []
    for r in runs:
        if not r.complete or "analysis" not in r.g:
            continue
        parts = []
        for ref in cont.references_of_run(r):
            lo, c, d = cont.versus_distance(r, ("normal",), ref, "radius")
            if not len(c):
                continue
            slo, shi, sd = cont.versus_distance(r, ("normal",), ref, "shell")
            frm = cont.follows_from(c, d)
            sfrm = cont.follows_from(shi, sd) if len(shi) else None
            shell_at = f"{slo[list(shi).index(sfrm)]:g}–{sfrm:g}" if sfrm is not None else None
            note = ""
            if ref != "boundary":
                ratio = cont.shear_ratio(r, ref)
                if ratio is not None and len(ratio):
                    note = f" (ε<sub>xy</sub>/ε<sub>a</sub> = {np.nanmean(ratio):+.2f} ± {np.nanstd(ratio):.2f} per increment)"
            contact = cont.by_neighbours(r, ("normal",), ref).get("contact")
            parts.append(
                f"against {e(figures.REFERENCE_NAMES.get(ref, ref))}{note}: D = {_fmt(cont.at(c, d, 2.3))} at r ≤ 2.3 "
                f"D<sub>m</sub>, {_fmt(d[-1])} at r ≤ {c[-1]:g} D<sub>m</sub>; "
                + (
                    f"<b>follows from r ≤ {frm:g} D<sub>m</sub></b>"
                    if frm is not None
                    else f"<b>not within {cont.THRESHOLD:g} up to {c[-1]:g} D<sub>m</sub></b>"
                )
                + (
                    f", shells from {shell_at} D<sub>m</sub>"
                    if shell_at
                    else (f", no shell within {cont.THRESHOLD:g} (best {_fmt(np.nanmin(sd))})" if len(sd) else "")
                )
                + (f"; contact neighbours {_fmt(contact)}" if contact is not None else "")
            )
        if parts:
            out.append(
                f"<li>{e(figures.run_label(r))} — centres' compressive/extensive strain " + "; ".join(parts) + "</li>"
            )
    return out


STAT_NAMES = {
    "mean_abs_deg": "mean",
    "median_abs_deg": "median",
    "trimmed_mean_abs_deg": "5 % trimmed mean",
    "rattler_share": "rattlers' share of Σ|θ|",
}
POP_NAMES = {"all": "every grain", "never_rattler": "never rattlers", "interior": "away from the walls"}
# which converged statistic the headline quotes first (the never-rattlers measure the contact
# network, a rattler's spin its own free flight)
PREFERENCE = [
    ("median_abs_deg", "never_rattler"),
    ("trimmed_mean_abs_deg", "never_rattler"),
    ("mean_abs_deg", "never_rattler"),
    ("median_abs_deg", "all"),
    ("median_abs_deg", "interior"),
    ("trimmed_mean_abs_deg", "all"),
    ("mean_abs_deg", "interior"),
    ("mean_abs_deg", "all"),
]


def converged_statistics(runs) -> tuple[list[tuple[str, str]], list[dict]]:
    """(the (statistic, population) converged with the loading rate in every rate family of the
    store, in ``PREFERENCE`` order; every family's comparison rows)."""
    fams = rate_mod.families(runs)
    rows = [dict(row, family=f) for f in fams for row in rate_mod.compare(f)]
    ok = [
        key
        for key in PREFERENCE
        if fams and all(row["converged"] for row in rows if (row["statistic"], row["population"]) == key)
    ]
    return ok, rows


def rotation_lines(runs, study=None) -> list[str]:
    """Per main run of ``study`` (default: ``runs``) at 20 %: the rotation statistics of every
    population and the rattlers' share; first, the statistics converged with the loading rate in
    the rate families of ``runs`` (or that the store cannot say)."""
    e = html.escape
    ok, rows = converged_statistics(runs)
    out = []
    if rows:
        fams = {id(r["family"]): r["family"] for r in rows}
        desc = "; ".join(
            f"{material_of(f['params'])} ({f['params']['sample']['n_grains']} grains, "
            f"{len(next(iter(f['runs'].values())))} seeds, speeds {', '.join(f'{v:g}' for v in f['velocities'])} m/s)"
            for f in fams.values()
        )
        conv = ", ".join(f"{STAT_NAMES[s]} of {POP_NAMES[p]}" for s, p in ok) or "none"
        out.append(
            f"<li>Rotation statistics converged with the loading rate (within {rate_mod.TOLERANCE:.0%} between "
            f"the two slowest speeds of every family: {e(desc)}): <b>{e(conv)}</b>. A grain that loses its "
            "contacts keeps its spin (rolling dissipates nothing between rigid grains), so its rotation grows "
            "with time, not strain: a statistic it weighs follows the loading rate (table below).</li>"
        )
    else:
        out.append(
            "<li>Rotation statistics against the loading rate: no rate family in this store "
            "(<code>gkin sweep workflows/quasistatic.toml --store STORE</code> adds one), so no statistic is "
            "known to be converged.</li>"
        )
    for r in (r for r in (study or runs) if r.complete and not r.parent and "analysis/run/rotation" in r.g):
        d = r.analysis("run/rotation")
        k = int(np.argmin(np.abs(d["axial_strain"] - 0.2)))
        lead = ""
        if ok and "mean_abs_deg" in d:
            s_, p_ = ok[0]
            pops = str(d["populations"]).split(",")
            measured = {material_of(row["family"]["params"]) for row in rows}
            where = (
                "converged with the loading rate for this material"
                if material_of(r.params) in measured
                else f"converged for {', '.join(sorted(measured))}; the loading rate was not varied for "
                f"{material_of(r.params)}"
            )
            lead = f"<b>{d[s_][pops.index(p_), k]:.1f}°</b> ({STAT_NAMES[s_]} of the {POP_NAMES[p_]}, {e(where)}); "
        detail = ""
        if "mean_abs_deg" in d:
            pops = str(d["populations"]).split(",")
            detail = "; ".join(
                f"{POP_NAMES[p]} ({int(d['population_size'][i, k])}): mean {d['mean_abs_deg'][i, k]:.1f}°, median "
                f"{d['median_abs_deg'][i, k]:.1f}°, trimmed {d['trimmed_mean_abs_deg'][i, k]:.1f}°"
                for i, p in enumerate(pops)
            )
            detail += (
                f"; grains that were rattlers at some frame ({d['ever_rattler_fraction'][k]:.0%}) carry "
                f"{d['rattler_share'][k]:.0%} of Σ|θ|"
            )
        out.append(
            f"<li>|rotation| of {e(figures.run_label(r))} at ε<sub>a</sub> = {d['axial_strain'][k]:.1%}: {lead}"
            f"{detail}; {int(d['grains_beyond_360_deg'][k])} of {r.n_grains} grains past a full turn</li>"
        )
    return out


RATES_HEADER = (
    "material, grains",
    "population",
    "statistic",
    "at ε_a",
    "slower by",
    "value (mean over seeds)",
    "change",
    "converged",
)


def rate_rows(runs) -> list[list[str]]:
    """The comparison of every rotation statistic between the loading rates: a row per family,
    population and statistic (columns ``RATES_HEADER``)."""
    _, rows = converged_statistics(runs)
    out = []
    for row in rows:
        f = row["family"]
        out.append(
            [
                f"{material_of(f['params'])}, {f['params']['sample']['n_grains']}",
                POP_NAMES[row["population"]],
                STAT_NAMES[row["statistic"]],
                f"{row['axial_strain']:.1%}",
                " / ".join(f"{x:g}×" for x in row["slowdown"]),
                " / ".join(f"{m:.3g}" for m in row["mean"]),
                " / ".join(f"{c:+.0%}" for c in row["change"]),
                "yes" if row["converged"] else "no",
            ]
        )
    return out


def material_of(params: dict) -> str:
    shape = params.get("sample", {}).get("shape", "disk")
    mat = {"disk": "disks", "polygon": "polygons", "elongated": "elongated"}.get(shape, shape)
    return f"{str(params.get('engine', 'dem')).upper()} {mat}"


def sliding_lines(runs) -> list[str]:
    """Per run with ``run/sliding``: where the sliding counts, the fraction sliding and all
    contacts peak (the counts follow the texture when the two last differ)."""
    e = html.escape
    out = []
    for r in (r for r in runs if r.complete and "analysis/run/sliding" in r.g):
        d = r.analysis("run/sliding")
        th = np.asarray(d["orientation_deg"])
        cnt = np.asarray(d["sliding"])[1:].mean(axis=0)
        allc = np.asarray(d["contacts"])[1:].sum(axis=0)
        with np.errstate(invalid="ignore", divide="ignore"):
            frac = np.asarray(d["sliding"])[1:].sum(axis=0) / allc

        def peaks(y):  # the largest bin in each half of [0°, 180°)
            y = np.nan_to_num(np.asarray(y, dtype=float), nan=-np.inf)
            h = len(y) // 2
            return f"{th[int(np.argmax(y[:h]))]:g}° / {th[h + int(np.argmax(y[h:]))]:g}°"

        if not np.isfinite(cnt).any() or cnt.sum() == 0:
            continue
        out.append(
            f"<li>{e(figures.run_label(r))}: sliding contacts ({e(str(d.get('definition', 'Coulomb limit')))}) peak "
            f"at {peaks(cnt)}; the fraction sliding at {peaks(frac)}; every contact at {peaks(allc)} (largest "
            f"bin {allc.max() / allc.mean():.2f}× the mean)</li>"
        )
    return out


def volumetric_lines(runs) -> list[str]:
    e = html.escape
    out = []
    for r in (r for r in runs if r.complete and "analysis/run/volumetric" in r.g):
        d = r.analysis("run/volumetric")
        word = "dilatant" if d["dilatant"] else "contractant"
        to = d.get("dilatancy_to_strain", d["axial_strain"][-1])
        dv = d.get("volumetric_change", float("nan"))
        halves = ""
        if "half_dilatancy_rate" in d:
            hr, hf, ht = d["half_dilatancy_rate"], d["half_from_strain"], d["half_to_strain"]
            hv = d["half_volumetric_change"]
            halves = "; halves: " + ", ".join(
                f"{hf[i]:.2%}–{ht[i]:.2%} {hr[i]:+.2f} ({'dilatant' if hr[i] > 0 else 'contractant'}, "
                f"Δ ln A {hv[i]:+.2%})"
                for i in range(len(hr))
            )
            if len(hr) == 2 and (hr[0] > 0) != (hr[1] > 0):
                halves += " — <b>the verdict depends on the window</b>"
        out.append(
            f"<li>{e(figures.run_label(r))}: <b>{word}</b> over ε<sub>a</sub> = "
            f"{d['dilatancy_from_strain']:.1%}–{to:.1%}: Δ ln(A/A₀) = {dv:+.2%}, "
            f"Δε<sub>v</sub>/Δε<sub>a</sub> = {d['dilatancy_rate']:+.2f} (true area W·H){halves}</li>"
        )
    return out


def ensemble_lines(grps) -> list[str]:
    """One line per ensemble of at least figures.BAND_MIN replicas: its headline quantities as
    mean [95 % interval] over the replicas (gkin.analysis.ensemble); the per-run lines below are
    its first replica's."""
    from gkin.analysis.ensemble import interval_text

    e = html.escape
    out = []
    for g in (g for g in grps if g.band):
        s, b = g.entry("summary"), g.entry("bootstrap")
        if s is None:
            continue
        parts = []

        def t(name, index=(), fmt="{:.2f}", unit=""):
            if f"{name}_mean" not in s:
                return None
            get = (
                (lambda k: float(np.asarray(s[f"{name}_{k}"])[index]))
                if index != ()
                else (lambda k: float(s[f"{name}_{k}"]))
            )
            return interval_text(get("mean"), get("lo"), get("hi"), fmt) + unit

        k23 = int(np.argmin(np.abs(np.asarray(s["radius_c"]) - 2.3))) if "radius_c" in s else 0
        at = f"at ε_a = {float(s['rotation_strain_mean']):.0%}" if "rotation_strain_mean" in s else ""
        for label, name, index, fmt, unit in (
            (f"mean |θ| of every grain {at}", "rotation_mean_abs_deg", 0, "{:.1f}", "°"),
            ("median |θ| of the never-rattlers", "rotation_median_abs_deg", 1, "{:.1f}", "°"),
            ("Δε_v/Δε_a", "dilatancy_rate", (), "{:+.2f}", ""),
            ("peak friction", "peak_friction_angle_deg", (), "{:.1f}", "°"),
            ("D at r ≤ 2.3 D_m against the walls", "discrepancy_radius", (0, k23), "{:.2f}", ""),
            ("against the sample's fit", "discrepancy_radius", (1, k23), "{:.2f}", ""),
        ):
            txt = t(name, index, fmt, unit)
            if txt is not None:
                parts.append(f"{label} {txt}")
        if b is not None and "follows_radius" in b:
            f = np.asarray(b["follows_radius"])
            parts.append(
                "follows the sample's fit from r ≤ "
                + interval_text(f[1, 0], f[1, 1], f[1, 2], "{:g}").replace("inf", "∞")
                + " D_m (bootstrap)"
            )
        out.append(f"<li><b>{e(g.label)}</b>: {e('; '.join(parts))}</li>")
    return out


def rest_lines(runs) -> list[str]:
    """Whether frame 0 of every main run is at rest (mean velocity < 1 %, rms spin·R < 5 % of the
    loading speed): one line, the largest of each, and every run that is not."""
    from gkin.analysis.state import state_at

    e = html.escape
    rows = []
    for r in (r for r in runs if r.complete and not r.parent and r.n_frames):
        st = state_at(r, 0)
        if np.isfinite(st.get("mean_velocity", np.nan)):
            rows.append((r, st["mean_velocity"], st["rms_spin"]))
    if not rows:
        return []
    bad = [f"{e(figures.run_label(r))} ({v:.1e}, {w:.1e})" for r, v, w in rows if not (v < 0.01 and w < 0.05)]
    worst_v = max(rows, key=lambda t: t[1])
    worst_w = max(rows, key=lambda t: t[2])
    head = (
        f"every main run ({len(rows)}) starts at rest"
        if not bad
        else f"<b>{len(bad)} of {len(rows)} main runs do not start at rest</b>: {'; '.join(bad)}"
    )
    return [
        f"<li>Frame 0: {head} — the grains' mean velocity at most {worst_v[1]:.1e} "
        f"({e(figures.run_label(worst_v[0]))}) and their rms spin·R at most {worst_w[2]:.1e} "
        f"({e(figures.run_label(worst_w[0]))}) of the loading speed (at rest: below 1e-2 and 5e-2)</li>"
    ]


def study_runs(runs) -> list:
    """The runs the per-run headline lines are about: those outside the store's rate families
    (which the rate table shows), or every run when all are in one."""
    members = {r.id for f in rate_mod.families(runs) for rs in f["runs"].values() for r in rs}
    rest = [r for r in runs if r.id not in members]
    return rest or list(runs)


def increment_lines(runs) -> list[str]:
    e = html.escape
    out = []
    for r in (r for r in runs if r.complete and _complete_entry(r, "run/increment_convergence")):
        d = r.analysis("run/increment_convergence")
        forms = str(d["forms"]).split(",")
        size = d["increment_strain"]
        ok = np.flatnonzero(np.isfinite(size))
        if len(ok) < 2:
            continue
        ex, li = forms.index("exact"), forms.index("linear")
        dn, ds = d["difference_normal"], d["difference_shear"]

        def moves(i):
            return ", ".join(f"{size[j]:.2%}: {dn[i, j]:.2f} / {ds[i, j]:.2f}" for j in ok[1:])

        rt = forms.index("rate")
        out.append(
            f"<li>{e(figures.run_label(r))}: contact-point curves per unit ΔH/H (normal / shear) move from "
            f"those of {size[ok[0]]:.2%} increments by {moves(li)} in first order, {moves(ex)} with exact "
            f"rotations (which follow the material points that touched: opened by R(δθ<sub>m</sub>² + "
            f"δθ<sub>n</sub>²)/2|l|); at {size[ok[0]]:.2%} the first-order and rate forms are "
            f"{d['form_gap_normal'][li]:.2f} and {d['form_gap_normal'][rt]:.2f} from the exact one's normal "
            f"curve (RMS over the bins / the continuum's RMS)</li>"
        )
    return out


VERDICT_COLOURS = {"reproduced": "#d4edda", "contradicted": "#f8d7da", "not decided": "#fff3cd"}


def _fmt_value(x, distance: bool = False) -> str:
    """A verdict table's number: ∞ of a distance (never within the threshold) as 'beyond the
    largest radius stored'."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "—"
    if isinstance(x, float) and math.isinf(x):
        return ("> largest radius" if distance else "∞") if x > 0 else "−∞"
    return f"{x:.3g}"


VERDICT_HEADER = (
    "the paper says",
    "material",
    "gkin measures",
    "agrees with the paper",
    "estimate",
    "95 % interval",
    "replicas",
    "verdict",
)
RUNS_HEADER = (
    "run",
    "kind",
    "grains",
    "status",
    "parent",
    "frames",
    "wall s",
    "differs by (within its simulation)",
    "parameters",
    "note",
)


def verdict_rows(verdicts) -> list[dict]:
    """The verdicts on the paper's claims (:mod:`gkin.analysis.verdicts`): a row each, its
    cells (``VERDICT_HEADER`` but the last), the verdict, its reason and colour."""
    rows = []
    for v in verdicts:
        lo, hi = v["interval"]
        dist = v["claim"].startswith("centres_follow")
        interval = (
            f"[{_fmt_value(lo, dist)}, {_fmt_value(hi, dist)}]" if not (math.isnan(lo) or math.isnan(hi)) else "—"
        )
        region = f"[{_fmt_value(v['paper_region'][0])}, {_fmt_value(v['paper_region'][1])}]"
        cells = [
            v["statement"],
            v["material"] or "",
            v["quantity"],
            region,
            _fmt_value(v["estimate"], dist),
            interval,
            f"{v['replicas']} ({v['interval_kind']})",
        ]
        colour = VERDICT_COLOURS.get(v["verdict"], "#fff")
        rows.append({"cells": cells, "verdict": v["verdict"], "reason": v["reason"], "colour": colour})
    return rows


def run_rows(runs, flat: dict) -> list[dict]:
    """A row per run (``RUNS_HEADER``): its cells, every parameter, the last line of a failure."""
    differs = distinguishing(runs, flat)
    rows = []
    for r in runs:
        par = r.parent
        note = ""
        if r.status == "failed":
            note = ((r.attrs.get("error") or "").strip().splitlines()[-1:] or [""])[0]
        cells = [
            r.id,
            "branch" if par else "main",
            material(r),
            r.status,
            f"{par['run_id']}:{par['frame']}" if par else "",
            r.n_frames,
            f"{r.attrs.get('timings', {}).get('wall_s', float('nan')):.0f}",
            differs.get(r.id, ""),
        ]
        params = "\n".join(f"{k} = {v}" for k, v in sorted(flat[r.id].items()))
        rows.append({"cells": cells, "params": params, "note": note})
    return rows


def sample_rows(runs) -> list[list]:
    """The samples' state (``gkin.analysis.state``) at frame 0 and the last frame of each run."""
    from gkin.analysis.state import state_at, summary_cells

    rows = []
    for r in (r for r in runs if r.complete and r.n_frames):
        for k in sorted({0, r.n_frames - 1}):
            ea = float(r.series("axial_strain")[k])
            rows.append([figures.run_label(r), f"{k} ({ea:.1%})", *summary_cells(state_at(r, k))])
    return rows


def headline_lines(runs) -> list[str]:
    """The headline numbers, each an HTML list item from a stored analysis (module docstring)."""
    study = study_runs(runs)
    grps = figures.groups([r for r in study if r.complete])
    firsts = [g.runs[0] for g in grps]  # an ensemble's per-run lines: its first replica's
    return (
        rest_lines(runs)
        + ensemble_lines(grps)
        + rotation_lines(runs, firsts)
        + volumetric_lines(firsts)
        + discrepancy_lines(firsts)
        + sliding_lines(firsts)
        + increment_lines(firsts)
    )


_TEMPLATES = jinja2.Environment(
    loader=jinja2.PackageLoader("gkin.outputs", "templates"),
    autoescape=True,
    undefined=jinja2.StrictUndefined,
    keep_trailing_newline=True,
)


def render(store, made, errors, movies=(), verdicts=()) -> str:
    """index.html: ``templates/report.html`` filled with the store's data (figures ``made`` as
    (stem, caption, files), figures that failed, movies, verdicts)."""
    from gkin.analysis.state import SUMMARY

    runs = list(store.runs())
    flat = {r.id: flatten(r.params) for r in runs}
    not_ok = [r for r in runs if not r.complete]
    verdicts = list(verdicts)
    return _TEMPLATES.get_template("report.html").render(
        store_path=store.path,
        n_runs=len(runs),
        n_complete=len(runs) - len(not_ok),
        verdicts=verdict_rows(verdicts),
        verdict_header=VERDICT_HEADER,
        one_realisation=all(v["replicas"] < 2 for v in verdicts),
        headline=[Markup(line) for line in headline_lines(runs)],  # fragments this module escaped
        threshold=f"{cont.THRESHOLD:g}",
        samples=sample_rows(runs),
        samples_header=("run", "frame (ε_a)", *[h for _, h, _ in SUMMARY]),
        rates=rate_rows(runs),
        rates_header=RATES_HEADER,
        rate_tolerance=f"{rate_mod.TOLERANCE:.0%}",
        runs=run_rows(runs, flat),
        runs_header=RUNS_HEADER,
        not_complete=[f"{r.id}: {r.status}" for r in not_ok]
        + [f"{rid}: unreadable, left out — {msg}" for rid, msg in store.broken.items()],
        figures=[{"stem": stem, "caption": caption, "image": f[0], "link": f[1]} for stem, caption, f in made],
        movies=list(movies),
        errors=list(errors),
        made_at=datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC"),
        version=__version__,
        commit=commit(),
        run_versions=sorted(
            {
                f"gkin {v.get('gkin', '?')} ({v.get('gkin_commit', 'commit not recorded')})"
                for r in runs
                if isinstance(v := r.attrs.get("versions"), dict)
            }
        ),
    )
