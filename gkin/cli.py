"""The ``gkin`` command line (typer).

Bad input — a config, an option or a store path that cannot be used — prints one line
``gkin: error: …`` naming the key, the value and what is allowed, and exits with status 2 before
anything is written. Bad surroundings — a store that cannot be written (read-only, no permission),
a busy store (its lease), an unreachable scheduler — are one line too, status 1; Ctrl-C exits 130
with what is kept.
"""

from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path

import numpy as np
import typer

from gkin.core.config import ConfigError
from gkin.store import StoreError

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="gkin: change of scale of kinematic variables in granular materials.",
)


def _print_version(value: bool) -> None:
    if value:
        from gkin.version import __version__, commit

        typer.echo(f"gkin {__version__} ({commit()})")
        raise typer.Exit()


@app.callback()
def _options(
    version: bool = typer.Option(
        False, "--version", callback=_print_version, is_eager=True, help="print gkin's version and commit, and exit"
    ),
) -> None:
    """gkin: change of scale of kinematic variables in granular materials."""


def command(summary: str):
    """``app.command`` with a one-line ``summary`` (what ``gkin --help`` lists) and the
    docstring's paragraphs unwrapped, so that the terminal wraps them to its own width."""

    def register(f):
        import inspect

        doc = inspect.cleandoc(f.__doc__ or summary)
        paragraphs = [" ".join(p.split()) for p in doc.split("\n\n")]
        return app.command(short_help=summary, help="\n\n".join(paragraphs))(f)

    return register


def _fail(msg: str, code: int = 2):
    typer.echo(f"gkin: error: {msg}", err=True)
    raise typer.Exit(code)


def _os_error(store, e: OSError) -> str:
    """One line for a file-system failure (read-only store, disk full, …)."""
    where = f" ({e.filename})" if getattr(e, "filename", None) else ""
    return f"store = {str(store)!r}: {e.strerror or type(e).__name__}{where}"


def _check_writable(store) -> None:
    """Fail in one line (exit 1) when the store cannot be written, before any work or worker
    starts (a worker meeting it would print a traceback of its own)."""
    from gkin.store import check_writable

    try:
        check_writable(store)
    except OSError as e:
        _fail(_os_error(store, e), 1)


@contextmanager
def _writer_errors(store, interrupted: str, busy: tuple = ()):
    """The failures of a command that writes into a store, each one line: the store is busy (or
    the scheduler unreachable) → 1; interrupted → 130 with what is kept; a file-system failure →
    1; bad input → 2."""
    from gkin.store.lease import StoreBusy

    try:
        yield
    except (StoreBusy, *busy) as e:
        _fail(str(e), 1)
    except KeyboardInterrupt:
        typer.echo(f"gkin: interrupted; {interrupted}", err=True)
        raise typer.Exit(130) from None
    except OSError as e:
        _fail(_os_error(store, e), 1)
    except (ConfigError, StoreError) as e:
        _fail(str(e))


def _warn_broken(st) -> None:
    """One line per run of the store whose metadata cannot be read (left out, the others go on)."""
    for msg in st.broken.values():
        typer.echo(f"gkin: warning: {msg}; skipped", err=True)


class _RunProgress:
    """A rich progress display for one run: consolidation, then axial strain."""

    def __init__(self):
        from rich.progress import BarColumn, Progress, SpinnerColumn, TextColumn, TimeElapsedColumn, TimeRemainingColumn

        self.p = Progress(
            SpinnerColumn(),
            TextColumn("{task.description}"),
            BarColumn(),
            TextColumn("{task.fields[info]}"),
            TimeElapsedColumn(),
            TextColumn("ETA"),
            TimeRemainingColumn(),
            transient=False,
        )
        self.cons = None
        self.comp = None

    def __enter__(self):
        self.p.__enter__()
        return self

    def __exit__(self, *exc):
        return self.p.__exit__(*exc)

    def __call__(self, phase: str, info: dict) -> None:
        if phase == "consolidate":
            if self.cons is None:
                self.cons = self.p.add_task("consolidate", total=None, info="")
            self.p.update(
                self.cons,
                info=(
                    f"σ error {info['stress_error']:.2%}  unbalanced "
                    f"{info['unbalanced_ratio']:.1e}  {info['steps_per_s']:.3g} steps/s"
                ),
            )
        else:
            if self.cons is not None:
                self.p.update(self.cons, total=1, completed=1)
            if self.comp is None:
                self.comp = self.p.add_task("compress", total=info["total_steps"], info="")
            ea = info["axial_strain"]
            tgt = f" / {info['target']:.1%}" if info.get("target") else ""
            self.p.update(
                self.comp, completed=info["steps"], info=f"ε_a {ea:.2%}{tgt}  {info['steps_per_s']:.3g} steps/s"
            )


