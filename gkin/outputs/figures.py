"""The paper's figures from a store (matplotlib, object-oriented: no pyplot state is used).

Every function takes stored :class:`gkin.store.Run` objects (analysis entries already
evaluated) and returns a :class:`matplotlib.figure.Figure`:

- :func:`strain_vs_orientation` — local normal (top) and shear (bottom) strain versus branch
  orientation, one curve per neighbour definition / local variable, the continuum curve overlaid
  (Figs. 3, 6, 7); ``polar=True`` draws the same as rose diagrams.
- :func:`rotation_histogram` (Fig. 4), :func:`mean_rotation` (Fig. 5), :func:`rotation_populations`
  (mean, median and trimmed mean of every grain, the never-rattlers and the interior).
- :func:`sliding_vs_orientation` (Fig. 8), :func:`contact_changes` (lost and created).
- :func:`macro_response` — stress ratio σ₁/σ₃ and volumetric strain versus axial strain.
- :func:`discrepancy_vs_distance` — which r/D_m makes the local field the continuum's, against
  each continuum reference, cumulative and in shells.
- :func:`snapshot` — the grains coloured by rotation or non-affine displacement, force chains
  as lines of width ∝ normal force.

Strains are in the store's convention (extension positive); the local strains of a distribution
are averaged over the chosen increments.
"""

from __future__ import annotations

import re
from contextlib import contextmanager

import numpy as np
from matplotlib import rc_context
from matplotlib.collections import EllipseCollection, LineCollection, PolyCollection
from matplotlib.figure import Figure

from gkin.analysis import continuum as disc
from gkin.analysis.continuum import distribution_entries
from gkin.analysis.distributions import bin_centres
from gkin.analysis.increment import increment_axial_strain
from gkin.analysis.statistics import POPULATIONS, rotation_edges

STYLE = {
    "font.size": 9,
    "axes.titlesize": 9,
    "axes.labelsize": 9,
    "legend.fontsize": 7,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "lines.linewidth": 1.3,
    "figure.dpi": 110,
    "savefig.bbox": "tight",
}
CONTINUUM = {"color": "black", "lw": 2.0, "ls": "--"}
# the local curves of one figure, each its own (two can coincide: see strain_vs_orientation)
CURVE_STYLES = [
    {"ls": "-", "marker": "."},
    {"ls": (0, (5, 2)), "marker": "x", "ms": 4},
    {"ls": "-.", "marker": "^", "ms": 3},
    {"ls": ":", "marker": "s", "ms": 3},
    {"ls": (0, (1, 1)), "marker": "d", "ms": 3},
    {"ls": "-", "marker": "v", "ms": 3},
]


@contextmanager
def house_style():
    with rc_context(STYLE):
        yield


def _figure(w=6.0, h=4.0) -> Figure:
    return Figure(figsize=(w, h), layout="constrained")


def run_label(run) -> str:
    """'DEM disks, free (id)' for a main run, 'DEM disks, blocked branch (id)' for a branch."""
    p = run.params
    b = p.get("branch")
    engine = p.get("engine", "dem")
    shape = p.get("sample", {}).get("shape", "disk")
    material = {"disk": "disks", "polygon": "polygons", "elongated": "elongated polygons"}.get(shape, shape)
    if b:
        return f"{engine.upper()} {material}, {b['condition']} branch ({run.id[:6]})"
    c = p.get("compression", {}).get("condition", "free")
    return f"{engine.upper()} {material}, {c} ({run.id[:6]})"


_entry = disc.entry
REFERENCE_STYLES = {
    "boundary": {"color": "black", "lw": 2.0, "ls": "--"},
    "sample": {"color": "0.45", "lw": 2.0, "ls": "-."},
    "interior": {"color": "0.65", "lw": 1.5, "ls": ":"},
}
REFERENCE_NAMES = {"boundary": "walls (boundary)", "sample": "sample's affine fit", "interior": "interior's affine fit"}


BAND_MIN = 3  # replicas from which a figure draws an ensemble's mean and 95 % band
ENSEMBLE_REFERENCES = ("boundary", "sample", "interior")  # the order of an ensemble summary's axis
BAND = {"alpha": 0.22, "lw": 0}


class Group:
    """What one curve of a figure stands for: an ensemble of at least ``BAND_MIN`` replicas
    with its stored entries (``summary`` and ``run/…``, :mod:`gkin.analysis.ensemble`: the
    mean is drawn with its 95 % band), or a single run."""

    def __init__(self, runs, g=None):
        self.runs, self.g = runs, g
        self.id = runs[0].id if g is None else g.attrs.get("key", runs[0].id)

    @property
    def n(self) -> int:
        return len(self.runs)

    @property
    def band(self) -> bool:
        return self.g is not None

    @property
    def label(self) -> str:
        lab = run_label(self.runs[0])
        return lab if not self.band else re.sub(r" \([^()]*\)$", f" ({self.n} replicas, 95 % band)", lab)

    def entry(self, path):
        """The ensemble's entry ``path`` (None when not stored)."""
        from gkin.store.entries import read_entry

        try:
            return read_entry(self, path)
        except Exception:
            return None


def groups(runs) -> list[Group]:
    """``runs`` as the curves of a figure (:class:`Group`): the replicas of one physics that
    number at least ``BAND_MIN`` and whose ensemble entries are stored for exactly them are one
    group; every other run is its own."""
    from gkin.store.ensembles import ensemble_key, ensemble_of

    by_key: dict[str, list] = {}
    for r in runs:
        by_key.setdefault(ensemble_key(r.params), []).append(r)
    out = []
    for members in by_key.values():
        g = ensemble_of(members[0]) if len(members) >= BAND_MIN else None
        ok = (
            g is not None
            and sorted(g.attrs.get("members", [])) == sorted(r.id for r in members)
            and "analysis/summary" in g
            and g["analysis/summary"].attrs.get("status") == "complete"
        )
        out.extend([Group(members, g)] if ok else [Group([r]) for r in members])
    return out


