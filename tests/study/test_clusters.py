"""Batch clusters (dask-jobqueue) without a batch system: the job scripts a SLURM or PBS sweep
would submit, the [cluster] table's errors, and a real sweep on jobqueue jobs started as local
subprocesses, handed to the same code path as --scheduler."""

import subprocess
import sys
from pathlib import Path

import pytest

import gkin
from gkin.study import workflow

ROOT = Path(__file__).resolve().parents[2]
BASE = """
[sweep]
name = "batch"
seeds = [{seeds}]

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

# two plugins' analyses (tests of the cluster path, not of the analyses)
[analysis]
plugins = ["gkin.analysis.state", "gkin.analysis.statistics"]

[cluster]
{cluster}
"""
SLURM = (
    'kind = "slurm"\ncores = 8\nmemory = "32GB"\nwalltime = "04:00:00"\nqueue = "compute"\naccount = "proj42"\n'
    'jobs = 3\nprologue = ["module load python/3.11", "source ~/venv/bin/activate"]'
)


def _write(tmp_path, cluster, seeds="1, 2", name="wf.toml"):
    p = tmp_path / name
    p.write_text(BASE.format(cluster=cluster, seeds=seeds))
    return p


def _dry(path, *extra):
    return subprocess.run(
        [sys.executable, "-m", "gkin.cli", "sweep", str(path), "--dry-run", *extra],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env={"COLUMNS": "200", "PATH": str(Path(sys.executable).parent)},
    )


def test_a_batch_cluster_without_dask_jobqueue_names_the_hpc_extra(tmp_path):
    """dask-jobqueue is the ``hpc`` extra: a SLURM sweep without it is one line naming the extra,
    exit 1, and no store."""
    from helpers import gkin_without

    wf = _write(tmp_path, SLURM)
    r = subprocess.run(
        [*gkin_without("dask_jobqueue"), "sweep", str(wf), "--dry-run", "--store", str(tmp_path / "s.zarr")],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=300,
    )
    lines = [x for x in r.stderr.splitlines() if x.strip() and not x.startswith("[Taichi]")]
    assert r.returncode == 1, r.stderr
    assert lines == [
        "gkin: error: kind = 'slurm' in [cluster] needs dask_jobqueue, which is not installed: pip install 'gkin[hpc]'"
    ], r.stderr
    assert not (tmp_path / "s.zarr").exists()


def test_slurm_job_script(tmp_path):
    r = _dry(_write(tmp_path, SLURM))
    assert r.returncode == 0, r.stderr
    out = r.stdout
    for line in (
        "#SBATCH -p compute",
        "#SBATCH -A proj42",
        "#SBATCH -t 04:00:00",
        "#SBATCH --cpus-per-task=8",
        "module load python/3.11",
        "source ~/venv/bin/activate",
    ):
        assert line in out, line
    assert "--nworkers 8" in out and "--nthreads 1" in out  # one single-threaded worker per core
    assert "slurm cluster: 3 jobs of 8 cores" in out


def test_pbs_job_script_and_adaptive_scaling(tmp_path):
    text = SLURM.replace('kind = "slurm"', 'kind = "pbs"').replace("jobs = 3", "min_jobs = 1\nmax_jobs = 6")
    r = _dry(_write(tmp_path, text))
    assert r.returncode == 0, r.stderr
    out = r.stdout
    for line in ("#PBS -q compute", "#PBS -A proj42", "walltime=04:00:00", "ncpus=8"):
        assert line in out, line
    assert "pbs cluster: adaptive, 1–6 jobs" in out


def test_cli_cluster_option_overrides_the_kind(tmp_path):
    r = _dry(_write(tmp_path, SLURM), "--cluster", "pbs")
    assert r.returncode == 0 and "#PBS" in r.stdout and "#SBATCH" not in r.stdout, r.stderr