@command("One biaxial test, or a branch of a stored run, into STORE.")
def run(
    config: Path | None = typer.Argument(None, help="run configuration (TOML); not needed with --branch"),
    store: str = typer.Option(..., "--store", help="zarr store: a directory or an fsspec URL"),
    branch: str | None = typer.Option(None, "--branch", help="RUN_ID:FRAME of a stored run to continue from"),
    condition: str = typer.Option("free", "--condition", help="rotation condition of the branch: free|blocked|bonded"),
    increment: float = typer.Option(0.01, "--increment", help="axial strain increment of the branch"),
    threads: int | None = typer.Option(None, "--threads", help="CPU threads (overrides \\[backend])"),
    arch: str | None = typer.Option(None, "--arch", help="cpu|gpu (overrides \\[backend])"),
    force: bool = typer.Option(False, "--force", help="recompute even if the run is complete"),
    quiet: bool = typer.Option(False, "--quiet", help="no progress bar"),
):
    """Run one biaxial test (or, with --branch, a child run) into STORE."""
    from gkin.core import config as config_mod
    from gkin.study import execute

    if branch is not None:
        if ":" not in branch:
            _fail(f"branch = {branch!r}: must be RUN_ID:FRAME")
        rid, _, fr = branch.partition(":")
        try:
            frame = int(fr)
        except ValueError:
            _fail(f"branch = {branch!r}: FRAME must be an integer")
        if not 0 < increment < 1:
            _fail(f"increment = {increment!r}: must be in (0, 1)")
        cfg = execute.branch_config(store, rid, frame, condition, increment)
    else:
        if config is None:
            _fail("config = None: give a CONFIG.toml, or --branch RUN_ID:FRAME")
        cfg = config_mod.load(config)
    if threads is not None or arch is not None:
        d = config_mod.to_dict(cfg)
        d["backend"].update({k: v for k, v in (("threads", threads), ("arch", arch)) if v is not None})
        cfg = config_mod.from_dict(d)
    from gkin.store import check_store_path

    check_store_path(store)
    _check_writable(store)
    from gkin.store.lease import held

    try:
        with _writer_errors(store, "the run is marked failed (not complete)"), held(store, "gkin run"):
            if quiet:
                res = execute.run(cfg, store, force=force)
            else:
                with _RunProgress() as prog:
                    res = execute.run(cfg, store, progress=prog, force=force)
    except typer.Exit:
        raise
    except Exception as e:  # backend errors and the like
        from gkin.engines.shared.backend import BackendError
        from gkin.engines.shared.preparation import ConsolidationError

        if isinstance(e, BackendError):
            _fail(str(e))
        if isinstance(e, ConsolidationError):  # the physics did not get there: recorded failed in the store
            _fail(
                f"run failed: {str(e).splitlines()[0]} (the run is marked failed in {store}; its traceback is in "
                f"its attrs['error'])",
                1,
            )
        raise
    if res.status == "skipped":
        typer.echo(f"{res.run_id}: already complete in {store} (use --force to recompute)")
    else:
        t = res.timings
        typer.echo(f"{res.run_id}: complete in {t.get('wall_s', 0):.1f} s ({t.get('steps', 0)} steps) → {store}")
    from gkin.analysis.state import SUMMARY, state_at, summary_cells
    from gkin.store import open_store

    r = open_store(store, mode="r").run(res.run_id)
    cells = summary_cells(state_at(r, 0))
    typer.echo("frame 0: " + ", ".join(f"{h} {c}" for (_, h, _), c in zip(SUMMARY, cells) if c))