def _band(ax, x, d, key, index=(), **style):
    """Draw an ensemble entry's ``key`` mean with its ``_lo``/``_hi`` band; the line."""

    def get(suffix):
        return np.asarray(d[f"{key}_{suffix}"])[index] if index != () else np.asarray(d[f"{key}_{suffix}"])

    (line,) = ax.plot(x, get("mean"), **style)
    ax.fill_between(x, get("lo"), get("hi"), color=line.get_color(), **BAND)
    return line


def realisation_note(runs) -> str:
    """'' when every curve is an ensemble's, else what the curves without a band are."""
    single = [g for g in groups(runs) if not g.band]
    return (
        ""
        if not single
        else "one realisation per curve: no interval"
        if len(single) == len(groups(runs))
        else "curves without a band: one realisation, no interval"
    )


def _increment_strain(run, d) -> np.ndarray:
    """ΔH/H_a of each stored increment of an entry (its ``frames``)."""
    return disc.increment_strain(run, d)


def _mean_over(d, key, sel, scale=None):
    """Mean over the selected increments of an entry's (increment, bin) array, each increment
    divided by ``scale`` (its ΔH/H_a) when given."""
    v = d[key][sel]
    if scale is not None:
        v = v / scale[sel][:, None]
    with np.errstate(invalid="ignore"):
        return np.nanmean(v, axis=0) if np.any(sel) else np.full(d[key].shape[1], np.nan)


def _shear_note(run, sel=None) -> str:
    """'ε_xy/ε_a = m ± s' of the sample's affine fit over the increments, for a legend."""
    r = disc.shear_ratio(run, "sample")
    if r is None or not len(r):
        return ""
    r = r if sel is None else r[sel[: len(r)]] if len(sel) == len(r) else r
    return f", ε_xy/ε_a = {np.nanmean(r):+.2f} (±{np.nanstd(r):.2f} over increments)"


# Figs. 3/6/7's curves, the rate form first: eq. 1 is a rate (the paper's meaning), its first
# order next; the exact finite-rotation form follows the material points that touched, not the
# contact, and is opened by R(δθ_m² + δθ_n²)/(2|l|) per increment (a bias that fades only as the
# increment's rotations do)
DEFAULT_COMBOS = (
    "contact/contact_point_rate",
    "contact/contact_point_linear",
    "contact/centres",
    "radius(c=2.3)/centres",
    "contact/contact_point",
)
COMBO_NAMES = {
    "contact/contact_point_rate": "contact points, eq. 1 rate form",
    "contact/contact_point_linear": "contact points, eq. 1 first order",
    "contact/contact_point": "material points that touched (exact rotations; biased open)",
    "contact/centres": "centres of grains in contact",
    "radius(c=2.3)/centres": "centres, r ≤ 2.3 D_m",
}


def strain_vs_orientation_band(grp: Group, references=("boundary", "sample")) -> Figure:
    """Figs. 3, 6, 7 for an ensemble (a :class:`Group` with a band): each curve of
    :func:`strain_vs_orientation` as the mean over the replicas with its 95 % band (from the
    ensemble's ``summary``: each replica's curves per unit ΔH/H averaged over its increments)."""
    d = grp.entry("summary")
    combos = str(d["combos"]).split(",")
    th = np.asarray(d["orientation_deg"])
    with house_style():
        fig = _figure(6.0, 5.6)
        axes = [fig.add_subplot(2, 1, 1), fig.add_subplot(2, 1, 2)]
        for i, combo in enumerate(combos):
            style = CURVE_STYLES[i % len(CURVE_STYLES)]
            for ax, key in zip(axes, ("normal", "shear")):
                _band(ax, th, d, f"strain_{key}", (i,), label=COMBO_NAMES.get(combo, combo), **style)
        for ref in references:
            j = ENSEMBLE_REFERENCES.index(ref)
            for ax, key in zip(axes, ("normal", "shear")):
                _band(
                    ax,
                    th,
                    d,
                    f"continuum_{key}",
                    (j,),
                    label=f"continuum: {REFERENCE_NAMES.get(ref, ref)}",
                    **REFERENCE_STYLES.get(ref, {}),
                )
        for ax, name in zip(
            axes, ("compressive / extensive strain δl·n/|l| per unit ΔH/H", "shear strain δl·t/|l| per unit ΔH/H")
        ):
            ax.set_title(name)
            ax.set_xlabel("branch orientation (°)")
            ax.set_xlim(0, 180)
            ax.set_xticks(range(0, 181, 30))
        handles, labels = axes[0].get_legend_handles_labels()
        fig.legend(handles, labels, loc="outside lower center", ncols=2, fontsize=6.5)
        fig.suptitle(f"local strain vs orientation — {grp.label}", fontsize=10)
    return fig


