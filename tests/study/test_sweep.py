"""gkin sweep on a real 2-worker LocalCluster: both workers used, resume, faults, an existing
cluster started by hand, and bad workflows."""

from __future__ import annotations

import hashlib
import os
import signal
import socket
import subprocess
import sys
import threading
from pathlib import Path

import pytest
from helpers import free_port, wait_for

import gkin
from gkin.core.config import ConfigError
from gkin.study import workflow

ROOT = Path(__file__).resolve().parents[2]

# small runs: 150 disks, 1 % of axial strain at 0.05 m/s, plus one branch each
TINY = """
[sweep]
name = "tiny"
seeds = [1, 2, 3]

[simulation]
seed = 1
[simulation.sample]
n_grains = 150
[simulation.consolidation]
equilibrium_ratio = 5e-3
[simulation.compression]
velocity = 0.05
axial_strain = 0.01
frame_every = 0.005

[branches]
at_strain = [0.005]
conditions = ["blocked"]
increment = 0.005

# two plugins' analyses, not every one: these tests are of the scheduling, resume and faults
# (every analysis doubled a sweep's time); tests/analysis/test_analysis.py has every analysis
[analysis]
plugins = ["gkin.analysis.state", "gkin.analysis.statistics"]
"""


def _wf(tmp_path, text=TINY, name="tiny.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.fixture(scope="session")
def cluster():
    from distributed import Client, LocalCluster

    cl = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None, silence_logs=40)
    client = Client(cl)
    yield cl, client
    client.close()
    cl.close()


def _task_events(client) -> list[dict]:
    return [msg for _, msg in client.get_events("gkin-task")]


def _run_bytes(store: Path, run_ids) -> dict:
    out = {}
    for rid in run_ids:
        base = store / "runs" / rid
        for f in sorted(base.rglob("*")):
            if f.is_file() and "analysis" not in f.relative_to(base).parts:
                out[str(f.relative_to(store))] = hashlib.sha256(f.read_bytes()).hexdigest()
    return out


@pytest.mark.cluster
@pytest.mark.slow
def test_sweep_uses_both_workers_then_resumes_without_computing(cluster, tmp_path):
    from gkin.study.sweep import run_sweep

    cl, client = cluster
    wf = workflow.load(_wf(tmp_path))
    assert len(wf.runs) == 6 and len(wf.branch_runs()) == 3
    store = tmp_path / "s.zarr"
    before = len(_task_events(client))
    res = run_sweep(wf, str(store), scheduler=cl.scheduler_address, progress=False)
    assert not res.failed and res.submitted == 6
    events = _task_events(client)[before:]
    assert len(events) == 6
    assert len({e["worker"] for e in events}) == 2, "both workers must have run tasks"
    st = gkin.open(store)
    assert sorted(st.run_ids()) == sorted(r.run_id for r in wf.runs)
    for r in st.runs():
        assert r.complete and r.attrs["worker"] in {e["worker"] for e in events}
    # branches name their parents, and ran after them
    for spec in wf.branch_runs():
        assert st.run(spec.run_id).parent["run_id"] == spec.parent

    # resume: nothing runs, no stored byte of a complete run changes
    snapshot = _run_bytes(store, st.run_ids())
    n_events = len(_task_events(client))
    res2 = run_sweep(wf, str(store), scheduler=cl.scheduler_address, progress=False)
    assert res2.submitted == 0 and all(r["status"] == "skipped" for r in res2.rows)
    client.run(lambda: None)  # a round trip to every worker: any event they had sent has arrived
    assert len(_task_events(client)) == n_events
    assert _run_bytes(store, st.run_ids()) == snapshot