@command("Every missing run of a workflow, on a dask cluster.")
def sweep(
    workflow: Path = typer.Argument(..., help="workflow file (TOML), e.g. workflows/rotation.toml"),
    store: str | None = typer.Option(None, "--store", help="override the workflow's store (directory or fsspec URL)"),
    scheduler: str | None = typer.Option(None, "--scheduler", help="address of an existing dask scheduler"),
    workers: int | None = typer.Option(None, "--workers", help="local workers (default: one per core)"),
    retries: int = typer.Option(0, "--retries", help="re-submit a failed run this many times"),
    cluster: str | None = typer.Option(
        None,
        "--cluster",
        help="local | slurm | pbs | subprocess (overrides "
        "\\[cluster] kind; batch kinds need cores and memory in \\[cluster])",
    ),
    dry_run: bool = typer.Option(
        False, "--dry-run", help="print the expanded run table (and a batch job's script) and exit"
    ),
    quiet: bool = typer.Option(False, "--quiet", help="no progress display"),
):
    """Run every run of WORKFLOW not yet complete in its store, on a dask cluster: a local one,
    an existing scheduler (--scheduler), or SLURM / PBS jobs through dask-jobqueue (\\[cluster])."""
    from rich.console import Console
    from rich.table import Table

    from gkin.analysis import plugins as plugins_mod
    from gkin.store import check_store_path
    from gkin.study import workflow as workflow_mod

    try:
        wf = workflow_mod.load(workflow)
        if workers is not None and workers < 1:
            _fail(f"workers = {workers}: must be >= 1")
        if retries < 0:
            _fail(f"retries = {retries}: must be >= 0")
        if cluster is not None:
            wf = wf.with_cluster_kind(cluster)
        if scheduler is not None and wf.cluster.batch:
            _fail(f"scheduler = {scheduler!r}: not with a batch cluster (kind = {wf.cluster.kind!r} starts its own)")
        target = store or wf.store
        check_store_path(target)
        # the analyses are checked before anything is computed (--dry-run too), and the report's items
        from gkin.study.sweep import check_analyses

        check_analyses(wf)
    except plugins_mod.PluginError as e:  # a plugin or module named in [analysis]
        _fail(f"{e} in [analysis] of {workflow}")
    console = Console(markup=False)
    if dry_run:
        keys = sorted({k for r in wf.runs for k in r.varying})
        t = Table(title=f"{wf.name}: {len(wf.runs)} runs → {target}")
        for col in ("run", "kind", "parent", *keys):
            t.add_column(col)
        for r in wf.runs:
            t.add_row(r.run_id, r.kind, r.parent or "", *[str(r.varying.get(k, "")) for k in keys])
        console.print(t)
        if wf.cluster.batch:
            from gkin.study import clusters

            c = wf.cluster
            scaling = f"adaptive, {c.min_jobs}–{c.max_jobs} jobs" if c.min_jobs is not None else f"{c.jobs or 1} jobs"
            console.print(
                f"{c.kind} cluster: {scaling} of {c.cores} cores, {c.processes or c.cores} workers each; "
                "one job's script:"
            )
            typer.echo(clusters.job_script(c))
        return
    _check_writable(target)
    from gkin.store.lease import held
    from gkin.study.sweep import SchedulerError, run_sweep

    with (
        _writer_errors(target, "complete runs are kept, the others are redone by the next sweep", (SchedulerError,)),
        held(target, "gkin sweep"),
    ):
        res = run_sweep(
            wf, target, scheduler=scheduler, workers=workers, retries=retries, progress=not quiet, console=console
        )
        ensembles = _ensembles(target)
    for rid, msg in res.broken.items():
        typer.echo(
            f"gkin: warning: {msg}; " + ("redone" if rid in {s.run_id for s in wf.runs} else "left alone"), err=True
        )
    t = Table(
        title=f"{wf.name}: {len(res.rows)} runs in {res.wall_s:.1f} s "
        f"({res.submitted} computed, {res.analysed} analysed, cluster start-up {res.startup_s:.1f} s)"
    )
    for col in ("run", "kind", "status", "worker", "wall s", "note"):
        t.add_column(col)
    for r in res.rows:
        t.add_row(r["run_id"], r["kind"], r["status"], r["worker"], f"{r['wall_s']:.1f}", r["error"])
    console.print(t)
    ens_failed = [
        f"{k}: {r['name']}: {r.get('error', '')}"
        for k, rows in ensembles.items()
        for r in rows
        if r["status"] == "failed"
    ]
    console.print(
        f"ensembles: {len(ensembles)}, {sum(r['status'] == 'complete' for rows in ensembles.values() for r in rows)} "
        f"entries computed" + (f", failed: {'; '.join(ens_failed)}" if ens_failed else "")
    )
    if wf.report_out:
        from gkin.outputs.report import build

        index = build(target, wf.report_out, progress=not quiet, console=console, items=wf.report_items)
        console.print(f"report: {index}")
    if res.failed:
        raise typer.Exit(1)