def strain_vs_orientation(
    run, combos=None, increments=None, polar: bool = False, references=("boundary", "sample")
) -> Figure:
    """Figs. 3, 6, 7: local strain vs orientation for the given 'neighbours/variable' combos
    (default ``DEFAULT_COMBOS``: eq. 1's rate form first — eq. 1 is a rate —, then its first
    order, the centres of grains in contact and of neighbours within 2.3 D_m, and last the exact
    finite-rotation form, which follows the material points that touched and is biased open by
    R(δθ_m² + δθ_n²)/(2|l|): ``run/increment_convergence`` measures it), with the continuum curves
    of the ``references`` (the walls, the paper's; the sample's own affine fit, which sees the
    shear the walls cannot, its ε_xy/ε_a in the legend), **per unit axial strain**: each
    increment's bin means divided by its axial strain ΔH/H_a, then averaged over the chosen
    increments (default: all). Each curve has its own line style and marker: for disks the
    first-order form's normal curve is the centres' exactly (ω × r is normal to n)."""
    combos = combos or [c for c in DEFAULT_COMBOS if c in distribution_entries(run)]
    with house_style():
        fig = _figure(6.0, 5.6)
        kw = {"projection": "polar"} if polar else {}
        axes = [fig.add_subplot(2, 1, 1, **kw), fig.add_subplot(2, 1, 2, **kw)]
        cont = None
        for combo in combos:
            d = _entry(run, f"distribution/{combo}")
            if d is None:
                continue
            n = d["local_normal_mean"].shape[0]
            sel = np.zeros(n, bool)
            sel[list(range(n)) if increments is None else increments] = True
            th = d["orientation_deg"]
            x = np.radians(np.concatenate([th, th + 180])) if polar else th
            style = CURVE_STYLES[len(axes[0].lines) % len(CURVE_STYLES)]
            for ax, key in zip(axes, ("normal", "shear")):
                y = disc.mean_per_strain(run, d, f"local_{key}_mean", sel=sel)
                ax.plot(
                    x,
                    np.concatenate([y, y]) if polar else y,
                    label=COMBO_NAMES.get(combo, combo),
                    **(style if not polar else {"ls": style["ls"]}),
                )
            cont, csel = d, sel
        if cont is not None:
            th = cont["orientation_deg"]
            x = np.radians(np.concatenate([th, th + 180])) if polar else th
            for ref in references:
                note = (
                    _shear_note(run, csel) if ref == "sample" else " (normal strains only)" if ref == "boundary" else ""
                )
                for ax, key in zip(axes, ("normal", "shear")):
                    y = disc.mean_per_strain(run, cont, f"continuum_{key}", ref, csel)
                    if y is None:
                        break
                    ax.plot(
                        x,
                        np.concatenate([y, y]) if polar else y,
                        label=f"continuum: {REFERENCE_NAMES.get(ref, ref)}{note}",
                        **REFERENCE_STYLES.get(ref, {}),
                    )
            fr = np.asarray(cont["frames"])[csel]
            ea = run.series("axial_strain")
            span = (
                f"increments of {np.mean(ea[fr[:, 1]] - ea[fr[:, 0]]):.2%} over ε_a "
                f"{max(ea[fr[0, 0]], 0.0) + 0.0:.1%}–{ea[fr[-1, 1]]:.1%}"
            )
        else:
            span = ""
        for ax, name in zip(
            axes, ("compressive / extensive strain δl·n/|l| per unit ΔH/H", "shear strain δl·t/|l| per unit ΔH/H")
        ):
            ax.set_title(name + ("\n(radius: the value; dashed circle: 0)" if polar else ""))
            if polar:  # the radial axis starts at the smallest value, not at 0: 0 is drawn and named
                t = np.linspace(0, 2 * np.pi, 181)
                ax.plot(t, np.zeros_like(t), color="0.4", ls="--", lw=0.8)
            if not polar:
                ax.set_xlabel("branch orientation (°)")
                ax.set_xlim(0, 180)
                ax.set_xticks(range(0, 181, 30))
        handles, labels = axes[0].get_legend_handles_labels()
        fig.legend(handles, labels, loc="outside lower center", ncols=2, fontsize=6.5)
        fig.suptitle(f"local strain vs orientation — run {run_label(run)}\n{span}", fontsize=10)
    return fig


def estimates(run, paths, reference: str = "estimator/boundary") -> Figure:
    """Strain estimates (stored ``estimate/…`` or ``estimator/…`` entries) per unit axial strain
    of each increment, δε_xx and δε_yy versus ε_a, with the ``reference`` estimator's in black."""
    ea = run.series("axial_strain")
    with house_style():
        fig = _figure(6.0, 4.5)
        axes = [fig.add_subplot(2, 1, 1), fig.add_subplot(2, 1, 2)]
        for path in [*paths, reference]:
            d = _entry(run, path)
            if d is None or "strain" not in d:
                continue
            fr = np.asarray(d["frames"])
            dea = increment_axial_strain(ea, fr[:, 0], fr[:, 1])
            mid = 0.5 * (ea[fr[:, 0]] + ea[fr[:, 1]])
            style = CONTINUUM if path == reference else {"marker": "."}
            for ax, (i, name) in zip(axes, ((0, "δε_xx"), (1, "δε_yy"))):
                ax.plot(mid, np.asarray(d["strain"])[:, i, i] / dea, label=path, **style)
                ax.set_ylabel(f"{name} / (ΔH/H)")
        axes[1].set_xlabel("axial strain ε_a")
        axes[0].legend(loc="best", fontsize=7)
        fig.suptitle(f"strain estimates — run {run_label(run)}", fontsize=10)
    return fig


def increment_convergence(run) -> Figure:
    """Contact-point curves (eq. 1) per unit axial strain at the increment sizes of
    ``run/increment_convergence``: the rate form (velocities at each increment's first frame),
    the first-order form at each size, and the exact finite-rotation form at each size — labelled
    as what it follows, the material points that touched, opened by R(δθ_m² + δθ_n²)/(2|l|)."""
    d = run.analysis("run/increment_convergence")
    forms = str(d["forms"]).split(",")
    th = d["orientation_deg"]
    size = d["increment_strain"]
    with house_style():
        fig = _figure(6.0, 5.6)
        axes = [fig.add_subplot(2, 1, 1), fig.add_subplot(2, 1, 2)]
        for ax, key in zip(axes, ("normal_per_strain", "shear_per_strain")):
            ax.plot(th, d[key][forms.index("rate"), 0], color="k", lw=2, label="eq. 1, rate form (velocities)")
            for j in range(len(size)):
                if np.isfinite(size[j]):
                    ax.plot(
                        th,
                        d[key][forms.index("linear"), j],
                        marker=".",
                        label=f"eq. 1, first order, Δε_a = {size[j]:.2%}",
                    )
            for j in range(len(size)):
                if np.isfinite(size[j]):
                    ax.plot(
                        th,
                        d[key][forms.index("exact"), j],
                        ls=":",
                        lw=1,
                        label=f"material points (exact rotations), Δε_a = {size[j]:.2%}",
                    )
            ax.set_xlim(0, 180)
            ax.set_xticks(range(0, 181, 30))
        axes[0].set_title("contact points: δc·n/|l| per unit ΔH/H")
        axes[1].set_title("δc·t/|l| per unit ΔH/H")
        axes[1].set_xlabel("branch orientation (°)")
        fig.legend(*axes[0].get_legend_handles_labels(), loc="outside lower center", ncols=2, fontsize=6.5)
        fig.suptitle(f"convergence with increment size — run {run_label(run)}", fontsize=10)
    return fig