@pytest.mark.parametrize(
    "cluster, message",
    [
        ('kind = "lsf"', "kind = 'lsf' in [cluster]: must be one of 'local', 'slurm', 'pbs', 'subprocess'"),
        ('kind = "slurm"\ncores = 4', "memory in [cluster]: required for kind = 'slurm'"),
        ("cores = 4", "cores = 4 in [cluster]: only for kind = slurm, pbs or subprocess"),
        ('kind = "slurm"\ncores = 4\nmemory = "8GB"\njobs = 2\nmax_jobs = 4', "not both"),
        (
            'kind = "slurm"\ncores = 4\nmemory = "8GB"\nprocesses = 8',
            "processes = 8 in [cluster]: must be <= cores = 4",
        ),
        (
            'kind = "slurm"\ncores = 4\nmemory = "8GB"\nmin_jobs = 3\nmax_jobs = 2',
            "min_jobs = 3 in [cluster]: must be <= max_jobs",
        ),
        (
            'kind = "subprocess"\ncores = 1\nmemory = "lots"',
            "memory = 'lots' in [cluster]: must be an amount of memory",
        ),
        (
            'kind = "slurm"\ncores = 1\nmemory = "4GB"\nwalltime = "forever"',
            "walltime = 'forever' in [cluster]: must be a time the batch system takes",
        ),
    ],
    ids=["kind", "memory", "local-with-cores", "jobs-and-adaptive", "processes", "min-max", "memory-unit", "walltime"],
)
def test_cluster_table_errors(tmp_path, cluster, message):
    r = _dry(_write(tmp_path, cluster))
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2 and len(lines) == 1 and message in lines[0], r.stderr


@pytest.mark.cluster
@pytest.mark.slow
def test_a_sweep_on_jobqueue_jobs_takes_the_scheduler_path(tmp_path, monkeypatch):
    """kind = "subprocess": dask-jobqueue starts a scheduler and one job of two workers as local
    processes; the sweep connects to its address through client_for, as with --scheduler."""
    from gkin.study import sweep as sweep_mod

    seen = []
    real = sweep_mod.client_for
    monkeypatch.setattr(
        sweep_mod, "client_for", lambda address=None, workers=None: (seen.append(address), real(address, workers))[1]
    )
    wf = workflow.load(
        _write(tmp_path, 'kind = "subprocess"\ncores = 2\nprocesses = 2\nmemory = "4GB"\njobs = 1', seeds="41, 42")
    )
    store = tmp_path / "s.zarr"
    res = sweep_mod.run_sweep(wf, str(store), progress=False)
    assert not res.failed, res.rows
    assert len(seen) == 1 and seen[0].startswith("tcp://")  # the batch scheduler, as an address
    st = gkin.open(store)
    assert sorted(st.run_ids()) == sorted(r.run_id for r in wf.runs) and all(r.complete for r in st.runs())
    workers = {r.attrs["worker"] for r in st.runs()}
    assert workers and all(w.startswith("tcp://") for w in workers)


@pytest.mark.slow
def test_ctrl_c_of_a_batch_sweep_says_what_is_kept(tmp_path):
    """Importing dask_jobqueue sets the process's SIGINT handler to ``sys.exit()`` (its runner
    module does, at import): Ctrl-C of a sweep on a batch cluster must still exit 130 and say what
    is kept, as a local sweep's does, and leave no run that looks complete."""
    from helpers import ctrl_c_mid_run

    p = _write(tmp_path, 'kind = "subprocess"\ncores = 2\nprocesses = 2\nmemory = "4GB"\njobs = 1', seeds="41")
    p.write_text(p.read_text().replace("axial_strain = 0.01", "axial_strain = 0.3"))
    store = tmp_path / "s.zarr"
    rc, err = ctrl_c_mid_run(["sweep", p, "--store", store, "--quiet"], store, ROOT)
    assert rc == 130 and "gkin: interrupted; complete runs are kept" in err, (rc, err)
    assert not any(r.complete for r in gkin.open(store, mode="r").runs())