@command("Every registered analysis item and the plugin it comes from.")
def plugins(
    plugin: list[str] = typer.Option([], "--plugin", help="also load this plugin module (import name)"),
):
    """Every registered neighbour definition, local variable, estimator and run analysis."""
    from rich.table import Table

    from gkin.analysis import plugins as plugins_mod

    regs = plugins_mod.registered(plugins_mod.manager(plugin))
    t = Table(title=f"{len(regs)} registered items")
    # a name whole (what --only and [analysis] plugins take); the rest wraps to the terminal
    t.add_column("kind", no_wrap=True)
    t.add_column("name", no_wrap=True, min_width=max([len(r.label) for r in regs] + [4]))
    t.add_column("what", ratio=3)
    t.add_column("plugin, version", ratio=1, overflow="fold")
    for r in regs:
        t.add_row(r.kind, r.label, r.item.doc, f"{r.plugin} {r.version}")
    _console().print(t)


def _analyze_one(store: str, run_id: str, modules: list, only: list, strain_window) -> tuple:
    from gkin.analysis.evaluate import evaluate_run

    return run_id, evaluate_run(store, run_id, plugins=only or None, modules=modules, strain_window=strain_window)


@command("The missing analyses of every complete run of STORE.")
def analyze(
    store: str = typer.Argument(..., help="zarr store"),
    plugin: list[str] = typer.Option([], "--plugin", help="load this plugin module (import name)"),
    only: list[str] = typer.Option([], "--only", help="evaluate only this item or plugin (repeatable)"),
    strain_window: float | None = typer.Option(
        None, "--strain-window", help="increments of this axial strain (default: consecutive frames)"
    ),
    scheduler: str | None = typer.Option(None, "--scheduler", help="address of an existing dask scheduler"),
    workers: int | None = typer.Option(None, "--workers", help="local workers (default: one per core)"),
):
    """Evaluate every registered analysis on every complete run of STORE (only what is missing)."""
    import os

    from gkin.analysis import plugins as plugins_mod
    from gkin.analysis.evaluate import select
    from gkin.store import open_store

    st = open_store(store, mode="r")
    select(plugins_mod.registered(plugins_mod.manager(plugin)), only or None)  # fail early
    if strain_window is not None and not 0 < strain_window < 1:
        _fail(f"strain_window = {strain_window}: must be in (0, 1)")
    if workers is not None and workers < 1:
        _fail(f"workers = {workers}: must be >= 1")
    readable = list(st.runs())
    _warn_broken(st)
    ids = [r.id for r in readable if r.complete]
    from gkin.analysis.evaluate import check_strain_window

    check_strain_window(strain_window, {r.id: dict(r.params) for r in readable if r.complete})
    skipped_runs = [r.id for r in readable if not r.complete]
    store_abs = store if "://" in store else os.path.abspath(store)
    from gkin.store.lease import held

    _check_writable(store)

    from gkin.study.sweep import SchedulerError

    with (
        _writer_errors(store, "complete analysis entries are kept", (SchedulerError,)),
        held(store_abs, "gkin analyze"),
    ):
        results = _analyze_all(store_abs, ids, plugin, only, strain_window, scheduler, workers)
        ensembles = _ensembles(store_abs)
    _analysis_table(store, ids, skipped_runs, results, ensembles)


def _ensembles(store: str) -> dict:
    """Every ensemble's entries not current (gkin.analysis.ensemble), after the runs'."""
    from gkin.analysis.ensemble import evaluate_ensembles

    return evaluate_ensembles(store)


def _analyze_all(store_abs, ids, plugin, only, strain_window, scheduler, workers) -> dict:
    results = {}
    if len(ids) <= 1 and not scheduler:
        for rid in ids:
            results[rid] = _analyze_one(store_abs, rid, plugin, only, strain_window)[1]
    elif ids:
        from distributed import as_completed
        from rich.progress import Progress

        from gkin.study.sweep import client_for

        client, cluster = client_for(scheduler, workers)
        try:
            futs = [
                client.submit(
                    _analyze_one, store_abs, rid, plugin, only, strain_window, pure=False, key=f"gkin-analyze-{rid}"
                )
                for rid in ids
            ]
            with Progress() as prog:
                task = prog.add_task("analyze", total=len(futs))
                for f in as_completed(futs):
                    rid, rows = f.result()
                    results[rid] = rows
                    prog.advance(task)
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    return results