def rotation_histogram(runs, at_strain: float | None = None, coverage: float = 0.99) -> Figure:
    """Fig. 4: distribution of grain rotations (since the start of compression), one per run.
    The histograms cover every grain; the view spans ±180° or, wider, the ``coverage`` fraction
    of each run's grains, and each label counts the grains beyond the view and the extreme. An
    ensemble of ≥ ``BAND_MIN`` replicas: the mean over the replicas of each 5° bin's fraction
    (bins common to them, covering every grain of every replica) with its 95 % t band."""
    from gkin.analysis.ensemble import t_interval

    with house_style():
        fig = _figure(5.5, 3.8)
        ax = fig.add_subplot()
        view = 180.0
        drawn = []  # (step patch, rotations in degrees)
        single = []
        for grp in groups(runs):
            if not grp.band:
                single.append(grp.runs[0])
                continue
            rels, strains = [], []
            for run in grp.runs:
                ea, rot = run.series("axial_strain"), run.series("rotation")
                k = len(ea) - 1 if at_strain is None else int(np.argmin(np.abs(ea - at_strain)))
                rels.append(np.degrees(rot[k] - rot[0]))
                strains.append(ea[k])
            edges = rotation_edges(np.concatenate(rels))
            fr = np.array([np.histogram(r, bins=edges)[0] / max(len(r), 1) for r in rels])
            st = t_interval(fr)
            patch = ax.stairs(st["mean"], edges, label=f"{grp.label} at ε_a = {np.mean(strains):.1%}")
            ax.stairs(st["hi"], edges, baseline=st["lo"], fill=True, alpha=BAND["alpha"], color=patch.get_edgecolor())
            allrel = np.concatenate(rels)
            view = max(view, 30.0 * np.ceil(np.quantile(np.abs(allrel), coverage) / 30.0))
            drawn.append((patch, allrel))
        for run in single:
            d = _entry(run, "run/rotation")
            if d is None:
                continue
            ea = run.series("axial_strain")
            rot = run.series("rotation")
            if at_strain is None:  # the stored histogram (its edges cover every grain)
                k, edges, h = int(d["histogram_frame"]), d["histogram_edges_deg"], d["histogram"]
            else:
                k = int(np.argmin(np.abs(ea - at_strain)))
                edges = rotation_edges(np.degrees(rot[k] - rot[0]))
                h, _ = np.histogram(np.degrees(rot[k] - rot[0]), bins=edges)
            rel = np.degrees(rot[k] - rot[0])
            view = max(view, 30.0 * np.ceil(np.quantile(np.abs(rel), coverage) / 30.0))
            drawn.append((ax.stairs(h / max(h.sum(), 1), edges, label=f"{run_label(run)} at ε_a = {ea[k]:.1%}"), rel))
        for patch, rel in drawn:
            out = int(np.count_nonzero(np.abs(rel) > view))
            if out:
                patch.setrun_label(
                    f"{patch.getrun_label()}; {out} beyond ±{view:.0f}° (extreme {rel[np.argmax(np.abs(rel))]:.0f}°)"
                )
        ax.set_xlim(-view, view)
        ax.set_xlabel("rotation (°)")
        ax.set_ylabel("fraction of grains")
        fig.legend(loc="outside lower center", ncols=1, fontsize=6.5)
        note = realisation_note(runs)
        ax.set_title("distribution of grain rotations" + (f"\n({note})" if note else ""))
    return fig


def mean_rotation(runs) -> Figure:
    """Fig. 5: mean |rotation| versus axial strain; an ensemble of ≥ ``BAND_MIN`` replicas as
    its mean with the 95 % band."""
    with house_style():
        fig = _figure(5.5, 3.8)
        ax = fig.add_subplot()
        for grp in groups(runs):
            if grp.band:
                d = grp.entry("summary")
                _band(ax, 100 * np.asarray(d["axial_strain"]), d, "mean_abs_rotation_deg", label=grp.label)
                continue
            d = _entry(grp.runs[0], "run/rotation")
            if d is not None:
                ax.plot(100 * d["axial_strain"], d["mean_abs_rotation_deg"], label=grp.label)
        ax.set_xlabel("axial strain (%)")
        ax.set_ylabel("mean |rotation| (°)")
        ax.legend()
        note = realisation_note(runs)
        ax.set_title("mean absolute grain rotation" + (f"\n({note})" if note else ""))
    return fig


