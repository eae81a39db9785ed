"""``gkin report STORE --out DIR``: every figure the store's runs allow and a static index.html.

Headline numbers (each stated with its definition on the page):
- mean |rotation| at 20 % axial strain per material (main runs; at the frame nearest 20 %, or
  the last one when the run stops earlier — the strain is printed);
- dilatant or contractant per run/condition: the sign of Δε_v/Δε_a over the last 5 % of axial
  strain of a main run, or over the whole increment of a branch (ε_v = ln(A/A₀) of the true area
  between the walls, extension positive), with the window and Δε_v, from ``run/volumetric``;
- the convergence of the contact-point curves with increment size (``run/increment_convergence``);
- the samples: their state at frame 0 and at the last frame (``gkin.analysis.state``).
- the discrepancy of the centres' local field from the continuum — of its normal
  (compressive/extensive) component, the paper's criterion, and of both components —, at best
  and from the smallest c of the
  ``radius(c)`` neighbour definitions (centres variable) whose discrepancy — of the curves per
  unit axial strain averaged over the increments, as the figures show them — is within
  ``TOLERANCE`` (10 %) of the best c's: where the discrepancy stops improving with distance.
"""

from __future__ import annotations

import html
import traceback
from pathlib import Path

import numpy as np

from gkin import figures
from gkin.config import ConfigError, flatten
from gkin.store import open_store

TOLERANCE = 0.10


def _save(fig, out: Path, name: str) -> list[str]:
    files = []
    for ext in ("png", "svg"):
        p = out / f"{name}.{ext}"
        fig.savefig(p)
        files.append(p.name)
    return files


def _complete_entry(run, path: str) -> bool:
    key = f"analysis/{path}"
    return key in run.g and run.g[key].attrs.get("status") == "complete"


def smallest_matching_distance(run, tolerance: float = TOLERANCE, components=("normal", "shear")):
    c, d = figures.radius_discrepancy(run, components)
    ok = np.isfinite(d)
    if not ok.any():
        return None
    c, d = c[ok], d[ok]
    best = d.min()
    k = int(np.argmax(d <= (1 + tolerance) * best))
    return {"c": float(c[k]), "discrepancy": float(d[k]), "best_c": float(c[np.argmin(d)]), "best": float(best),
            "largest_c": float(c.max()), "contact": figures.discrepancy_by_neighbours(run, components).get("contact")}


def _distance_phrase(m) -> str:
    """Where the discrepancy stops improving with distance, or that it had not by the largest
    radius stored (the best c the largest: the smallest matching c then says little)."""
    if m["best_c"] < m["largest_c"]:
        return (f"<b>{m['best']:.2f}</b> at best (r ≤ {m['best_c']:g} D<sub>m</sub>), within {TOLERANCE:.0%} of it "
                f"from <b>r ≤ {m['c']:g} D<sub>m</sub></b> ({m['discrepancy']:.2f})")
    within = (f", within {TOLERANCE:.0%} of it from r ≤ {m['c']:g} D<sub>m</sub> ({m['discrepancy']:.2f})"
              if m["c"] < m["best_c"] else "")
    return (f"<b>{m['best']:.2f}</b> at r ≤ {m['best_c']:g} D<sub>m</sub>, the largest radius stored, still "
            f"decreasing there (no plateau within the radii stored){within}")


def material(r) -> str:
    """'DEM disks', 'CD polygons', …: the engine and the grains of a run."""
    p = r.params
    shape = p.get("sample", {}).get("shape", "disk")
    mat = {"disk": "disks", "polygon": "polygons", "elongated": "elongated"}.get(shape, shape)
    return f"{str(r.attrs.get('engine', p.get('engine', 'dem'))).upper()} {mat}"