def _analysis_table(store, ids, skipped_runs, results, ensembles=None) -> None:
    from rich.console import Console
    from rich.table import Table

    t = Table(title=f"{store}: {len(ids)} complete runs analysed")
    for col in ("run", "computed", "skipped", "failed"):
        t.add_column(col)
    failed = []
    for rid in ids:
        rows = results.get(rid, [])
        bad = [r for r in rows if r["status"] == "failed"]
        failed += [(rid, r) for r in bad]
        t.add_row(
            rid,
            str(sum(r["status"] == "complete" for r in rows)),
            str(sum(r["status"] == "skipped" for r in rows)),
            str(len(bad)),
        )
    console = Console(width=200, markup=False)
    console.print(t)
    for rid in skipped_runs:
        console.print(f"{rid}: not complete, not analysed")
    for rid, r in failed:
        console.print(f"{rid}: {r['name']} failed: {r.get('error', '')}")
    ens_failed = [(k, r) for k, rows in (ensembles or {}).items() for r in rows if r["status"] == "failed"]
    if ensembles:
        done = sum(r["status"] == "complete" for rows in ensembles.values() for r in rows)
        console.print(
            f"ensembles: {len(ensembles)} ({sum(1 for rows in ensembles.values() if rows)} with entries), "
            f"{done} entries computed, {len(ens_failed)} failed"
        )
    for k, r in ens_failed:
        console.print(f"ensemble {k}: {r['name']} failed: {r.get('error', '')}")
    if failed or ens_failed:
        raise typer.Exit(1)


@command("The paper's figures and DIR/index.html from STORE.")
def report(
    store: str = typer.Argument(..., help="zarr store"),
    out: Path = typer.Option(..., "--out", help="directory for the figures and index.html"),
    quiet: bool = typer.Option(False, "--quiet", help="no progress bar"),
    items: str | None = typer.Option(
        None,
        "--items",
        help="comma-separated item labels or plugin names given a section (default: every plugin's items)",
    ),
    movie: bool = typer.Option(False, "--movie", help="also an animated GIF of every main run, shown in the page"),
):
    """Every figure the runs of STORE allow, and a static DIR/index.html summarising the study."""
    from gkin.outputs.report import build, check_items, stored_plugin_names
    from gkin.store import open_store

    chosen = None if items is None else tuple(x.strip() for x in items.split(",") if x.strip())
    st = open_store(store, mode="r")
    if out.exists() and not out.is_dir():
        _fail(f"out = {str(out)!r}: is a file, not a directory")
    check_items(chosen, stored_plugin_names(r for r in st.runs() if r.complete and "analysis" in r.g), " (--items)")
    try:
        out.mkdir(parents=True, exist_ok=True)  # (an unwritable --out fails here, before any figure)
        index = build(store, out, progress=not quiet, console=_console(), items=chosen, movie=movie)
    except OSError as e:
        _fail(_out_error(out, e), 1)
    typer.echo(f"report: {index}")


def _out_error(out, e: OSError) -> str:
    """One line for an output directory that cannot be written (read-only, disk full, …)."""
    where = f" ({e.filename})" if getattr(e, "filename", None) and str(e.filename) != str(out) else ""
    return f"out = {str(out)!r}: {e.strerror or type(e).__name__}{where}"


def _console():
    """A console; when the output is not a terminal (a pipe, a file), wide enough for tables."""
    import os

    from rich.console import Console

    c = Console(markup=False)
    if c.is_terminal or os.environ.get("COLUMNS"):  # a terminal, or a width asked for
        return c
    return Console(width=200, markup=False)