def rotation_populations(runs) -> Figure:
    """Rotations that measure the material: mean (solid), median (dashed) and 5 % trimmed mean
    (dotted) of |rotation| versus axial strain, one panel per population of ``run/rotation`` —
    every grain; the grains never rattlers over the window 0…ε_a (a free grain's spin grows with
    time, not strain); the grains away from the walls (> 2 D_max)."""
    with house_style():
        fig = _figure(9.0, 3.6)
        axes = fig.subplots(1, len(POPULATIONS), sharey=True)
        for grp in groups(runs):
            run = grp.runs[0]
            if grp.band:
                e = grp.entry("run/rotation")
                if e is not None and "mean_abs_deg_mean" in e:
                    pops = str(e["populations"]).split(",")
                    ea = 100 * np.asarray(e["axial_strain"])
                    colour = None
                    for ax, pop in zip(axes, POPULATIONS):
                        i = pops.index(pop)
                        line = _band(
                            ax,
                            ea,
                            e,
                            "mean_abs_deg",
                            (i,),
                            color=colour,
                            label=grp.label if pop == POPULATIONS[0] else None,
                        )
                        colour = line.get_color()
                        _band(ax, ea, e, "median_abs_deg", (i,), ls="--", color=colour)
                    continue
            d = _entry(run, "run/rotation")
            if d is None or "mean_abs_deg" not in d:
                continue
            pops = str(d["populations"]).split(",")
            ea = 100 * np.asarray(d["axial_strain"])
            colour = None
            for ax, pop in zip(axes, POPULATIONS):
                if pop not in pops:
                    continue
                i = pops.index(pop)
                (line,) = ax.plot(
                    ea, d["mean_abs_deg"][i], color=colour, label=run_label(run) if pop == POPULATIONS[0] else None
                )
                colour = line.get_color()
                ax.plot(ea, d["median_abs_deg"][i], ls="--", color=colour)
                ax.plot(ea, d["trimmed_mean_abs_deg"][i], ls=":", color=colour)
        for ax, pop in zip(axes, POPULATIONS):
            ax.set_title(
                {
                    "all": "every grain",
                    "never_rattler": "never a rattler so far",
                    "interior": "away from the walls (> 2 D_max)",
                }[pop],
                fontsize=8,
            )
            ax.set_xlabel("axial strain (%)")
        axes[0].set_ylabel("|rotation| (°)")
        fig.suptitle("|rotation| per population: mean (solid), median (dashed), 5 % trimmed mean (dotted)", fontsize=9)
        fig.legend(loc="outside lower center", ncols=2, fontsize=6.5)
    return fig


def rotation_rate(runs) -> Figure:
    """Each rotation statistic of ``run/rotation`` (mean, median, trimmed mean of |θ|; one panel
    per population) versus the slowdown of the loading (1× the fastest speed of its family), the
    mean over the seeds with each seed's value as a dot, one colour per rate family
    (:mod:`gkin.analysis.rate`); a statistic that still moves between the two slowest is not the
    material's."""
    from gkin.analysis import rate

    styles = {"mean_abs_deg": "-", "median_abs_deg": "--", "trimmed_mean_abs_deg": ":"}
    with house_style():
        fig = _figure(9.0, 3.6)
        axes = fig.subplots(1, len(POPULATIONS), sharey=True)
        for fam in rate.families(runs):
            rows = rate.compare(fam)
            p = fam["params"]
            shape = p.get("sample", {}).get("shape", "disk")
            name = f"{str(p.get('engine', 'dem')).upper()} {shape}s, {p['sample']['n_grains']} grains"
            colour = None
            for ax, pop in zip(axes, POPULATIONS):
                for row in (r for r in rows if r["population"] == pop and r["statistic"] in styles):
                    (line,) = ax.plot(
                        row["slowdown"],
                        row["mean"],
                        ls=styles[row["statistic"]],
                        marker="o",
                        ms=3,
                        color=colour,
                        label=f"{name}: {row['statistic'].replace('_abs_deg', '')}" if pop == POPULATIONS[0] else None,
                    )
                    colour = line.get_color()
                    for x, seeds in zip(row["slowdown"], row["per_seed"]):
                        ax.plot([x] * len(seeds), seeds, ls="none", marker=".", ms=2, color=colour)
        for ax, pop in zip(axes, POPULATIONS):
            ax.set_xscale("log", base=2)
            ticks = sorted({x for f in rate.families(runs) for x in (f["velocities"][0] / v for v in f["velocities"])})
            ax.set_xticks(ticks, [f"{t:g}×" for t in ticks])
            ax.set_xlabel("loading slower by")
            ax.set_title(
                {"all": "every grain", "never_rattler": "never a rattler", "interior": "away from the walls"}[pop],
                fontsize=8,
            )
        axes[0].set_ylabel("|rotation| (°) at the last common ε_a")
        fig.legend(loc="outside lower center", ncols=3, fontsize=6.5)
    return fig


def sliding_vs_orientation(runs, frames=None) -> Figure:
    """Fig. 8: the contacts sliding at the frame's step versus contact orientation — one
    definition for both engines (``run/sliding``: the DEM's Coulomb test on its stored forces,
    contact dynamics' slipping flag at its last step; the definition is in the title) — their
    number per 5° bin, mean over the frames ≥ 1 (the strain window in each legend entry); below,
    the fraction of each bin's contacts that slide; and, last, every contact's normal per bin
    over the mean bin (1: isotropic): the texture a peak of the counts may only follow."""
    with house_style():
        fig = _figure(5.8, 7.2)
        a1, a2, a3 = fig.add_subplot(3, 1, 1), fig.add_subplot(3, 1, 2), fig.add_subplot(3, 1, 3)
        defs = set()
        for grp in groups(runs):
            run = grp.runs[0]
            if grp.band:
                d = grp.entry("summary")
                defs.add(
                    "CD: slipping at the frame's last step"
                    if run.params.get("engine") == "cd"
                    else "DEM: |f_t| ≥ μ f_n at the frame's step"
                )
                th = np.asarray(d["orientation_deg"])
                line = _band(a1, th, d, "sliding_count", marker=".", label=grp.label)
                _band(a2, th, d, "sliding_fraction", marker=".", color=line.get_color())
                _band(a3, th, d, "contact_texture", color=line.get_color())
                continue
            d = _entry(run, "run/sliding")
            if d is None:
                continue
            defs.add(
                "CD: slipping at the frame's last step"
                if run.params.get("engine") == "cd"
                else "DEM: |f_t| ≥ μ f_n at the frame's step"
            )
            sel = slice(1, None) if frames is None else frames
            ea = np.asarray(d["axial_strain"])[sel]
            window = f" — ε_a {max(ea.min(), 0.0) + 0.0:.1%}–{ea.max():.1%}" if len(ea) else ""
            with np.errstate(invalid="ignore", divide="ignore"):
                (line,) = a1.plot(
                    d["orientation_deg"], np.mean(d["sliding"][sel], axis=0), marker=".", label=run_label(run) + window
                )
                cnt = d["contacts"][sel]
                a2.plot(
                    d["orientation_deg"],
                    np.nansum(d["sliding"][sel], axis=0) / np.nansum(cnt, axis=0),
                    marker=".",
                    color=line.get_color(),
                )
                all_c = cnt.sum(axis=0)
                a3.plot(d["orientation_deg"], all_c / all_c.mean(), color=line.get_color())
        a1.set_ylabel("sliding contacts per bin")
        a2.set_ylabel("fraction of the bin sliding")
        a3.set_ylabel("all contacts / mean bin")
        a3.axhline(1.0, color="0.6", lw=0.8)
        for ax in (a1, a2, a3):
            ax.set_xlim(0, 180)
            ax.set_xticks(range(0, 181, 30))
        a3.set_xlabel("contact orientation (°)")
        fig.legend(loc="outside lower center", ncols=1, fontsize=6.5)
        note = realisation_note(runs)
        a1.set_title("sliding contacts — " + "; ".join(sorted(defs)) + (f"\n({note})" if note else ""), fontsize=8)
        a3.set_title("every contact normal (the sample's texture)", fontsize=8)
    return fig