def distinguishing(runs, flat: dict) -> dict[str, str]:
    """Per run, the parameters that tell it apart from the other runs of its simulation (same
    engine and grains), as 'key=value' with keys shortened to their last part."""
    groups: dict[str, list] = {}
    for r in runs:
        groups.setdefault(material(r), []).append(r)
    out = {}
    for group in groups.values():
        keys = sorted({k for r in group for k in flat[r.id]})
        vary = [k for k in keys if len({repr(flat[r.id].get(k)) for r in group}) > 1 and k != "branch.parent"]
        for r in group:
            out[r.id] = ", ".join(f"{k.rsplit('.', 1)[-1]}={flat[r.id].get(k)}" for k in vary
                                  if flat[r.id].get(k) is not None)
    return out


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

            combos = sorted({path.split("/", 1)[1] for kind, got in kinds.items() for label, path in got
                             if path.startswith("distribution/") and wanted(label)})
            if combos:
                disc = []
                for c in combos:
                    d = r.analysis(f"distribution/{c}")
                    if "discrepancy" in d:
                        disc.append(f"{c}: {float(np.nanmean(np.atleast_1d(d['discrepancy']))):.2f}")
                out.append((f"plugin_{_slug(plugin)}_strain_{r.id}",
                            f"Plugin {plugin} — local strain versus orientation, run {figures._label(r)} "
                            f"(discrepancy from the continuum: {'; '.join(disc) or 'n/a'})",
                            lambda r=r, combos=combos: figures.strain_vs_orientation(r, combos=combos)))
            estimates = sorted({path for label, path in kinds.get("estimator", set())
                                if wanted(label) and path.startswith("estimate/")})
            if estimates:
                out.append((f"plugin_{_slug(plugin)}_estimates_{r.id}",
                            f"Plugin {plugin} — its strain estimates per unit ΔH/H against the boundary's, "
                            f"run {figures._label(r)}",
                            lambda r=r, paths=estimates: figures.estimates(r, paths)))
            fields = sorted({path for label, path in kinds.get("estimator", set())
                             if wanted(label) and "per_grain" in r.g[f"analysis/{path}"].attrs.get("arrays", {})})
            for path in fields:
                out.append((f"plugin_{_slug(plugin)}_{_slug(path)}_{r.id}",
                            f"Plugin {plugin} — {path} per grain, last increment of {figures._label(r)}",
                            lambda r=r, path=path: figures.snapshot(r, -1, "entry", entry=path)))
    return out


def _slug(text: str) -> str:
    import re

    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_")


def plan(store, items=None) -> list[tuple[str, str, callable]]:
    """(file stem, caption, () -> Figure) for every figure the store's runs allow; ``items``
    (labels or plugin names) chooses which plugins' items get a section (default: all)."""
    runs = [r for r in store.runs() if r.complete and r.n_frames >= 2]
    main = [r for r in runs if not r.parent]
    with_analysis = [r for r in runs if "analysis" in r.g]
    chosen = items
    items = []
    if runs:
        items.append(("macro", "Stress ratio and volumetric strain versus axial strain (dilatancy at a glance)",
                      lambda: figures.macro_response(runs)))
    rot = [r for r in main if "analysis/run/rotation" in r.g]
    if rot:
        items.append(("rotation_histogram", "Fig. 4 — distribution of grain rotations at 20 % (or the last frame)",
                      lambda: figures.rotation_histogram(rot, at_strain=0.2)))
        items.append(("mean_rotation", "Fig. 5 — mean |rotation| versus axial strain",
                      lambda: figures.mean_rotation(rot)))
    sl = [r for r in with_analysis if "analysis/run/sliding" in r.g]
    if sl:
        items.append(("sliding", "Fig. 8 — distribution of sliding contacts (|f_t| ≥ μ f_n) versus contact "
                      "orientation; below, the fraction of each bin's contacts that slide. Dashed: contact "
                      "dynamics' contacts slipping at the frame's last step (its stored forces are means over "
                      "the averaging window, at the limit only for a contact that slid all of it)",
                      lambda: figures.sliding_vs_orientation(sl)))
    cc = [r for r in with_analysis if "analysis/run/contact_changes" in r.g]
    if cc:
        items.append(("contact_changes", "Contacts lost and created versus orientation",
                      lambda: figures.contact_changes(cc)))
    dd = [r for r in with_analysis if len(figures.radius_discrepancy(r)[0])]
    if dd:
        items.append(("discrepancy", "Discrepancy of the local field from the continuum versus r/D_m",
                      lambda: figures.discrepancy_vs_distance(dd)))
    for r in with_analysis:
        if figures.distribution_entries(r):
            items.append((f"strain_{r.id}", f"Figs. 3/6/7 — local strain versus orientation, run {figures._label(r)}",
                          lambda r=r: figures.strain_vs_orientation(r)))
            items.append((f"strain_polar_{r.id}", f"The same as rose diagrams, run {figures._label(r)}",
                          lambda r=r: figures.strain_vs_orientation(r, polar=True)))
    for r in (r for r in with_analysis if _complete_entry(r, "run/increment_convergence")):
        items.append((f"convergence_{r.id}", f"Contact-point curves (eq. 1) versus increment size, run "
                      f"{figures._label(r)}", lambda r=r: figures.increment_convergence(r)))
    items.extend(plugin_sections(with_analysis, chosen))
    for r in main:
        items.append((f"snapshot_rotation_{r.id}", f"Last frame of {figures._label(r)}: rotations and force chains",
                      lambda r=r: figures.snapshot(r, -1, "rotation")))
        items.append((f"snapshot_nonaffine_{r.id}", f"Last frame of {figures._label(r)}: non-affine displacement",
                      lambda r=r: figures.snapshot(r, -1, "nonaffine")))
    return items


