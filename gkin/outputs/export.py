"""`gkin export`: stored runs into the formats OVITO and ParaView read.

Per frame, every grain: position (z = 0), radius (of the disk, or of the polygon's
circumscribed circle), rotation (rad, cumulative), velocity, spin, the non-affine displacement
(displacement since frame 0 minus the walls' affine field, as :func:`gkin.outputs.figures.snapshot`), the
local strain of the increment to the next frame (strain_xx, strain_yy, strain_xy: the
area-weighted mean of the symmetric gradients of the grain's local arrays — Delaunay triangles,
slivers out, :func:`gkin.analysis.estimators.triangle_gradients` — recomputed from the frames;
extension positive) and the per-grain fields of the stored estimator entries (e.g. D²min), on the
first frame of their increment (NaN on the frames no increment starts from, and for grains in no
local array). Every contact: its two grains, point,
f_n, f_t and whether it is at the Coulomb limit (sliding).

Formats (written with the field's libraries, read back by them in the tests):

- ``extxyz`` (ase): ``grains.extxyz`` (one image per frame, per-grain properties as columns,
  the box as the cell, frame/time/ε_a in the comment) and ``contacts.extxyz`` (one image per
  frame whose "atoms" are the contact points, with pair, fn, ft, sliding). Lengths in
  **millimetres** (``length_unit = mm`` in each comment; velocities mm/s): ase writes fixed
  ``%16.8f``, which would keep only 1e-8 m of a position in metres (5e-6 of a diameter).
- ``lammps-dump``: ``grains.dump`` (``ITEM: ATOMS id type x y z radius vx vy vz omegaz …``, as
  LAMMPS' ``dump custom``; ase's ``lammps-dump-text`` reader and OVITO read it) and
  ``contacts.dump.local`` (``dump local``: OVITO's bond reader takes the two ids as a bond).
  A text format, written line by line: no library writes it.
- ``vtk`` (meshio): ``grains_<frame>.vtu`` (disks as vertex cells, polygons as polygon cells
  with their lab-frame vertices, per-grain point/cell data) and ``contacts_<frame>.vtu`` (a line
  cell per contact between the grain centres, with fn, ft, sliding); ParaView opens each
  numbered series as a time series.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gkin.core.extras import need
from gkin.errors import InputError

FORMATS = ("extxyz", "lammps-dump", "vtk")


class ExportError(InputError):
    """A bad export request (one line naming the option, the value and what is allowed)."""


def frame_selection(spec: str | None, n_frames: int) -> list[int]:
    """Frames of ``spec`` (Python slice syntax ``start:stop:step``, or one index); all by default."""
    if spec is None or spec.strip() == "":
        return list(range(n_frames))
    try:
        parts = [int(p) if p.strip() else None for p in spec.split(":")]
    except ValueError:
        raise ExportError(f"frames = {spec!r}: must be an index or a slice start:stop:step of integers") from None
    if len(parts) == 1:
        k = parts[0]
        if k is None or not -n_frames <= k < n_frames:
            raise ExportError(f"frames = {spec!r}: must be in [0, {n_frames - 1}] ({n_frames} frames)")
        return [k % n_frames]
    if len(parts) > 3 or (len(parts) == 3 and parts[2] == 0):
        raise ExportError(f"frames = {spec!r}: must be start:stop or start:stop:step with step ≠ 0")
    sel = list(range(n_frames))[slice(*parts)]
    if not sel:
        raise ExportError(f"frames = {spec!r}: selects no frame of {n_frames}")
    return sel


def grain_fields(run) -> dict[str, np.ndarray]:
    """{name: (n_frames, N)} of the stored per-grain estimator fields, on each increment's first
    frame (NaN elsewhere)."""
    out = {}
    for e in run.entries():
        if e["status"] != "complete" or not e["path"].startswith("estimator/") or "per_grain" not in e["arrays"]:
            continue
        d = run.analysis(e["path"])
        field = np.full((run.n_frames, run.n_grains), np.nan)
        for k, (a, _) in enumerate(np.asarray(d["frames"])):
            field[int(a)] = d["per_grain"][k]
        name = e["path"].split("/", 1)[1]
        out["".join(c if c.isalnum() else "_" for c in name).strip("_")] = field
    return out


def local_strain(positions, displacement, radii) -> np.ndarray:
    """(N, 3) strain_xx, strain_yy, strain_xy per grain: the area-weighted mean over the local
    arrays it is a vertex of (NaN for a grain in none)."""
    from gkin.analysis.estimators import triangle_gradients

    n = len(positions)
    try:
        simp, area, grad = triangle_gradients(positions, displacement, radii)
    except ValueError:  # no local array
        return np.full((n, 3), np.nan)
    eps = 0.5 * (grad + grad.transpose(0, 2, 1))
    comp = np.column_stack([eps[:, 0, 0], eps[:, 1, 1], eps[:, 0, 1]])
    w = np.zeros(n)
    acc = np.zeros((n, 3))
    for v in range(3):
        np.add.at(w, simp[:, v], area)
        np.add.at(acc, simp[:, v], area[:, None] * comp)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(w[:, None] > 0, acc / w[:, None], np.nan)


def _frame_data(run, k, f0, fields):
    fr = run.frame(k)
    c = run.contacts(k)
    from gkin.outputs.figures import nonaffine_displacement

    na = nonaffine_displacement(f0, fr)
    if k + 1 < run.n_frames:
        eps = local_strain(fr["position"], run.frame(k + 1)["position"] - fr["position"], run.grains()["radius"])
    else:
        eps = np.full((len(fr["position"]), 3), np.nan)
    per_grain = {
        "rotation": fr["rotation"],
        "spin": fr["spin"],
        "nonaffine_x": na[:, 0],
        "nonaffine_y": na[:, 1],
        "strain_xx": eps[:, 0],
        "strain_yy": eps[:, 1],
        "strain_xy": eps[:, 2],
        **{name: f[k] for name, f in fields.items()},
    }
    return fr, c, per_grain


def _z(a2) -> np.ndarray:
    return np.column_stack([a2, np.zeros(len(a2))])


# the package each format is written with, and the extra that installs it (gkin.core.extras)
WRITERS = {"extxyz": ("ase", "export to extended XYZ"), "vtk": ("meshio", "export to VTK")}


def require(fmt: str) -> None:
    """The package ``fmt`` is written with is installed, or one line naming the extra
    (:class:`gkin.core.extras.MissingExtra`): checked before anything is written."""
    if fmt in WRITERS:
        need(WRITERS[fmt][0], "export", WRITERS[fmt][1])


def export_run(run, out: Path, fmt: str, frames: list[int]) -> list[Path]:
    """Write the selected frames of ``run`` in ``fmt`` under ``out``; returns the files."""
    require(fmt)
    out.mkdir(parents=True, exist_ok=True)
    grains = run.grains()
    r = grains["radius"]
    fields = grain_fields(run)
    f0 = run.frame(0)
    if fmt == "extxyz":
        return _extxyz(run, out, frames, r, f0, fields)
    if fmt == "lammps-dump":
        return _dump(run, out, frames, r, f0, fields)
    return _vtk(run, out, frames, grains, f0, fields)


def _extxyz(run, out, frames, r, f0, fields):
    from ase import Atoms
    from ase.io import write

    images, contact_images = [], []
    for k in frames:
        fr, c, pg = _frame_data(run, k, f0, fields)
        w = fr["walls"]
        mm = 1e3
        atoms = Atoms(
            numbers=np.ones(len(r), int),
            positions=mm * _z(fr["position"]),
            cell=[mm * (w[1] - w[0]), mm * (w[3] - w[2]), mm * 2 * float(r.max())],
            pbc=False,
        )
        atoms.set_velocities(mm * _z(fr["velocity"]))
        atoms.new_array("radius", mm * np.asarray(r, float))
        for name, v in pg.items():
            atoms.new_array(name, (mm if name.startswith("nonaffine") else 1.0) * np.asarray(v, float))
        atoms.info.update(
            frame=int(k),
            time=float(fr["time"]),
            axial_strain=float(fr["axial_strain"]),
            run_id=run.id,
            length_unit="mm",
            Origin=f"{mm * w[0]} {mm * w[2]} 0",
        )
        images.append(atoms)
        m = len(c["pair"])
        ca = Atoms(numbers=np.ones(m, int), positions=mm * _z(c["point"]) if m else np.zeros((0, 3)), pbc=False)
        ca.new_array("pair", np.asarray(c["pair"], int).reshape(-1, 2))
        for name in ("fn", "ft"):
            ca.new_array(name, np.asarray(c[name], float))
        ca.new_array("sliding", np.asarray(c["sliding"], int))
        ca.info.update(frame=int(k), run_id=run.id, length_unit="mm")
        contact_images.append(ca)
    files = [out / "grains.extxyz", out / "contacts.extxyz"]
    write(files[0], images, format="extxyz")
    write(files[1], contact_images, format="extxyz")
    return files


def _dump(run, out, frames, r, f0, fields):
    gpath, cpath = out / "grains.dump", out / "contacts.dump.local"
    with open(gpath, "w") as g, open(cpath, "w") as cf:
        for k in frames:
            fr, c, pg = _frame_data(run, k, f0, fields)
            w = fr["walls"]
            x, v = fr["position"], fr["velocity"]
            names = list(pg)
            g.write(
                f"ITEM: TIMESTEP\n{int(fr['step'])}\nITEM: NUMBER OF ATOMS\n{len(r)}\n"
                f"ITEM: BOX BOUNDS ff ff pp\n{w[0]:.17g} {w[1]:.17g}\n{w[2]:.17g} {w[3]:.17g}\n"
                f"{-r.max():.17g} {r.max():.17g}\n"
                f"ITEM: ATOMS id type x y z radius vx vy vz omegaz {' '.join(names)}\n"
            )
            cols = np.column_stack(
                [
                    np.arange(1, len(r) + 1),
                    np.ones(len(r)),
                    x,
                    np.zeros(len(r)),
                    r,
                    v,
                    np.zeros(len(r)),
                    fr["spin"],
                    *[pg[n] for n in names],
                ]
            )
            np.savetxt(g, cols, fmt=["%d", "%d"] + ["%.17g"] * (cols.shape[1] - 2))
            m = len(c["pair"])
            cf.write(
                f"ITEM: TIMESTEP\n{int(fr['step'])}\nITEM: NUMBER OF ENTRIES\n{m}\n"
                f"ITEM: BOX BOUNDS ff ff pp\n{w[0]:.17g} {w[1]:.17g}\n{w[2]:.17g} {w[3]:.17g}\n"
                f"{-r.max():.17g} {r.max():.17g}\n"
                "ITEM: ENTRIES index batom1 batom2 fn ft sliding px py\n"
            )
            if m:
                p = np.asarray(c["pair"], int) + 1  # LAMMPS ids start at 1
                ccols = np.column_stack(
                    [np.arange(1, m + 1), p, c["fn"], c["ft"], np.asarray(c["sliding"], int), c["point"]]
                )
                np.savetxt(cf, ccols, fmt=["%d", "%d", "%d", "%.17g", "%.17g", "%d", "%.17g", "%.17g"])
    return [gpath, cpath]


def _vtk(run, out, frames, grains, f0, fields):
    import meshio

    from gkin.outputs.figures import polygons

    r = grains["radius"]
    poly = "vertices" in grains and np.any(np.asarray(grains.get("shape", 0)) != 0)
    files = []
    for k in frames:
        fr, c, pg = _frame_data(run, k, f0, fields)
        x = fr["position"]
        data = {
            "radius": np.asarray(r, float),
            "velocity": _z(fr["velocity"]),
            **{n: np.asarray(v, float) for n, v in pg.items()},
        }
        if poly:  # every grain as a polygon of its lab-frame vertices (disks: a 32-gon), cells grouped by count
            shapes = polygons(grains, x, fr["rotation"])
            pts, blocks, order = [], {}, []
            for i, s in enumerate(shapes):
                start = sum(len(p) for p in pts)
                pts.append(s)
                blocks.setdefault(len(s), []).append(list(range(start, start + len(s))))
                order.append((len(s), i))
            points = _z(np.concatenate(pts))
            cells = [("polygon", np.array(v)) for v in blocks.values()]
            ids = [[i for n, i in order if n == nv] for nv in blocks]
            cell_data = {name: [np.asarray(val)[idx] for idx in ids] for name, val in data.items()}
            mesh = meshio.Mesh(points, cells, cell_data=cell_data)
        else:
            mesh = meshio.Mesh(_z(x), [("vertex", np.arange(len(r))[:, None])], point_data=data)
        gpath = out / f"grains_{k:05d}.vtu"
        meshio.write(gpath, mesh)
        pair = np.asarray(c["pair"], int).reshape(-1, 2)
        cmesh = meshio.Mesh(
            _z(x),
            [("line", pair)],
            cell_data={
                "fn": [np.asarray(c["fn"], float)],
                "ft": [np.asarray(c["ft"], float)],
                "sliding": [np.asarray(c["sliding"], np.int8)],
            },
        )
        cpath = out / f"contacts_{k:05d}.vtu"
        meshio.write(cpath, cmesh)
        files += [gpath, cpath]
    return files