def contact_changes(runs) -> Figure:
    """Contacts lost and created between consecutive frames, per grain pair, by the orientation
    of the pair's branch, as a rate: summed over the run's increments, per contact present (the
    bin's pairs in contact at the increments' first frames, their mean over the increments) and
    per unit of the run's axial strain — so that runs of other spans (a main run's 20 %, a branch's 1 %) and
    sizes compare (the counts alone made a branch look ten times quieter than its parent)."""
    with house_style():
        fig = _figure(6.0, 4.5)
        a1, a2 = fig.add_subplot(2, 1, 1), fig.add_subplot(2, 1, 2)
        for grp in groups(runs):
            run = grp.runs[0]
            if grp.band:
                d = grp.entry("summary")
                th = np.asarray(d["orientation_deg"]) if "orientation_deg" in d else bin_centres(36)
                ea = np.asarray(d["axial_strain"])
                label = f"{grp.label} — ε_a {max(ea[0], 0.0) + 0.0:.1%}–{ea[-1]:.1%}"
                line = _band(a1, th, d, "lost_rate", label=label)
                _band(a2, th, d, "created_rate", color=line.get_color(), label=label)
                continue
            d = _entry(run, "run/contact_changes")
            if d is None:
                continue
            ea = run.series("axial_strain")
            span = float(ea[-1] - ea[0])
            present = d["contacts"].mean(axis=0)  # the bin's contacts, a mean increment's
            with np.errstate(invalid="ignore", divide="ignore"):
                lost = np.where(present > 0, d["lost"].sum(axis=0) / present, np.nan) / span
                created = np.where(present > 0, d["created"].sum(axis=0) / present, np.nan) / span
            label = f"{run_label(run)} — ε_a {max(ea[0], 0.0) + 0.0:.1%}–{ea[-1]:.1%}"
            a1.plot(d["orientation_deg"], lost, label=label)
            a2.plot(d["orientation_deg"], created, label=label)
        for ax, t in ((a1, "contacts lost (grain pairs)"), (a2, "contacts created (grain pairs)")):
            ax.set_title(t)
            ax.set_xlim(0, 180)
            ax.set_xticks(range(0, 181, 30))
            ax.set_ylabel("per contact, per unit ε_a")
        a2.set_xlabel("branch orientation (°)")
        a1.legend()
    return fig


def macro_response(runs) -> Figure:
    """Stress ratio σ₁/σ₃ and volumetric strain ln(A/A₀) of the true area (dilatancy > 0)
    versus axial strain."""
    with house_style():
        fig = _figure(6.0, 5.0)
        a1, a2 = fig.add_subplot(2, 1, 1), fig.add_subplot(2, 1, 2, sharex=None)
        for grp in groups(runs):
            if grp.band:
                d = grp.entry("summary")
                ea = 100 * np.asarray(d["axial_strain"])
                line = _band(a1, ea, d, "stress_ratio", label=grp.label)
                v = {k: 100 * np.asarray(d[f"volumetric_strain_{k}"]) for k in ("mean", "lo", "hi")}
                a2.plot(ea, v["mean"], color=line.get_color(), label=grp.label)
                a2.fill_between(ea, v["lo"], v["hi"], color=line.get_color(), **BAND)
                continue
            run = grp.runs[0]
            s = run.series("stress")
            ea = 100 * run.series("axial_strain")
            with np.errstate(divide="ignore", invalid="ignore"):
                a1.plot(ea, s[:, 1, 1] / s[:, 0, 0], label=run_label(run))
            w = run.series("walls")
            area = (w[:, 1] - w[:, 0]) * (w[:, 3] - w[:, 2])
            a2.plot(ea, 100 * np.log(area / area[0]), label=run_label(run))
        a1.set_ylabel("σ₁ / σ₃")
        a2.set_ylabel("volumetric strain (%)")
        a2.set_xlabel("axial strain (%)")
        a1.legend()
        a1.set_title("stress ratio")
        a2.set_title("volumetric strain (extension positive: dilatancy)")
    return fig


def curve_discrepancy(run, d, components=("normal", "shear"), reference: str = "boundary") -> float:
    """:func:`gkin.analysis.continuum.curve_discrepancy`: D of an entry's increment-averaged
    curves from the ``reference``'s prediction over the same pairs."""
    return disc.curve_discrepancy(run, d, components, reference)


def discrepancy_by_neighbours(run, components=("normal", "shear"), reference: str = "boundary") -> dict[str, float]:
    """:func:`gkin.analysis.continuum.by_neighbours` for the centres."""
    return disc.by_neighbours(run, components, reference)