def build(store_path: str, out: str | Path, *, progress: bool = True, console=None, items=None,
          movie: bool = False) -> Path:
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
                movies.append((name, f"{figures._label(r)}: the {r.n_frames} frames, coloured by rotation"))
            except Exception:
                errors.append((name, traceback.format_exc().splitlines()[-1]))
    index = out / "index.html"
    index.write_text(_html(store, made, errors, movies))
    if console is not None:
        for msg in store.broken.values():
            console.print(f"warning: {msg}; not in the report")
    return index


def _html(store, made, errors, movies=()) -> str:
    runs = list(store.runs())
    flat = {r.id: flatten(r.params) for r in runs}
    e = html.escape
    rows = []
    differs = distinguishing(runs, flat)
    for r in runs:
        par = r.parent
        note = ""
        if r.status == "failed":
            note = (r.attrs.get("error") or "").strip().splitlines()[-1:] or [""]
            note = note[0]
        params = "\n".join(f"{k} = {v}" for k, v in sorted(flat[r.id].items()))
        cells = [r.id, "branch" if par else "main", material(r), r.status,
                 f"{par['run_id']}:{par['frame']}" if par else "", r.n_frames,
                 f"{r.attrs.get('timings', {}).get('wall_s', float('nan')):.0f}", differs.get(r.id, "")]
        rows.append("<tr>" + "".join(f"<td>{e(str(v))}</td>" for v in cells)
                    + f"<td><details><summary>all</summary><pre>{e(params)}</pre></details></td>"
                    + f"<td>{e(note)}</td></tr>")
    head = "".join(f"<th>{e(h)}</th>" for h in ("run", "kind", "grains", "status", "parent", "frames", "wall s",
                                                 "differs by (within its simulation)", "parameters", "note"))
    # headline numbers
    lines = []
    for r in (r for r in runs if r.complete and not r.parent and "analysis/run/rotation" in r.g):
        d = r.analysis("run/rotation")
        k = int(np.argmin(np.abs(d["axial_strain"] - 0.2)))
        extra = ""
        if "median_abs_rotation_deg" in d:
            extra = (f" (median {d['median_abs_rotation_deg'][k]:.1f}°; {int(d['grains_beyond_360_deg'][k])} of "
                     f"{r.n_grains} grains past a full turn)")
        lines.append(f"<li>mean |rotation| of {e(figures._label(r))}: <b>{d['mean_abs_rotation_deg'][k]:.1f}°</b> "
                     f"at ε<sub>a</sub> = {d['axial_strain'][k]:.1%}{extra}</li>")
    for r in (r for r in runs if r.complete and "analysis/run/volumetric" in r.g):
        d = r.analysis("run/volumetric")
        word = "dilatant" if d["dilatant"] else "contractant"
        to = d.get("dilatancy_to_strain", d["axial_strain"][-1])
        dv = d.get("volumetric_change", float("nan"))
        lines.append(f"<li>{e(figures._label(r))}: <b>{word}</b> over ε<sub>a</sub> = "
                     f"{d['dilatancy_from_strain']:.1%}–{to:.1%}: Δ ln(A/A₀) = {dv:+.2%}, "
                     f"Δε<sub>v</sub>/Δε<sub>a</sub> = {d['dilatancy_rate']:+.2f} (true area W·H)</li>")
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

        lines.append(f"<li>{e(figures._label(r))}: contact-point curves per unit ΔH/H (normal / shear) "
                     f"move from those of {size[ok[0]]:.2%} increments by {moves(ex)} with exact rotations, "
                     f"{moves(li)} in first order; at {size[ok[0]]:.2%} the two forms differ by "
                     f"{d['form_gap_normal'][li]:.2f} / {d['form_gap_shear'][li]:.2f} (RMS over the bins / the "
                     f"continuum's RMS)</li>")
    for r in (r for r in runs if r.complete and "analysis" in r.g):
        m = smallest_matching_distance(r, components=("normal",))
        both = smallest_matching_distance(r)
        if m and both:
            extra = f", contact neighbours {m['contact']:.2f}" if m.get("contact") is not None else ""
            lines.append(f"<li>{e(figures._label(r))}: discrepancy of the centres' compressive/extensive field from "
                         f"the continuum {_distance_phrase(m)}{extra}; normal and shear together "
                         f"{both['best']:.2f} at best (r ≤ {both['best_c']:g} D<sub>m</sub>)</li>")
    from gkin.analysis.state import SUMMARY, state_at, summary_cells

    srows = []
    for r in (r for r in runs if r.complete and r.n_frames):
        for k in sorted({0, r.n_frames - 1}):
            st = state_at(r, k)
            ea = float(r.series("axial_strain")[k])
            srows.append("<tr>" + "".join(f"<td>{e(str(v))}</td>" for v in (
                figures._label(r), f"{k} ({ea:.1%})", *summary_cells(st))) + "</tr>")
    shead = "".join(f"<th>{e(h)}</th>" for h in ("run", "frame (ε_a)", *[h for _, h, _ in SUMMARY]))
    samples = (f"<h2>Samples</h2><table><tr>{shead}</tr>{''.join(srows)}</table>"
               "<p style='font-size:12px'>φ: solid fraction (true grain areas / box between the walls); Z, Z*: "
               "coordination number, with and without rattlers (grains with fewer than 2 contacts); H/W: "
               "aspect ratio; a = 2|⟨e<sup>2iθ</sup>⟩| over contact normals; |⟨e<sup>2iφ</sup>⟩| over polygons' "
               "long axes; |ψ₆|: hexatic order (disks); I = ε̇ d √(ρ/p): inertial number; gap/d, worst/d: "
               "mean and least signed gap of the contacts over the mean diameter (negative: overlap).</p>"
               if srows else "")
    figs = "".join(
        f"<figure><a href='{e(files[1])}'><img src='{e(files[0])}' alt='{e(stem)}'></a>"
        f"<figcaption>{e(caption)}</figcaption></figure>" for stem, caption, files in made)
    errs = "".join(f"<li>{e(stem)}: {e(msg)}</li>" for stem, msg in errors)
    not_ok = [r for r in runs if not r.complete]
    bad = "".join(f"<li>{e(r.id)}: {e(r.status)}</li>" for r in not_ok)
    bad += "".join(f"<li>{e(rid)}: unreadable, left out — {e(msg)}</li>" for rid, msg in store.broken.items())
    return f"""<!doctype html>
<html><head><meta charset="utf-8"><title>gkin report — {e(store.path)}</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:2em auto;color:#222}}
table{{border-collapse:collapse;font-size:13px}}td,th{{border:1px solid #ccc;padding:3px 6px}}
figure{{display:inline-block;width:48%;margin:0.5%;vertical-align:top}}img{{width:100%}}
figcaption{{font-size:13px}}</style></head><body>
<h1>gkin report</h1><p>Store <code>{e(store.path)}</code>: {len(runs)} runs, {len(runs) - len(not_ok)} complete.</p>
<h2>Headline numbers</h2><ul>{''.join(lines) or '<li>none: no analysed run</li>'}</ul>
<p style="font-size:12px">Definitions: rotations since the start of compression; dilatant when
Δε<sub>v</sub>/Δε<sub>a</sub> &gt; 0 over the stated window (the last 5 % of axial strain of a main run,
the whole increment of a branch; ε<sub>v</sub> = ln(A/A₀) of the true area W·H between the walls,
extension positive, and Δε<sub>a</sub> = ln(H<sub>start</sub>/H<sub>end</sub>) in the rate); local strain curves are per unit axial strain (each increment divided by its
ΔH/H, the increment's axial strain in the configuration it starts from), contact points by eq. 1
with exact finite rotations, a pair touching at two points
counted once at their midpoint;
the smallest r/D<sub>m</sub> is the smallest radius(c) definition whose discrepancy is within
{TOLERANCE:.0%} of the best one's (discrepancy: RMS difference, over the orientation bins, of the local
field's bin means and those of the uniform-strain prediction (eq. 9) over the same pairs, per unit axial
strain and averaged over the increments, divided by the prediction's RMS).</p>
{samples}
<h2>Runs</h2><table><tr>{head}</tr>{''.join(rows)}</table>
{f'<h2>Not complete</h2><ul>{bad}</ul>' if bad else ''}
<h2>Figures</h2>{figs or '<p>none</p>'}
{('<h2>Movies</h2>' + ''.join(f"<figure><img src='{e(n)}' alt='{e(n)}'><figcaption>{e(c)}</figcaption></figure>" for n, c in movies)) if movies else ''}
{f'<h2>Figures that failed</h2><ul>{errs}</ul>' if errs else ''}
<script>
// a self-check a reader's browser (and the tests' headless Chromium) runs: images that loaded
window.addEventListener("load", function () {{
  var imgs = Array.prototype.slice.call(document.images);
  document.body.setAttribute("data-images-loaded", imgs.filter(function (i) {{ return i.naturalWidth > 0; }}).length
                             + "/" + imgs.length);
}});
</script>
</body></html>
"""