@pytest.mark.cluster
@pytest.mark.slow
def test_incomplete_run_is_redone_and_failed_run_recorded(cluster, tmp_path):
    from gkin.study.sweep import run_sweep

    cl, client = cluster
    text = TINY.replace("seeds = [1, 2, 3]", "seeds = [1, 2]").replace(
        '[branches]\nat_strain = [0.005]\nconditions = ["blocked"]\nincrement = 0.005\n', ""
    )
    wf = workflow.load(_wf(tmp_path, text))
    # a run that cannot consolidate in one step: it raises on purpose
    bad = (
        TINY.replace("seeds = [1, 2, 3]", "seeds = [7]")
        .replace("[simulation.consolidation]\n", "[simulation.consolidation]\nmax_steps = 1\ncheck_every = 1\n")
        .replace('[branches]\nat_strain = [0.005]\nconditions = ["blocked"]\nincrement = 0.005\n', "")
    )
    wf_bad = workflow.load(_wf(tmp_path, bad, "bad.toml"))
    store = tmp_path / "s.zarr"
    # an incomplete leftover of the first run: resume must redo it, not skip it
    st = gkin.open(store)
    st.create_run(wf.runs[0].run_id, {"params": {}})
    assert not st.run(wf.runs[0].run_id).complete
    res = run_sweep(wf, str(store), scheduler=cl.scheduler_address, progress=False)
    assert res.submitted == 2 and not res.failed
    assert all(r.complete for r in gkin.open(store).runs())
    res = run_sweep(wf_bad, str(store), scheduler=cl.scheduler_address, progress=False)
    assert len(res.failed) == 1 and "max_steps" in res.failed[0]["error"]
    failed = gkin.open(store).run(wf_bad.runs[0].run_id)
    assert failed.status == "failed" and "ConsolidationError" in failed.attrs["error"]
    assert sum(r.complete for r in gkin.open(store).runs()) == 2


@pytest.mark.cluster
@pytest.mark.slow
def test_worker_killed_mid_run_is_redone_elsewhere(cluster, tmp_path):
    from gkin.study.sweep import run_sweep

    cl, client = cluster
    text = (
        TINY.replace("seeds = [1, 2, 3]", "seeds = [11, 12]")
        .replace("axial_strain = 0.01", "axial_strain = 0.03")
        .replace('[branches]\nat_strain = [0.005]\nconditions = ["blocked"]\nincrement = 0.005\n', "")
    )
    wf = workflow.load(_wf(tmp_path, text))
    store = tmp_path / "s.zarr"
    before = len(_task_events(client))
    out = {}
    th = threading.Thread(
        target=lambda: out.setdefault("res", run_sweep(wf, str(store), scheduler=cl.scheduler_address, progress=False))
    )
    th.start()

    def executing():  # (run id, worker pid) of a run with a frame written and not complete
        events = _task_events(client)[before:]
        for r in gkin.open(store, mode="r").runs():
            ev = [e for e in events if e["run"] == r.id]
            if r.status == "running" and r.n_frames >= 1 and ev:
                return r.id, ev[-1]["pid"], r.n_frames
        return None

    killed, pid, _ = wait_for(executing, 300, "a run of the sweep to be executing")
    os.kill(pid, signal.SIGKILL)
    # provably mid-run: right after the kill the run is still incomplete, short of its frames
    # (its retry can only start once the scheduler has seen the worker die)
    after = gkin.open(store, mode="r").run(killed)
    assert not after.complete and after.n_frames < 1 + round(0.03 / 0.005), (after.status, after.n_frames)
    th.join(timeout=600)
    res = out["res"]
    assert not res.failed, res.rows
    st = gkin.open(store)
    assert sorted(st.run_ids()) == sorted(r.run_id for r in wf.runs)  # none duplicated
    assert all(r.complete for r in st.runs())
    attempts = [e for e in _task_events(client)[before:] if e["run"] == killed]
    assert len(attempts) >= 2  # the killed run was started again