def radius_discrepancy(
    run, components=("normal", "shear"), reference: str = "boundary", kind: str = "radius"
) -> tuple[np.ndarray, np.ndarray]:
    """(c values, discrepancy) of the radius(c) definitions (``kind="shell"``: the shells' outer
    radii), c = r/D_m, sorted by c."""
    _, hi, d = disc.versus_distance(run, components, reference, kind)
    return hi, d


def discrepancy_vs_distance(runs, references=("boundary", "sample", "interior")) -> Figure:
    """Discrepancy of the centres' normal (compressive/extensive) strain — the paper's criterion
    and the headline's — from the continuum versus neighbour distance r/D_m: one column per
    continuum reference (the walls; the sample's affine fit; the interior's), cumulative
    (r ≤ c: every neighbour within c) above and in shells (c_{k−1} < r ≤ c_k, drawn at their
    mid-radius, the shell's span as a bar) below; the contact neighbours' value dotted; the
    ``THRESHOLD`` the headline reads 'follows the continuum' from, grey."""
    refs = [r for r in references if any(len(disc.versus_distance(run, ("normal",), r)[1]) for run in runs)]
    refs = refs or ["boundary"]
    with house_style():
        fig = _figure(3.0 * len(refs) + 1.0, 5.6)
        axes = fig.subplots(2, len(refs), squeeze=False, sharex=True, sharey="row")
        colours = {}
        grps = groups(runs)
        for j, ref in enumerate(refs):
            for grp in (g for g in grps if g.band):
                d = grp.entry("summary")
                i = ENSEMBLE_REFERENCES.index(ref)
                col = colours.get(grp.id)
                line = _band(
                    axes[0, j],
                    np.asarray(d["radius_c"]),
                    d,
                    "discrepancy_radius",
                    (i,),
                    marker="o",
                    ms=3,
                    color=col,
                    label=grp.label if j == 0 else None,
                )
                colours[grp.id] = line.get_color()
                mid = 0.5 * (np.asarray(d["shell_lo"]) + np.asarray(d["shell_hi"]))
                _band(axes[1, j], mid, d, "discrepancy_shell", (i,), marker="s", ms=3, color=line.get_color())
                axes[0, j].axhline(
                    float(np.asarray(d["discrepancy_contact_centres_mean"])[i]), ls=":", lw=0.8, color=line.get_color()
                )
            for run in (g.runs[0] for g in grps if not g.band):
                _, c, d = disc.versus_distance(run, ("normal",), ref, "radius")
                if not len(c):
                    continue
                col = colours.get(run.id)
                (line,) = axes[0, j].plot(c, d, marker="o", ms=3, color=col, label=run_label(run) if j == 0 else None)
                colours[run.id] = line.get_color()
                contact = disc.by_neighbours(run, ("normal",), ref).get("contact")
                if contact is not None and np.isfinite(contact):
                    axes[0, j].axhline(contact, ls=":", lw=0.8, color=line.get_color())
                lo, hi, ds = disc.versus_distance(run, ("normal",), ref, "shell")
                if len(hi):
                    mid = 0.5 * (lo + hi)
                    axes[1, j].errorbar(
                        mid,
                        ds,
                        xerr=0.5 * (hi - lo),
                        marker="s",
                        ms=3,
                        lw=1,
                        elinewidth=0.6,
                        capsize=0,
                        color=line.get_color(),
                    )
            axes[0, j].set_title(f"reference: {REFERENCE_NAMES.get(ref, ref)}", fontsize=8)
            for ax in axes[:, j]:
                ax.axhline(disc.THRESHOLD, color="0.6", lw=0.8)
                ax.set_ylim(bottom=0)
            top = max(axes[1, j].get_ylim()[1], 0.0)
            if top > 1.2:  # a near shell with few pairs (a crystal's gap between neighbour shells)
                axes[1, j].set_ylim(0, 1.2)
                axes[1, j].text(
                    0.98,
                    0.95,
                    f"clipped: up to {top:.1f}",
                    ha="right",
                    va="top",
                    fontsize=6.5,
                    transform=axes[1, j].transAxes,
                )
            axes[1, j].set_xlabel("neighbour distance r / D_m (centres)")
        axes[0, 0].set_ylabel("D, cumulative r ≤ c")
        axes[1, 0].set_ylabel("D, shell c_{k−1} < r ≤ c_k")
        fig.legend(loc="outside lower center", ncols=2, fontsize=6.5)
        note = realisation_note(runs)
        fig.suptitle(
            "which neighbours carry the continuum strain: discrepancy of the normal strain\n"
            f"(dotted: contact neighbours; grey: D = {disc.THRESHOLD:g}{'; ' + note if note else ''})",
            fontsize=9,
        )
    return fig


def polygons(grains: dict, position, rotation) -> list[np.ndarray]:
    """Grain outlines in the lab frame: a polygon's body-frame ``vertices`` (N, V_max, 2, the
    first ``n_vertices`` used) turned by its cumulative rotation and moved to its centre; disks
    (shape 0) as 32-gons of their radius."""
    V = np.asarray(grains["vertices"], dtype=float)
    nv = np.asarray(grains["n_vertices"])
    shape = np.asarray(grains["shape"])
    r = np.asarray(grains["radius"])
    c, s = np.cos(rotation), np.sin(rotation)
    rot = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)  # (N,2,2)
    lab = np.einsum("nij,nvj->nvi", rot, V) + np.asarray(position)[:, None, :]
    t = np.linspace(0, 2 * np.pi, 32, endpoint=False)
    circle = np.column_stack([np.cos(t), np.sin(t)])
    return [lab[i, : nv[i]] if shape[i] != 0 else position[i] + r[i] * circle for i in range(len(r))]