@command("Grains and contacts of STORE's runs for OVITO or ParaView.")
def export(
    store: str = typer.Argument(..., help="zarr store"),
    out: Path = typer.Option(..., "--out", help="directory for the files (one sub-directory per run)"),
    fmt: str = typer.Option(
        ..., "--format", help="extxyz (ase) | lammps-dump (+ dump local of the contacts) | vtk (meshio .vtu)"
    ),
    run: str | None = typer.Option(None, "--run", help="one run (default: every complete run)"),
    frames: str | None = typer.Option(None, "--frames", help="frames as an index or start:stop:step (default: all)"),
):
    """Grains (position, radius, rotation, velocity, spin, non-affine displacement, stored
    per-grain fields such as D²min) and contacts (pair, point, fn, ft, sliding) for OVITO or
    ParaView."""
    from gkin.outputs.export import FORMATS, export_run, frame_selection, require
    from gkin.store import open_store

    if fmt not in FORMATS:
        _fail(f"format = {fmt!r}: must be one of {', '.join(FORMATS)}")
    require(fmt)  # its writer's package installed (an extra), before anything is written
    if out.exists() and not out.is_dir():
        _fail(f"out = {str(out)!r}: is a file, not a directory")
    st = open_store(store, mode="r")
    runs = [st.run(run)] if run is not None else [r for r in st.runs() if r.complete]
    if not runs:
        _fail(f"store = {store!r}: no complete run to export")
    plans = [(r, frame_selection(frames, r.n_frames)) for r in runs]
    for r in runs:
        if not r.complete:  # (asked for by --run: its frames are exported, and it says what they are)
            typer.echo(
                f"gkin: warning: run = {r.id!r} is {r.status}, not complete: the {r.n_frames} frames it has "
                "so far are exported",
                err=True,
            )
    for r, sel in plans:
        try:
            files = export_run(r, out / r.id, fmt, sel)
        except OSError as e:
            _fail(_out_error(out, e), 1)
        typer.echo(f"{r.id}: {len(sel)} frames, {len(files)} files in {out / r.id}")


@command("Every complete run and entry against its manifest.")
def verify(
    store: str = typer.Argument(..., help="zarr store"),
    quick: bool = typer.Option(False, "--quick", help="presence and sizes only (no CRC-32 of every chunk)"),
):
    """Check every complete run of STORE, and every complete analysis entry, against the manifest
    written at its completion: missing, truncated, altered or unexpected chunks and metadata.
    Exit 1 on any problem."""
    from rich.console import Console
    from rich.table import Table

    from gkin.store import open_store
    from gkin.store.integrity import check_entries, check_run, metadata_problem

    try:
        st = open_store(store, mode="r")
        ids = st.run_ids()
    except StoreError as e:
        _fail(str(e))
    except ValueError as e:  # unreadable metadata of the store or of its runs group
        _fail(f"store = {store!r}: unreadable metadata ({type(e).__name__}: {e})", 1)
    t = Table(title=f"{store}: {len(ids)} runs verified" + (" (sizes only)" if quick else ""))
    for col in ("run", "status", "keys", "problems"):
        t.add_column(col)
    bad = []
    for rid in ids:
        try:
            g = st.root[f"runs/{rid}"]
            status = g.attrs.get("status", "?")
        except Exception as e:  # the run's own zarr.json
            bad.append((rid, f"bad metadata runs/{rid}/zarr.json ({type(e).__name__})"))
            t.add_row(rid, "?", "", "1")
            continue
        if status != "complete":
            t.add_row(rid, status, "", "not complete: not verified")
            continue
        meta = metadata_problem(g)  # a declared shape is never allocated, a foreign array never opened
        problems = (
            [f"bad metadata {meta}"] if meta else check_run(g, digests=not quick) + check_entries(g, digests=not quick)
        )
        bad += [(rid, p) for p in problems]
        t.add_row(rid, status, str(len(g.attrs.get("manifest") or {})), str(len(problems)))
    console = Console(width=200, markup=False)
    console.print(t)
    for rid, p in bad:
        console.print(f"{rid}: {p}")
    if bad:
        raise typer.Exit(1)


def _show_entries(store: str, run_id: str | None, entries: bool) -> None:
    from rich.table import Table

    from gkin.store import open_store

    if run_id is None or not entries:
        _fail("--run ID and --entries go together: gkin show STORE --run ID --entries")
    run = open_store(store, mode="r").run(run_id)
    rows = run.entries()
    t = Table(title=f"{store} · run {run_id}: {len(rows)} analysis entries")
    # the entry's name whole (what run.analysis() takes); the arrays wrap to the terminal
    t.add_column("entry", no_wrap=True, min_width=max([len(e["path"]) for e in rows] + [5]))
    t.add_column("status", no_wrap=True)
    t.add_column("arrays", overflow="fold")
    for e in rows:
        t.add_row(e["path"], str(e["status"]), ", ".join(f"{n}{tuple(sh)}" for n, sh in e["arrays"].items()))
    _console().print(t)


