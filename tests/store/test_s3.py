"""A store on object storage: sweep (two workers writing concurrently), resume, analyze, verify and
report at an s3:// URL, against a local S3-compatible server (moto's server mode, as the zarr and
fsspec projects test), credentials from the usual environment variables and none in the store."""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from helpers import free_port

pytestmark = [pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[2]
SECRET = "gkin-test-secret-0123456789"
WF = """
[sweep]
name = "s3"
seeds = [51, 52]

[simulation]
[simulation.sample]
n_grains = 150
[simulation.consolidation]
equilibrium_ratio = 5e-3
[simulation.compression]
velocity = 0.05
axial_strain = 0.01
frame_every = 0.005

# two plugins' analyses, not every one: each stored array is a few objects on the server, and
# the whole set makes this test minutes long against moto without testing more of the S3 path
[analysis]
plugins = ["gkin.analysis.state", "gkin.analysis.statistics"]
"""


def _moto(key: str, secret: str, **env_extra):
    """A local S3 server (moto's server mode) with the bucket ``gkin``: (server, env, client);
    ``env`` the environment a gkin command reaches it with (credentials from the usual variables)."""
    moto_server = pytest.importorskip("moto.server")
    import boto3

    port = free_port()
    endpoint = f"http://127.0.0.1:{port}"
    server = moto_server.ThreadedMotoServer(ip_address="127.0.0.1", port=port, verbose=False)
    server.start()
    env = {
        **os.environ,
        "AWS_ACCESS_KEY_ID": key,
        "AWS_SECRET_ACCESS_KEY": secret,
        "AWS_DEFAULT_REGION": "us-east-1",
        "AWS_ENDPOINT_URL": endpoint,
        "COLUMNS": "200",
        **env_extra,
    }
    client = boto3.client(
        "s3", endpoint_url=endpoint, aws_access_key_id=key, aws_secret_access_key=secret, region_name="us-east-1"
    )
    client.create_bucket(Bucket="gkin")
    return server, env, client


@pytest.fixture(scope="module")
def s3():
    pytest.importorskip("s3fs")
    server, env, client = _moto("gkin-test-key", SECRET)
    yield env, client
    server.stop()


def _gkin(env, *args, timeout=600):
    return subprocess.run(
        [sys.executable, "-m", "gkin.cli", *args], capture_output=True, text=True, env=env, cwd=ROOT, timeout=timeout
    )


def test_sweep_resume_analyze_verify_report_on_s3(s3, tmp_path):
    env, client = s3
    wf = tmp_path / "s3.toml"
    wf.write_text(WF)
    url = "s3://gkin/study.zarr"
    r = _gkin(env, "sweep", str(wf), "--store", url, "--workers", "2", "--quiet")
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    # the two seeds are an ensemble, evaluated by this sweep (fsspec's cached listing of the
    # coordinator hid the workers' runs from it: "ensembles: 0", then recomputed by every resume)
    assert re.search(r"ensembles: 1, [1-9]\d* entries computed", r.stdout), r.stdout[-2000:]
    env_py = {k: v for k, v in env.items()}
    code = (
        "import gkin, json; st = gkin.open('s3://gkin/study.zarr', mode='r'); "
        "print(json.dumps([[r.id, r.status, r.attrs.get('worker'), r.n_frames] for r in st.runs()]))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env_py)
    rows = __import__("json").loads(out.stdout.strip().splitlines()[-1])
    assert len(rows) == 2 and all(s == "complete" and n == 3 for _, s, _, n in rows), rows
    assert len({w for _, _, w, _ in rows}) == 2  # the two runs were written by two workers

    def etags() -> dict:  # every object's ETag, from the listing (not one request per object)
        pages = client.get_paginator("list_objects_v2").paginate(Bucket="gkin")
        return {o["Key"]: o["ETag"] for page in pages for o in page.get("Contents", [])}

    keys = list(etags())
    before = {k: e for k, e in etags().items() if "/analysis/" not in k}
    # resume: nothing is recomputed, no stored run object changes
    r = _gkin(env, "sweep", str(wf), "--store", url, "--workers", "2", "--quiet")
    assert r.returncode == 0 and "skipped" in r.stdout, r.stdout + r.stderr
    assert "ensembles: 1, 0 entries computed" in r.stdout, r.stdout[-2000:]
    now = etags()
    assert {k: now.get(k) for k in before} == before
    r = _gkin(env, "analyze", url, "--only", "gkin.analysis.state", "--only", "gkin.analysis.statistics")
    computed = re.findall(r"│ (\w{12}) +│ (\d+) +│ (\d+) +│ (\d+) +│", r.stdout)
    assert r.returncode == 0 and len(computed) == 2, r.stdout + r.stderr
    assert all(c == "0" and int(sk) > 0 for _, c, sk, _ in computed)  # analysed by the sweep: all skipped
    r = _gkin(env, "verify", url)
    assert r.returncode == 0, r.stdout + r.stderr
    out_dir = tmp_path / "report"
    r = _gkin(env, "report", url, "--out", str(out_dir), "--quiet")
    assert r.returncode == 0 and (out_dir / "index.html").is_file(), r.stdout + r.stderr
    # nothing secret in the store
    for k in keys:
        if k.endswith("zarr.json"):
            body = client.get_object(Bucket="gkin", Key=k)["Body"].read()
            assert SECRET.encode() not in body and b"gkin-test-key" not in body, k


def test_an_object_store_that_cannot_be_reached_is_one_line(tmp_path):
    """No credentials, or no server at the endpoint: one line naming the store, exit 2, no
    traceback (it was botocore's), for a reading and a writing command."""
    pytest.importorskip("s3fs")
    env = {k: v for k, v in os.environ.items() if not k.startswith("AWS_")}
    no_credentials = {
        **env,
        "AWS_SHARED_CREDENTIALS_FILE": str(tmp_path / "none"),
        "AWS_CONFIG_FILE": str(tmp_path / "none"),
        "AWS_EC2_METADATA_DISABLED": "true",
    }
    port = free_port()  # nobody listens on it
    no_server = {
        **no_credentials,
        "AWS_ACCESS_KEY_ID": "k",
        "AWS_SECRET_ACCESS_KEY": "s",
        "AWS_DEFAULT_REGION": "us-east-1",
        "AWS_ENDPOINT_URL": f"http://127.0.0.1:{port}",
        "AWS_MAX_ATTEMPTS": "1",
    }
    for e in (no_credentials, no_server):
        for args in (["show", "s3://gkin-nobucket/x"], ["verify", "s3://gkin-nobucket/x"]):
            r = _gkin(e, *args, timeout=300)
            lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
            assert r.returncode == 2 and len(lines) == 1, r.stderr[-2000:]
            assert lines[0].startswith("gkin: error: store = 's3://gkin-nobucket/x': cannot be reached ("), lines


def test_an_object_store_killed_during_analyze_is_one_line(small_store, tmp_path):
    """The server gone while ``gkin analyze`` writes entries (it was a 920-line
    EndpointConnectionError with four tracebacks): one line naming the endpoint and the store,
    exit 1, no traceback."""
    pytest.importorskip("s3fs")
    import time

    server, env, client = _moto("k", "s", AWS_MAX_ATTEMPTS="1")
    port = env["AWS_ENDPOINT_URL"].rsplit(":", 1)[1]
    path, _ = small_store
    for f in Path(path).rglob("*"):  # a complete run, no analyses: the local store's files as objects
        if f.is_file() and "analysis" not in f.relative_to(path).parts:
            client.put_object(Bucket="gkin", Key=f"killed.zarr/{f.relative_to(path).as_posix()}", Body=f.read_bytes())
    proc = subprocess.Popen(
        [sys.executable, "-m", "gkin.cli", "analyze", "s3://gkin/killed.zarr"],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        t0 = time.monotonic()
        while time.monotonic() - t0 < 240 and proc.poll() is None:  # until entries are being written
            page = client.list_objects_v2(Bucket="gkin", Prefix="killed.zarr/runs/")
            if any("/analysis/" in o["Key"] for o in page.get("Contents", [])):
                break
            time.sleep(0.2)
        assert proc.poll() is None, "analyze ended before the server was stopped"
        server.stop()
        out, err = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert proc.returncode == 1, err[-3000:]
    assert "Traceback" not in err and len(lines) == 1, err[-3000:]
    assert lines[0].startswith("gkin: error: ") and f"127.0.0.1:{port}" in lines[0], lines
    assert "s3://gkin/killed.zarr" in lines[0] and "incomplete" in lines[0], lines