def nonaffine_displacement(f0, fr) -> np.ndarray:
    """(N, 2) displacement from frame ``f0`` to ``fr`` minus the walls' affine field (each axis
    stretched as the box between its walls, its first wall's motion added)."""
    u = fr["position"] - f0["position"]
    w0, w1 = f0["walls"], fr["walls"]
    Fx = (w1[1] - w1[0]) / (w0[1] - w0[0])
    Fy = (w1[3] - w1[2]) / (w0[3] - w0[2])
    x0 = f0["position"]
    affine = np.column_stack(
        [(Fx - 1) * (x0[:, 0] - w0[0]) + (w1[0] - w0[0]), (Fy - 1) * (x0[:, 1] - w0[2]) + (w1[2] - w0[2])]
    )
    return u - affine


def snapshot(
    run, frame: int = -1, color: str = "rotation", reference: int = 0, entry: str | None = None, clim=None
) -> Figure:
    """The grains of a frame coloured by rotation since ``reference`` (°), by the norm of their
    non-affine displacement (displacement minus the walls' affine field), or (``color="entry"``)
    by the per-grain field of a stored estimator ``entry`` (e.g. ``estimator/d2min``) over its
    last increment, drawn on that increment's first frame; with force chains."""
    if color == "entry":
        d = run.analysis(entry)
        a, _ = np.asarray(d["frames"])[-1]
        frame, reference = int(a), int(a)
    fr = run.frame(frame)
    f0 = run.frame(reference)
    x = fr["position"]
    r = run.grains()["radius"]
    if color == "rotation":
        val = np.degrees(fr["rotation"] - f0["rotation"])
        clabel = f"rotation since frame {reference % run.n_frames} (°)"
        cmap = "coolwarm"
        lim = max(np.percentile(np.abs(val), 98), 1e-9)
        vmin, vmax = -lim, lim
    elif color == "nonaffine":
        val = np.linalg.norm(nonaffine_displacement(f0, fr), axis=1) / (2 * r.mean())
        clabel = "non-affine displacement / D_m"
        cmap = "viridis"
        vmin, vmax = 0, max(np.percentile(val, 98), 1e-12)
    elif color == "entry":
        val = np.asarray(d["per_grain"], dtype=float)[-1]
        clabel = f"{entry} (last increment, the plugin's units)"
        cmap = "magma"
        fin = val[np.isfinite(val)]
        vmin, vmax = 0.0, max(float(np.percentile(fin, 98)) if len(fin) else 1.0, 1e-30)
    else:
        raise ValueError(f"color = {color!r}: must be 'rotation', 'nonaffine' or 'entry'")
    c = run.contacts(frame)
    with house_style():
        W = fr["walls"][1] - fr["walls"][0]
        H = fr["walls"][3] - fr["walls"][2]
        fig = _figure(4.0 * max(W / H, 0.4) + 1.2, 4.5)
        ax = fig.add_subplot()
        grains = run.grains()
        if "vertices" in grains and np.any(grains.get("shape", 0) != 0):
            coll = PolyCollection(polygons(grains, x, fr["rotation"]), cmap=cmap, edgecolors="none")
        else:
            coll = EllipseCollection(
                2 * r,
                2 * r,
                np.zeros_like(r),
                offsets=x,
                units="xy",
                offset_transform=ax.transData,
                cmap=cmap,
                edgecolors="none",
            )
        coll.set_array(val)
        if clim is not None:  # fixed limits (a movie's frames share one colour scale)
            vmin, vmax = clim
        coll.set_clim(vmin, vmax)
        ax.add_collection(coll)
        fn = np.clip(c["fn"], 0, None)
        if len(fn):
            seg = np.stack([x[c["pair"][:, 0]], x[c["pair"][:, 1]]], axis=1)
            lw = 3.0 * fn / max(fn.max(), 1e-30)
            chain = "white" if cmap == "magma" else "black"  # (black chains vanish in magma's dark end)
            ax.add_collection(LineCollection(seg, linewidths=lw, colors=chain, alpha=0.8))
        w = fr["walls"]
        ax.plot([w[0], w[1], w[1], w[0], w[0]], [w[2], w[2], w[3], w[3], w[2]], color="grey", lw=1)
        ax.set_aspect("equal")
        ax.set_xlim(w[0] - 0.02 * W, w[1] + 0.02 * W)
        ax.set_ylim(w[2] - 0.02 * H, w[3] + 0.02 * H)
        ax.set_axis_off()
        above = np.nanmax(val) > vmax if np.isfinite(val).any() else False
        below = np.nanmin(val) < vmin if np.isfinite(val).any() else False
        extend = "both" if above and below else "max" if above else "min" if below else "neither"
        fig.colorbar(coll, ax=ax, label=clabel, shrink=0.8, extend=extend)  # (the limits clip at 98 %)
        ax.set_title(f"{run_label(run)}\nframe {frame % run.n_frames}, ε_a = {fr['axial_strain']:.1%}")
    return fig


def movie(run, path, frames=None, color: str = "rotation", fps: float = 4.0, dpi: int = 80):
    """An animated GIF of the run's frames (``frames``: indices, default all), each drawn by
    :func:`snapshot` with one colour scale for the whole movie (rotation: ±the 98th percentile
    of the last frame's |rotation|); written with Pillow. Returns the path."""
    from PIL import Image

    frames = list(range(run.n_frames)) if frames is None else list(frames)
    clim = None
    if color == "rotation":
        last = np.degrees(run.frame(frames[-1])["rotation"] - run.frame(0)["rotation"])
        lim = max(float(np.percentile(np.abs(last), 98)), 1e-9)
        clim = (-lim, lim)
    images = []
    for k in frames:
        from matplotlib.backends.backend_agg import FigureCanvasAgg

        fig = snapshot(run, k, color, clim=clim)
        fig.set_dpi(dpi)
        canvas = FigureCanvasAgg(fig)
        canvas.draw()
        img = Image.fromarray(np.asarray(canvas.buffer_rgba())).convert("RGB")
        images.append(img if not images else img.resize(images[0].size))
    images[0].save(path, save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0)
    return path