@pytest.mark.cluster
@pytest.mark.slow
def test_existing_cluster_by_address(tmp_path):
    port = free_port()
    bindir = Path(sys.executable).parent
    dask = str(bindir / "dask")
    procs = [
        subprocess.Popen(
            [dask, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--dashboard-address", ":0", "--no-show"],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            cwd=tmp_path,
        )
    ]
    try:
        wait_for(
            lambda: socket.create_connection(("127.0.0.1", port), timeout=1).close() or True,
            60,
            "the scheduler to listen",
        )
        for _ in range(2):
            procs.append(
                subprocess.Popen(
                    [dask, "worker", f"tcp://127.0.0.1:{port}", "--nthreads", "1", "--nworkers", "1", "--no-dashboard"],
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                    cwd=tmp_path,
                )
            )
        from distributed import Client

        with Client(f"tcp://127.0.0.1:{port}", timeout=30) as c:  # both workers are up before the sweep
            workers = wait_for(
                lambda: len(c.scheduler_info()["workers"]) == 2 and set(c.scheduler_info()["workers"]),
                120,
                "two workers to join the scheduler",
            )
        text = TINY.replace("seeds = [1, 2, 3]", "seeds = [21, 22]").replace(
            '[branches]\nat_strain = [0.005]\nconditions = ["blocked"]\nincrement = 0.005\n', ""
        )
        text += f'\n[report]\nout = "{tmp_path / "ext-report"}"\n'
        wfp = _wf(tmp_path, text)
        store = tmp_path / "ext.zarr"
        r = subprocess.run(
            [
                sys.executable,
                "-m",
                "gkin.cli",
                "sweep",
                str(wfp),
                "--store",
                str(store),
                "--scheduler",
                f"tcp://127.0.0.1:{port}",
                "--quiet",
            ],
            capture_output=True,
            text=True,
            cwd=ROOT,
            timeout=600,
        )
        assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
        st = gkin.open(store)
        assert len(st.run_ids()) == 2 and all(x.complete for x in st.runs())
        assert {x.attrs["worker"] for x in st.runs()} <= workers  # ran on the given cluster's workers
        assert (tmp_path / "ext-report" / "index.html").is_file()  # the sweep ends with its report
    finally:
        for p in reversed(procs):
            p.send_signal(signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()


BAD_WORKFLOWS = [
    ("[sweep]\nnmae = 'x'\n", r"nmae = 'x' in \[sweep\]: unknown key"),
    ('[grid]\n"contact.friction" = []\n', r"contact.friction = \[\] in \[grid\]: must list at least one value"),
    ("[grid]\n\"contact.friction\" = ['high']\n", r"friction = 'high' in \[contact\]: must be a number"),
    ('[grid]\n"contact.frction" = [0.3]\n', r"frction = 0.3 in \[contact\]: unknown key"),
    ("[sweep]\nseeds = 3\n", r"seeds = 3 in \[sweep\]: must be a list"),
    ("[cluster]\nworkers = 'two'\n", r"workers = 'two' in \[cluster\]: must be an integer"),
    ("[branches]\nat_strain = [0.013]\nconditions = ['blocked']\n", r"at_strain = 0.013 in \[branches\]"),
    (
        "[[simulation]]\nname = 'a'\n[[simulation]]\nseed = 2\n",
        r"name = None in \[\[simulation\]\]: each simulation needs a name",
    ),
    (
        "[[simulation]]\nname = 'a'\n[[simulation]]\nname = 'b'\nseed = 2\n[branches]\nof = ['c']\nat_strain = [0.0]\nconditions = ['free']\n",
        r"of = \['c'\] in \[branches\]: 'c' is not a simulation name",
    ),
    (
        "[simulation]\nengine = 'cd'\n[simulation.sample]\nshape = 'square'\n",
        r"shape = 'square' in \[sample\]: must be one of",
    ),
    ("[simulation.sample]\nshape = 'polygon'\n", r"shape = 'polygon' in \[sample\]: engine 'dem' takes only 'disk'"),
    # the analyses are checked before anything is computed
    (
        "[analysis]\nplugins = ['nonexistent']\n",
        r"plugin = 'nonexistent': no such plugin or analysis .* in \[analysis\]",
    ),
    ("[analysis]\nmodules = ['no_such_module']\n", r"plugin = 'no_such_module': cannot be imported .* in \[analysis\]"),
    ("[analysis]\nstrain_window = nan\n", r"strain_window = nan in \[analysis\]: must be finite numbers"),
    ("[analysis]\nstrain_window = -0.01\n", r"strain_window = -0.01 in \[analysis\]"),
    ("[grid]\n\"branch.parent\" = ['abc']\n", r"branch.parent = \['abc'\] in \[grid\]: \[branch\] cannot be swept"),
    ("[report]\nout = 'README.md'\n", r"out = 'README.md' in \[report\]: is a file"),
    (
        "[[simulation]]\nname = 'a'\n[[simulation]]\nname = 'b'\n",
        r"name = 'b' in \[\[simulation\]\]: the same run as simulation 'a'",
    ),
    # the threads named where they were given (a traceback for a string; [cluster] named for 0)
    ("[simulation.backend]\nthreads = 'two'\n", r"threads = 'two' in \[simulation.backend\]: must be a whole number"),
    ("[simulation.backend]\nthreads = 0\n", r"threads = 0 in \[simulation.backend\]: must be a whole number"),
    ("[cluster]\nthreads_per_worker = 0\n", r"threads_per_worker = 0 in \[cluster\]: must be >= 1"),
    # input that was dropped without a word
    (
        "[sweep]\nseeds = [1, 2]\n[grid]\nseed = [3, 4]\n",
        r"seed = \[3, 4\] in \[grid\]: the seeds are given by "
        r"\[sweep\] seeds already",
    ),
    (
        "[simulation.branch]\nparent = 'abc'\n",
        r"branch = \{'parent': 'abc'\} in \[simulation\]: a simulation is a "
        r"main run",
    ),
    (
        "[simulation.compression]\naxial_strain = 0.9\nframe_every = 0.1\n[branches]\nat_strain = [0.9]\n"
        "conditions = ['free']\nincrement = 0.2\n",
        r"increment = 0.2 in \[branches\]: from at_strain = 0.9 a branch "
        r"would end at 1.1; it must end below an axial strain of 1",
    ),
    (
        "[branches]\nat_strain = [0.01]\nconditions = ['blocked']\nframe_every = -1.0\n",
        r"frame_every = -1.0 in \[branches\]: must be > 0",
    ),
    # a list's values checked one by one, as the section's dataclass declares them
    (
        "[branches]\nat_strain = [0.0]\nconditions = ['spinning']\n",
        r"conditions = \['spinning'\] in \[branches\]: every value must be one of 'free', 'blocked', "
        r"'bonded' \('spinning' is not\)",
    ),
    ("[sweep]\nseeds = [1, -2]\n", r"seeds = \[1, -2\] in \[sweep\]: every value must be >= 0 \(-2 is not\)"),
    ("[analysis]\nplugins = 'rotation'\n", r"plugins = 'rotation' in \[analysis\]: must be a list"),
    ("[report]\nitems = ['nosuchitem']\n", r"items = 'nosuchitem' in \[report\]: not a plugin item or plugin name"),
    # a window the stored frames cannot make (it was rounded to 1 frame) or longer than every run
    (
        "[analysis]\nstrain_window = 0.003\n",
        r"strain_window = 0.003 in \[analysis\]: run [0-9a-f]+ stores a frame "
        r"every 0.005 of axial strain; the window must be a whole number of them",
    ),
    (
        "[analysis]\nstrain_window = 0.5\n",
        r"strain_window = 0.5 in \[analysis\]: longer than every run \(the longest "
        r"covers 0.2 of axial strain\)",
    ),
]


@pytest.mark.parametrize("text,message", BAD_WORKFLOWS)
def test_bad_workflow_exits_2_and_writes_nothing(text, message, tmp_path):
    import re

    wfp = _wf(tmp_path, text, "bad.toml")
    store = tmp_path / "never.zarr"
    r = subprocess.run(
        [sys.executable, "-m", "gkin.cli", "sweep", str(wfp), "--store", str(store)],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    lines = [l for l in r.stderr.splitlines() if l.strip()]
    assert r.returncode == 2 and len(lines) == 1 and re.search(message, lines[0]), r.stderr
    assert not store.exists()


def test_store_path_that_is_a_file_exits_2(tmp_path):
    wfp = _wf(tmp_path)
    f = tmp_path / "afile"
    f.write_text("x")
    r = subprocess.run(
        [sys.executable, "-m", "gkin.cli", "sweep", str(wfp), "--store", str(f)],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert r.returncode == 2 and "is a file" in r.stderr and f.read_text() == "x"


def test_dry_run_prints_the_table_and_writes_nothing(tmp_path):
    wfp = _wf(tmp_path)
    store = tmp_path / "dry.zarr"
    r = subprocess.run(
        [sys.executable, "-m", "gkin.cli", "sweep", str(wfp), "--store", str(store), "--dry-run"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env={**os.environ, "COLUMNS": "200"},
    )
    assert r.returncode == 0
    wf = workflow.load(wfp)
    for spec in wf.runs:
        assert spec.run_id in r.stdout
    assert "blocked@0.005" in r.stdout and not store.exists()


def test_grid_zip_and_seeds_expand():
    wf = workflow.from_dict(
        {
            "sweep": {"replicas": 2},
            "grid": {"contact.friction": [0.3, 0.5]},
            "zip": {"sample.n_grains": [200, 400], "compression.velocity": [0.05, 0.02]},
        }
    )
    assert len(wf.runs) == 2 * 2 * 2
    combos = {(r.cfg.contact.friction, r.cfg.sample.n_grains, r.cfg.compression.velocity, r.cfg.seed) for r in wf.runs}
    assert (0.5, 400, 0.02, 2) in combos and (0.3, 200, 0.02, 1) not in combos
    assert len({r.run_id for r in wf.runs}) == 8
    with pytest.raises(ConfigError, match=r"in \[zip\]: every list in \[zip\] must have the same length"):
        workflow.from_dict({"zip": {"seed": [1, 2], "contact.friction": [0.3]}})


def test_replicas_per_simulation_and_their_branches():
    """[[simulation]] replicas = R: seeds seed … seed + R − 1 (replica 0 is the run without
    replicas), branches of every replica; refused beside [sweep] seeds, or not a whole number."""
    sims = [{"name": "a", "seed": 4, "replicas": 3}, {"name": "b", "contact": {"friction": 0.5}}]
    wf = workflow.from_dict(
        {"simulation": sims, "branches": {"at_strain": [0.01], "conditions": ["blocked"], "increment": 0.01}}
    )
    a = [r for r in wf.main_runs() if r.varying["simulation"] == "a"]
    assert [r.cfg.seed for r in a] == [4, 5, 6]
    plain = workflow.from_dict({"simulation": [{"name": "a", "seed": 4}, sims[1]]})
    assert a[0].run_id == plain.main_runs()[0].run_id
    assert sorted(r.parent for r in wf.branch_runs()) == sorted([r.run_id for r in wf.main_runs()])
    from gkin.store.ensembles import ensemble_key

    assert len({ensemble_key(r.cfg.physics_dict()) for r in a}) == 1
    assert len({ensemble_key(r.cfg.physics_dict()) for r in wf.branch_runs() if r.varying["simulation"] == "a"}) == 1
    with pytest.raises(
        ConfigError, match=r"replicas = 3 in \[\[simulation\]\] 'a': the seeds are given by \[sweep\] seeds"
    ):
        workflow.from_dict({"sweep": {"seeds": [1, 2]}, "simulation": sims})
    for bad in (0, 2.5, True, "3"):
        with pytest.raises(ConfigError, match=r"replicas = .* must be a whole number of replicas >= 1"):
            workflow.from_dict({"simulation": [{"name": "a", "replicas": bad}, sims[1]]})


def test_shipped_workflows_expand():
    for name in (
        "quick",
        "neighbours",
        "rotation",
        "tab2_ensemble",
        "tab2_ensemble_polygons",
        "tab2_ensemble_disks",
        "quasistatic",
        "rotation_replicas",
        "rotation_ensemble",
    ):
        wf = workflow.load(ROOT / "workflows" / f"{name}.toml")
        assert wf.runs
    rot = workflow.load(ROOT / "workflows" / "rotation.toml")
    assert {r.cfg.branch.condition for r in rot.branch_runs()} == {"free", "blocked", "bonded"}
    main = {r.varying["simulation"]: r.cfg for r in rot.main_runs()}
    assert main["tab1-dem-disks"].sample.n_grains == 2500 and main["tab1-dem-disks"].engine == "dem"
    # Tab. II: three contact-dynamics materials, branches only from the Tab. I run
    tab2 = [c for n, c in main.items() if n.startswith("tab2")]
    assert {c.sample.shape for c in tab2} == {"disk", "polygon", "elongated"}
    for c in tab2:
        assert c.engine == "cd" and c.sample.n_grains == 2000
        assert (c.sample.d_min, c.sample.d_max) == (1e-3, 3e-3)
        assert (c.contact.friction, c.contact.wall_friction, c.cd.restitution) == (0.3, 0.0, 0.0)
        assert c.lateral_stress == 1e4 and c.compression.axial_strain == 0.2
    assert {r.parent for r in rot.branch_runs()} == {r.run_id for r in rot.main_runs() if r.cfg.engine == "dem"}
    # the ensemble: seeds 1-5 of the disk and polygon tests, its seed 1 the main job's very runs
    ens = workflow.load(ROOT / "workflows" / "tab2_ensemble.toml")
    assert sorted((r.cfg.sample.shape, r.cfg.seed) for r in ens.main_runs()) == [
        (shape, seed) for shape in ("disk", "polygon") for seed in range(1, 6)
    ]
    ens_ids = {r.run_id for r in ens.main_runs()}
    assert {main[n].run_id() for n in ("tab2-cd-disks", "tab2-cd-polygons")} <= ens_ids
    # more polygon tests, seeds 6-25, into the same store
    more = workflow.load(ROOT / "workflows" / "tab2_ensemble_polygons.toml")
    assert sorted((r.cfg.sample.shape, r.cfg.seed) for r in more.main_runs()) == [("polygon", s) for s in range(6, 26)]
    assert more.store == ens.store and not ({r.run_id for r in more.main_runs()} & ens_ids)
    # and five more disk tests, seeds 6-10
    disks = workflow.load(ROOT / "workflows" / "tab2_ensemble_disks.toml")
    assert sorted((r.cfg.sample.shape, r.cfg.seed) for r in disks.main_runs()) == [("disk", s) for s in range(6, 11)]
    assert disks.store == ens.store and not (
        {r.run_id for r in disks.main_runs()} & (ens_ids | {r.run_id for r in more.main_runs()})
    )


ONE_RUN = TINY.replace("seeds = [1, 2, 3]", "seeds = [1]").replace(
    '[branches]\nat_strain = [0.005]\nconditions = ["blocked"]\nincrement = 0.005\n', ""
)


def test_analysis_checked_before_computing_in_dry_run_too(tmp_path):
    wfp = _wf(
        tmp_path,
        TINY.replace('plugins = ["gkin.analysis.state", "gkin.analysis.statistics"]', "plugins = ['nonexistent']"),
    )
    r = subprocess.run(
        [sys.executable, "-m", "gkin.cli", "sweep", str(wfp), "--store", str(tmp_path / "s.zarr"), "--dry-run"],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert r.returncode == 2 and "nonexistent" in r.stderr and len(r.stderr.strip().splitlines()) == 1


@pytest.mark.cluster
@pytest.mark.slow
def test_killed_between_completion_and_analyses_the_next_sweep_finishes_them(cluster, tmp_path):
    """A run complete without its analyses (the coordinator killed in between), or with an entry
    that lost an array, is not 'skipped': the next sweep evaluates what is missing, and only that."""
    import shutil

    from gkin.analysis.evaluate import evaluate_run, pending
    from gkin.study.sweep import run_sweep

    cl, _ = cluster
    text = TINY.replace("seeds = [1, 2, 3]", "seeds = [1, 2]").replace(
        '[branches]\nat_strain = [0.005]\nconditions = ["blocked"]\nincrement = 0.005\n', ""
    )
    wf = workflow.load(_wf(tmp_path, text))
    store = tmp_path / "s.zarr"
    assert not run_sweep(wf, str(store), scheduler=cl.scheduler_address, progress=False).failed
    a, b = (r.run_id for r in wf.runs)
    shutil.rmtree(store / "runs" / a / "analysis")  # killed before its analyses
    entry = store / "runs" / b / "analysis" / "estimator" / "sample"
    shutil.rmtree(next(p for p in sorted(entry.iterdir()) if p.is_dir()))  # an entry that lost an array
    two = wf.analysis.plugins
    assert pending(str(store), a, plugins=two) and pending(str(store), b, plugins=two) == ["estimator/sample"]
    res = run_sweep(wf, str(store), scheduler=cl.scheduler_address, progress=False)
    assert res.submitted == 0 and res.analysed == 2 and {r["status"] for r in res.rows} == {"analysed"}
    for rid in (a, b):
        assert pending(str(store), rid, plugins=two) == []
        assert all(x["status"] == "skipped" for x in evaluate_run(str(store), rid, plugins=two))
    assert run_sweep(wf, str(store), scheduler=cl.scheduler_address, progress=False).analysed == 0


def test_a_second_writer_is_refused_in_one_line_and_writes_nothing(tmp_path):
    from gkin.store.lease import held, lease_path

    wfp = _wf(tmp_path, ONE_RUN)
    store = tmp_path / "s.zarr"
    with held(str(store), "a test"):
        r = subprocess.run(
            [sys.executable, "-m", "gkin.cli", "sweep", str(wfp), "--store", str(store)],
            capture_output=True,
            text=True,
            cwd=ROOT,
        )
        lines = [l for l in r.stderr.splitlines() if l.strip()]
        assert r.returncode == 1 and len(lines) == 1 and "in use by a test" in lines[0], r.stderr
        assert not store.exists()
    assert not os.path.exists(lease_path(str(store)))  # released


def test_a_dead_holders_lease_is_taken_over(tmp_path):
    import json

    from gkin.store.lease import StoreBusy, acquire, lease_path, release

    store = str(tmp_path / "s.zarr")
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    path = lease_path(store)
    with open(path, "w") as f:
        json.dump({"pid": int(dead.stdout), "host": socket.gethostname(), "command": "gkin sweep", "since": 0}, f)
    got = acquire(store, "me")
    assert got == path and json.load(open(path))["pid"] == os.getpid()
    with pytest.raises(StoreBusy, match="in use by me"):
        acquire(store, "another")
    release(got)
    assert not os.path.exists(path)


@pytest.mark.slow
def test_two_sweeps_at_once_one_refused_and_every_entry_whole(tmp_path):
    from gkin.analysis.evaluate import pending

    wfp = _wf(tmp_path, ONE_RUN)
    store = tmp_path / "s.zarr"
    cmd = [sys.executable, "-m", "gkin.cli", "sweep", str(wfp), "--store", str(store), "--workers", "1", "--quiet"]
    procs = [
        subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT) for _ in range(2)
    ]
    outs = [p.communicate(timeout=600) for p in procs]
    codes = sorted(p.returncode for p in procs)
    assert codes == [0, 1], outs
    refused = next(o for p, o in zip(procs, outs) if p.returncode == 1)
    assert "in use by gkin sweep" in refused[1] and len(refused[1].strip().splitlines()) == 1
    st = gkin.open(store)
    assert all(r.complete for r in st.runs()) and len(list(st.runs())) == 1
    two = workflow.load(wfp).analysis.plugins
    assert all(pending(str(store), r.id, plugins=two) == [] for r in st.runs())
    r = subprocess.run(
        [sys.executable, "-m", "gkin.cli", "report", str(store), "--out", str(tmp_path / "rep"), "--quiet"],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert r.returncode == 0, r.stderr


def test_a_lease_being_written_is_not_taken_over(tmp_path):
    """Between its maker's lock and its write the lease file is empty: a second writer must not
    read that as free; an empty lease nobody locks (its maker died before writing) is free."""
    import fcntl

    from gkin.store.lease import StoreBusy, acquire, lease_path, release

    store = str(tmp_path / "s.zarr")
    fd = os.open(lease_path(store), os.O_RDWR | os.O_CREAT)
    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # a maker that has locked but not yet written
    with pytest.raises(StoreBusy, match="in use by another process"):
        acquire(store, "me")
    os.close(fd)  # it dies: the system releases its lock
    release(acquire(store, "me"))
