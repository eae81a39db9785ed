"""gkin export: the files OVITO and ParaView read, read back with the libraries that wrote them
(ase, meshio; the LAMMPS dump through ase's reader, its dump local with numpy), values checked
against the store."""

import subprocess
import sys

import numpy as np
import pytest
from helpers import gkin_without

import gkin
from gkin import testing

PLUGIN = """
import numpy as np
import gkin.analysis as ga
from gkin.analysis.estimators import boundary

@ga.hookimpl
def gkin_strain_estimators():
    return [ga.StrainEstimator("tagged", frame=boundary, diagonal_only=True,
                               per_grain=lambda inc: np.arange(inc.n, dtype=float) + inc.a)]
"""


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    base = tmp_path_factory.mktemp("export")
    (base / "tagged_plugin.py").write_text(PLUGIN)
    path, rid = testing.synthetic_store(base / "s.zarr", n_grains=80, n_frames=3)
    env = {
        "PYTHONPATH": str(base),
        "PATH": str(__import__("pathlib").Path(sys.executable).parent),
        "GKIN_ENTRY_POINTS": "0",
    }
    r = subprocess.run(
        [sys.executable, "-m", "gkin.cli", "analyze", path, "--plugin", "tagged_plugin"],
        capture_output=True,
        text=True,
        env=env,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    for fmt in ("extxyz", "lammps-dump", "vtk"):
        r = subprocess.run(
            [sys.executable, "-m", "gkin.cli", "export", path, "--out", str(base / fmt), "--format", fmt],
            capture_output=True,
            text=True,
            env=env,
        )
        assert r.returncode == 0, r.stdout + r.stderr
    return base, gkin.open(path).run(rid)


def _expected_tag(run, k):
    return np.arange(run.n_grains, dtype=float) + k if k < run.n_frames - 1 else np.full(run.n_grains, np.nan)


def test_extxyz_reads_back_with_ase(exported):
    from ase.io import read

    base, run = exported
    images = read(base / "extxyz" / run.id / "grains.extxyz", index=":")
    contacts = read(base / "extxyz" / run.id / "contacts.extxyz", index=":")
    assert len(images) == len(contacts) == run.n_frames
    for k, (a, ca) in enumerate(zip(images, contacts)):
        fr, c = run.frame(k), run.contacts(k)
        assert a.info["length_unit"] == "mm"  # ase writes %16.8f: lengths in mm keep 1e-11 m
        np.testing.assert_allclose(a.positions[:, :2], 1e3 * fr["position"], rtol=0, atol=1e-8)
        np.testing.assert_allclose(a.arrays["radius"], 1e3 * run.grains()["radius"], rtol=0, atol=1e-8)
        np.testing.assert_allclose(a.arrays["rotation"], fr["rotation"], rtol=0, atol=1e-8)
        np.testing.assert_allclose(a.get_velocities()[:, :2], 1e3 * fr["velocity"], rtol=0, atol=1e-8)
        np.testing.assert_array_equal(a.arrays["tagged"], _expected_tag(run, k))
        assert a.info["frame"] == k and abs(a.info["axial_strain"] - fr["axial_strain"]) < 1e-15
        np.testing.assert_array_equal(ca.arrays["pair"], c["pair"])
        np.testing.assert_allclose(ca.arrays["fn"], c["fn"], rtol=0, atol=1e-8)


def test_lammps_dump_reads_back_with_ase_and_its_contacts_with_numpy(exported):
    from ase.io import read

    base, run = exported
    images = read(base / "lammps-dump" / run.id / "grains.dump", index=":", format="lammps-dump-text")
    assert len(images) == run.n_frames
    text = (base / "lammps-dump" / run.id / "contacts.dump.local").read_text().split("ITEM: TIMESTEP\n")[1:]
    for k, (a, block) in enumerate(zip(images, text)):
        fr, c = run.frame(k), run.contacts(k)
        np.testing.assert_allclose(a.positions[:, :2], fr["position"], rtol=1e-12)
        rows = np.loadtxt(
            block.split("ITEM: ENTRIES index batom1 batom2 fn ft sliding px py\n")[1].splitlines(), ndmin=2
        )
        np.testing.assert_array_equal(rows[:, 1:3].astype(int) - 1, c["pair"])  # LAMMPS ids from 1
        np.testing.assert_allclose(rows[:, 3], c["fn"])


def test_vtk_reads_back_with_meshio(exported):
    import meshio

    base, run = exported
    for k in range(run.n_frames):
        fr, c = run.frame(k), run.contacts(k)
        g = meshio.read(base / "vtk" / run.id / f"grains_{k:05d}.vtu")
        np.testing.assert_allclose(g.points[:, :2], fr["position"], rtol=1e-12)
        np.testing.assert_allclose(g.point_data["radius"], run.grains()["radius"])
        np.testing.assert_array_equal(g.point_data["tagged"], _expected_tag(run, k))
        m = meshio.read(base / "vtk" / run.id / f"contacts_{k:05d}.vtu")
        np.testing.assert_array_equal(m.cells_dict["line"], c["pair"])
        np.testing.assert_allclose(m.cell_data["fn"][0], c["fn"])


def test_polygons_are_polygon_cells_of_their_lab_frame_vertices(tmp_path):
    import meshio

    from gkin.outputs.export import export_run
    from gkin.outputs.figures import polygons

    path, rid = testing.synthetic_store(tmp_path / "p.zarr", n_grains=40, n_frames=2, shape="polygon")
    run = gkin.open(path).run(rid)
    export_run(run, tmp_path / "vtk", "vtk", [1])
    g = meshio.read(tmp_path / "vtk" / "grains_00001.vtu")
    fr = run.frame(1)
    want = np.concatenate(polygons(run.grains(), fr["position"], fr["rotation"]))
    np.testing.assert_allclose(g.points[:, :2], want, rtol=1e-12)
    assert sum(len(b.data) for b in g.cells if b.type == "polygon") == run.n_grains


@pytest.mark.parametrize(
    "args, message",
    [
        (["--format", "obj"], "format = 'obj': must be one of extxyz, lammps-dump, vtk"),
        (["--format", "vtk", "--frames", "7:"], "frames = '7:': selects no frame of 3"),
        (["--format", "vtk", "--frames", "a:b"], "frames = 'a:b': must be an index or a slice"),
        (["--format", "vtk", "--run", "nope"], "run = 'nope'"),
    ],
    ids=["format", "empty-slice", "not-a-slice", "run"],
)
def test_bad_export_requests_are_one_line_errors(tmp_path, args, message):
    path, _ = testing.synthetic_store(tmp_path / "s.zarr", n_grains=40, n_frames=3)
    r = subprocess.run(
        [sys.executable, "-m", "gkin.cli", "export", path, "--out", str(tmp_path / "out"), *args],
        capture_output=True,
        text=True,
    )
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2 and len(lines) == 1 and message in lines[0], r.stderr
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("command", ["export", "report"])
def test_an_output_directory_that_cannot_be_made_is_one_line(tmp_path, command):
    """--out under a file (as under a read-only mount): one line naming it, exit 1 (the
    surroundings, not the input), no traceback."""
    path, _ = testing.synthetic_store(tmp_path / "s.zarr", n_grains=40, n_frames=3)
    (tmp_path / "afile").write_text("x")
    out = tmp_path / "afile" / "out"
    extra = ["--format", "vtk"] if command == "export" else ["--quiet"]
    r = subprocess.run(
        [sys.executable, "-m", "gkin.cli", command, path, "--out", str(out), *extra], capture_output=True, text=True
    )
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 1 and len(lines) == 1 and lines[0].startswith(f"gkin: error: out = {str(out)!r}: "), r.stderr
    assert (tmp_path / "afile").read_text() == "x"


def test_local_strain_per_grain_is_the_affine_field(tmp_path):
    """On the synthetic store's affine field every grain in a local array gets the imposed strain."""
    from ase.io import read

    from gkin.outputs.export import export_run

    A = np.array([[4e-4, 1e-4], [3e-4, -9e-4]])
    path, rid = testing.synthetic_store(tmp_path / "a.zarr", n_grains=80, n_frames=2, A=A)
    run = gkin.open(path).run(rid)
    export_run(run, tmp_path / "x", "extxyz", [0, 1])
    a0, a1 = read(tmp_path / "x" / "grains.extxyz", index=":")
    ok = np.isfinite(a0.arrays["strain_xx"])
    assert ok.mean() > 0.9
    np.testing.assert_allclose(a0.arrays["strain_xx"][ok], A[0, 0], rtol=0, atol=1e-8)
    np.testing.assert_allclose(a0.arrays["strain_yy"][ok], A[1, 1], rtol=0, atol=1e-8)
    np.testing.assert_allclose(a0.arrays["strain_xy"][ok], 0.5 * (A[0, 1] + A[1, 0]), rtol=0, atol=1e-8)
    assert np.all(np.isnan(a1.arrays["strain_xx"]))  # the last frame starts no increment


OVITO_READ = """
import json, sys
from ovito.io import import_file
out = {}
for name, path in (("dump", sys.argv[1]), ("extxyz", sys.argv[2])):
    p = import_file(path)
    d = p.compute(p.num_frames - 1)
    out[name] = {"frames": p.num_frames, "position": d.particles.positions[:, :2].tolist(),
                 "radius": list(map(float, d.particles["Radius"])), "rotation": list(map(float, d.particles["rotation"]))}
print(json.dumps(out))
"""


def _ovito_python():
    """This interpreter if it has OVITO's module, else GKIN_OVITO_PYTHON (a Python with ovito)."""
    import importlib.util
    import os

    if importlib.util.find_spec("ovito") is not None:
        return sys.executable
    return os.environ.get("GKIN_OVITO_PYTHON")


@pytest.mark.skipif(
    _ovito_python() is None,
    reason="OVITO's Python module is not installed (pip install ovito; "
    "or point GKIN_OVITO_PYTHON at a Python that has it)",
)
def test_ovito_reads_the_dump_and_the_extxyz(exported):
    import json

    base, run = exported
    r = subprocess.run(
        [
            _ovito_python(),
            "-c",
            OVITO_READ,
            str(base / "lammps-dump" / run.id / "grains.dump"),
            str(base / "extxyz" / run.id / "grains.extxyz"),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    got = json.loads(r.stdout.strip().splitlines()[-1])
    fr = run.frame(-1)
    assert got["dump"]["frames"] == got["extxyz"]["frames"] == run.n_frames
    np.testing.assert_allclose(got["dump"]["position"], fr["position"], rtol=1e-12)
    np.testing.assert_allclose(got["dump"]["radius"], run.grains()["radius"], rtol=1e-6)  # OVITO keeps radii in float32
    np.testing.assert_allclose(got["extxyz"]["position"], 1e3 * fr["position"], rtol=0, atol=1e-8)  # mm
    np.testing.assert_allclose(got["extxyz"]["rotation"], fr["rotation"], rtol=0, atol=1e-8)


def test_exporting_a_run_that_is_not_complete_says_so(tmp_path):
    """--run of a run that is not complete (killed, failed): its frames are exported, with a
    warning line that it is not complete (it was silent)."""
    import zarr

    path, rid = testing.synthetic_store(tmp_path / "s.zarr", n_grains=40, n_frames=3)
    zarr.open_group(path, mode="a")[f"runs/{rid}"].attrs["status"] = "running"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "gkin.cli",
            "export",
            path,
            "--out",
            str(tmp_path / "out"),
            "--format",
            "extxyz",
            "--run",
            rid,
        ],
        capture_output=True,
        text=True,
    )
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 0 and lines == [
        f"gkin: warning: run = {rid!r} is running, not complete: the 3 frames it has so far are exported"
    ], r.stderr
    assert any((tmp_path / "out" / rid).iterdir())


@pytest.mark.parametrize("fmt, package", [("extxyz", "ase"), ("vtk", "meshio")])
def test_a_missing_writer_names_its_extra_and_writes_nothing(tmp_path, fmt, package):
    """ase and meshio are the ``export`` extra: without them ``gkin export`` says so in one line,
    exits 1 and leaves no file (lammps-dump needs neither)."""
    path, _ = testing.synthetic_store(tmp_path / "s.zarr", n_grains=30, n_frames=2)
    out = tmp_path / "files"
    r = subprocess.run(
        [*gkin_without(package), "export", path, "--out", str(out), "--format", fmt],
        capture_output=True,
        text=True,
        timeout=300,
    )
    lines = [x for x in r.stderr.splitlines() if x.strip() and not x.startswith("[Taichi]")]
    assert r.returncode == 1, r.stderr
    assert lines == [
        f"gkin: error: export to {'extended XYZ' if fmt == 'extxyz' else 'VTK'} needs {package}, "
        f"which is not installed: pip install 'gkin[export]'"
    ], r.stderr
    assert not out.exists()
    r = subprocess.run(
        [*gkin_without("ase", "meshio"), "export", path, "--out", str(out), "--format", "lammps-dump"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    assert any(out.rglob("*.dump"))