@command("The runs of STORE, their state, and what tells them apart.")
def show(
    store: str = typer.Argument(..., help="zarr store"),
    run: str | None = typer.Option(None, "--run", help="one run of the store (with --entries)"),
    entries: bool = typer.Option(False, "--entries", help="list the run's stored analysis entries"),
    params: bool = typer.Option(False, "--params", help="also every parameter that varies, run by run"),
    as_json: bool = typer.Option(False, "--json", help="everything as one JSON document (for scripts)"),
):
    """The runs in STORE: id, kind, engine and grains, status, frames, wall time and what tells a
    run apart from the others of its simulation; the sample's state at frame 0 of the main runs
    (solid fraction, coordination, H/W, anisotropies, inertial number, gaps). --params: every
    parameter that varies; --json: all of it for scripts; --run ID --entries: the analysis
    entries stored for one run."""
    from rich.table import Table

    if entries or run is not None:
        _show_entries(store, run, entries)
        return

    from gkin.analysis.state import SUMMARY, state_at, summary_cells
    from gkin.core.config import flatten
    from gkin.outputs.describe import distinguishing as _differs
    from gkin.outputs.describe import material as _material
    from gkin.store import open_store

    st = open_store(store, mode="r")
    runs = list(st.runs())
    _warn_broken(st)
    flat = {r.id: flatten(r.params) for r in runs}
    differs = _differs(runs, flat)
    states = {r.id: state_at(r, 0) for r in runs if r.n_frames and not r.parent}
    if as_json:
        import json as json_mod

        doc = {
            "store": store,
            "runs": [
                {
                    "run_id": r.id,
                    "kind": "branch" if r.parent else "main",
                    "material": _material(r),
                    "status": r.status,
                    "parent": r.parent,
                    "frames": r.n_frames,
                    "wall_s": r.attrs.get("timings", {}).get("wall_s"),
                    "differs": differs[r.id],
                    "params": r.params,
                    "state_frame0": {
                        q: (float(states[r.id][q]) if np.isfinite(states[r.id][q]) else None) for q, _, _ in SUMMARY
                    }
                    if r.id in states
                    else None,
                }
                for r in runs
            ],
            "ensembles": [
                {
                    "key": e.key,
                    "replicas": e.n,
                    "seeds": e.seeds,
                    "members": [m.id for m in e.members],
                    "analysed": e.g is not None,
                }
                for e in st.ensembles(runs)
            ],
        }
        typer.echo(json_mod.dumps(doc, indent=1, default=str))
        return
    console = _console()
    t = Table(title=f"{store}: {len(runs)} runs")
    t.add_column("run", no_wrap=True)
    t.add_column("kind", no_wrap=True)
    t.add_column("grains", no_wrap=True)
    t.add_column("status", no_wrap=True)
    t.add_column("frames", justify="right", no_wrap=True)
    t.add_column("wall s", justify="right", no_wrap=True)
    t.add_column("differs by", overflow="fold", ratio=1)
    for r in runs:
        par = r.parent
        kind = f"branch of {par['run_id'][:6]}:{par['frame']}" if par else "main"
        t.add_row(
            r.id,
            kind if console.width >= 100 else ("branch" if par else "main"),
            _material(r),
            r.status,
            str(r.n_frames),
            f"{r.attrs.get('timings', {}).get('wall_s', float('nan')):.0f}",
            differs[r.id],
        )
    console.print(t)
    groups = [e for e in st.ensembles(runs) if e.n > 1]
    if groups:  # the replicas of one physics: one row per ensemble
        g = Table(title=f"{len(groups)} ensembles (complete runs that differ by their seed only)")
        for col, kw in (
            ("ensemble", {"no_wrap": True}),
            ("grains", {"no_wrap": True}),
            ("kind", {"no_wrap": True}),
            ("replicas", {"justify": "right"}),
            ("seeds", {}),
            ("runs", {"overflow": "fold", "ratio": 1}),
            ("analysed", {}),
        ):
            g.add_column(col, **kw)
        for e in groups:
            b = e.params.get("branch")
            g.add_row(
                e.key,
                _material(e.members[0]),
                f"{b['condition']} branch" if b else "main",
                str(e.n),
                " ".join(map(str, sorted(e.seeds))),
                " ".join(m.id for m in e.members),
                "yes" if e.g is not None else "no",
            )
        console.print(g)
    if states:  # one row per quantity, one column per main run, as many tables as the width needs
        ids = list(states)
        k = next(k for k in range(6, 65) if len({rid[:k] for rid in ids}) == len(ids) or k >= max(map(len, ids)))
        per = max(1, (console.width - 12) // (max(k, 9) + 3))
        cells = {rid: summary_cells(states[rid]) for rid in ids}
        for c0 in range(0, len(ids), per):
            part = ids[c0 : c0 + per]
            s = Table(
                title="the sample at frame 0 (main runs)"
                + (f", {c0 + 1}–{c0 + len(part)} of {len(ids)}" if len(ids) > per else "")
            )
            s.add_column("", no_wrap=True)
            for rid in part:  # the shortest unique prefix (≥ 6 characters) names a column
                s.add_column(rid[:k], justify="right", no_wrap=True)
            for i, (_, head, _) in enumerate(SUMMARY):
                s.add_row(head, *[cells[rid][i] for rid in part])
            console.print(s)
        console.print(
            "φ solid fraction; Z, Z* coordination (Z* without rattlers); a = 2|⟨e²ⁱᶿ⟩| over the "
            "contact normals; |⟨e²ⁱᵠ⟩| over polygons' long axes; |ψ₆| hexatic order; I inertial "
            "number; gaps over the mean diameter (gkin.analysis.state)"
        )
    keys = sorted({k for d in flat.values() for k in d})
    varying = [k for k in keys if len({repr(d.get(k)) for d in flat.values()}) > 1]
    if params and varying:  # one row per run, one line per parameter: no column per run
        p = Table(title="parameters that vary")
        p.add_column("run", no_wrap=True)
        p.add_column("parameters", overflow="fold", ratio=1)
        for r in runs:
            p.add_row(r.id, "; ".join(f"{k}={flat[r.id].get(k)}" for k in varying if flat[r.id].get(k) is not None))
        console.print(p)
    elif varying:
        console.print(f"{len(varying)} parameters vary across the store: gkin show {store} --params")


# an object store gone during a command (network, server): the exception classes of botocore,
# aiohttp and the standard library by name, so that none of those packages is imported to know them
_UNREACHABLE = {
    "EndpointConnectionError",
    "ConnectTimeoutError",
    "ReadTimeoutError",
    "ConnectionClosedError",
    "ClientConnectorError",
    "ServerDisconnectedError",
    "ClientOSError",
    "ServerTimeoutError",
    "ConnectionError",
    "ConnectionRefusedError",
    "ConnectionResetError",
    "ConnectionAbortedError",
}


def _unreachable(e: BaseException) -> str | None:
    """One line for an exception whose cause is an unreachable endpoint (None: not one): the
    endpoint named, from the exception or else the store URLs of the command line."""
    import os
    import sys

    seen = set()
    while e is not None and id(e) not in seen:
        seen.add(id(e))
        if any(c.__name__ in _UNREACHABLE for c in type(e).__mro__):
            kw = getattr(e, "kwargs", None) or {}
            where = kw.get("endpoint_url")
            if where is None and getattr(e, "host", None):
                where = f"{e.host}:{getattr(e, 'port', '')}".rstrip(":")
            where = where or os.environ.get("AWS_ENDPOINT_URL") or "the object store"
            urls = [a for a in sys.argv[1:] if "://" in a]
            first = (str(e).strip().splitlines() or [type(e).__name__])[0][:200]
            return (
                f"{where} cannot be reached any more{' (store ' + urls[0] + ')' if urls else ''}: "
                f"{type(e).__name__}: {first}; what was being written stays incomplete (not shown as "
                f"complete; the same command resumes it)"
            )
        e = e.__cause__ or e.__context__
    return None


def main() -> None:
    import os
    import sys

    from gkin.errors import GkinError

    try:
        app()
    except GkinError as e:  # the one place errors become exit statuses (gkin.errors): 2 input, 1 surroundings
        sys.stdout.flush()
        print(f"gkin: error: {e}", file=sys.stderr, flush=True)
        sys.exit(e.exit_code)
    except Exception as e:  # typer's own exits are SystemExit, never here
        msg = _unreachable(e)
        if msg is None:
            raise
        sys.stdout.flush()
        print(f"gkin: error: {msg}", file=sys.stderr, flush=True)
        # the file system's event-loop threads would print their own tracebacks of the same
        # failure at exit: the command ends here, with its one line
        os._exit(1)


if __name__ == "__main__":
    main()
