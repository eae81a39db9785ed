"""Runs in a store: the writer of one run, the reader of runs, and the store that holds them
(layout and conventions: :mod:`gkin.store`)."""

from __future__ import annotations

import json
import math
import os
import platform
from collections.abc import Iterator
from pathlib import Path
from typing import Any, Literal, cast

import numpy as np
import zarr

from gkin.core.extras import need
from gkin.core.frame import Frame
from gkin.store.arrays import COMPRESSORS, StoreError, array_at, group_at, new_array  # noqa: F401  (COMPRESSORS: re-exported)
from gkin.store.entries import list_entries, read_entry
from gkin.store.integrity import _own_keys, manifest
from gkin.version import __version__, commit

SCHEMA = 2  # 2: contacts/slipping; sliding is the Coulomb limit in both engines
COMPLETE, RUNNING, FAILED = "complete", "running", "failed"

_FRAME_SCALARS = {
    "time": ("f8", ()),
    "step": ("i8", ()),
    "axial_strain": ("f8", ()),
}
_FRAME_TENSORS = ("strain", "stress", "stress_love")
_FRAME_WALLS = ("walls", "wall_velocity", "wall_force")
_SOLVER = {
    "unbalanced_ratio": "f8",
    "kinetic_energy": "f8",
    "n_contacts": "i8",
    "n_sliding": "i8",
    "rebuilds": "i8",
    # contact dynamics: NLGS sweeps and residual of the frame's last step, mean sweeps and
    # steps that hit max_iterations since the previous frame (NaN / -1 for the DEM)
    "iterations": "i8",
    "residual": "f8",
    "mean_iterations": "f8",
    "unconverged_steps": "i8",
}
_CONTACT_FIELDS = {
    "pair": ("i4", (2,), ("contact", "end")),
    "point": ("f8", (2,), ("contact", "component")),
    "normal": ("f8", (2,), ("contact", "component")),
    "fn": ("f8", (), ("contact",)),
    "ft": ("f8", (), ("contact",)),
    "sliding": ("bool", (), ("contact",)),
    "slipping": ("bool", (), ("contact",)),
    "bonded": ("bool", (), ("contact",)),
}
_WALL_CONTACT_FIELDS = {
    "grain": ("i4", (), ("contact",)),
    "wall": ("i1", (), ("contact",)),
    "point": ("f8", (2,), ("contact", "component")),
    "normal": ("f8", (2,), ("contact", "component")),
    "fn": ("f8", (), ("contact",)),
    "ft": ("f8", (), ("contact",)),
}
_CONTACT_CHUNK = 1 << 16


def _jsonable(obj):
    return json.loads(json.dumps(obj, default=lambda o: o.item() if hasattr(o, "item") else str(o)))


def versions() -> dict:
    """The versions a run was made with (the engines' Taichi by its distribution: the store never
    imports an engine)."""
    from importlib.metadata import version

    return {
        "gkin": __version__,
        "gkin_commit": commit(),
        "taichi": version("taichi"),
        "numpy": np.__version__,
        "zarr": zarr.__version__,
        "python": platform.python_version(),
    }


# --------------------------------------------------------------------------- writing
def _append(jobs) -> None:
    """Resize each array and write its new rows, every array concurrently in one pass of zarr's
    event loop (one array after the other cost ~0.5 s a frame of 2500 grains in round trips:
    38 arrays, each a resize, a metadata write and a chunk write; benchmarks/profile.py)."""
    import asyncio

    from zarr.core.sync import sync

    async def one(a, shape, rows, values):
        aa = a.async_array
        await aa.resize(shape)
        if rows is not None:
            await aa.setitem(rows, values)

    async def every():
        await asyncio.gather(*(one(*j) for j in jobs))

    sync(every())


class RunWriter:
    """Writes one run; the only writer of its group (one run, one task, one writer)."""

    def __init__(self, group: zarr.Group):
        self.g = group
        self.n_frames = 0
        self._n_contacts = 0
        self._n_wall_contacts = 0
        self._arrays: dict[str, zarr.Array] = {}

    def _array(self, path: str) -> zarr.Array:
        """The run's array ``path``, opened once (a lookup costs a metadata read)."""
        a = self._arrays.get(path)
        if a is None:
            a = self._arrays[path] = array_at(self.g, path)
        return a

    def begin(self, grains: dict, reference: dict) -> None:
        g = self.g
        gg = g.require_group("grains")
        for name, arr in grains.items():
            arr = np.asarray(arr)
            dims = ("grain", "vertex", "component")[: arr.ndim]  # vertices: (N, V_max, 2)
            new_array(gg, name, arr.shape, None, arr.dtype, dims)[...] = arr
        self.n = len(grains["radius"])
        n = self.n
        fr = g.require_group("frames")
        for name, (dt, _) in _FRAME_SCALARS.items():
            new_array(fr, name, (0,), (1024,), dt, ("frame",))
        for name in _FRAME_TENSORS:
            new_array(fr, name, (0, 2, 2), (1024, 2, 2), "f8", ("frame", "row", "col"))
        for name in _FRAME_WALLS:
            new_array(fr, name, (0, 4), (1024, 4), "f8", ("frame", "wall"))
        for name in ("position", "velocity"):
            new_array(fr, name, (0, n, 2), (1, n, 2), "f8", ("frame", "grain", "component"))
        for name in ("rotation", "spin"):
            new_array(fr, name, (0, n), (1, n), "f8", ("frame", "grain"))
        sv = g.require_group("solver")
        for name, dt in _SOLVER.items():
            new_array(sv, name, (0,), (1024,), dt, ("frame",))
        for gname, fields in (("contacts", _CONTACT_FIELDS), ("wall_contacts", _WALL_CONTACT_FIELDS)):
            cg = g.require_group(gname)
            for name, (dt, tail, dims) in fields.items():
                new_array(cg, name, (0, *tail), (_CONTACT_CHUNK, *tail), dt, dims)
            new_array(cg, "offsets", (1,), (1024,), "i8", ("frame_edge",))[0] = 0
        g.attrs["reference"] = _jsonable(reference)

    def write_frame(self, frame: Frame) -> None:
        """Append one frame (:class:`gkin.core.frame.Frame`, shapes checked when it was made)."""
        if not isinstance(frame, Frame):
            raise StoreError(
                f"write_frame: got {type(frame).__name__}, must be a gkin.core.frame.Frame "
                "(Frame.from_dict builds one from the nested dict form)"
            )
        if frame.n_grains != self.n:
            raise StoreError(f"write_frame: {frame.n_grains} grains, the run has {self.n}")
        k = self.n_frames
        jobs: list[tuple] = []  # (array, new shape, rows written, values): every array of the frame at once
        for name in (*_FRAME_SCALARS, *_FRAME_TENSORS, *_FRAME_WALLS, "position", "velocity", "rotation", "spin"):
            a = self._array(f"frames/{name}")
            jobs.append((a, (k + 1, *a.shape[1:]), k, np.asarray(getattr(frame, name))))
        solver = frame.solver
        for name in _SOLVER:
            jobs.append(
                (self._array(f"solver/{name}"), (k + 1,), k, solver.get(name, np.nan if _SOLVER[name] == "f8" else -1))
            )
        for gname, fields, counter in (
            ("contacts", _CONTACT_FIELDS, "_n_contacts"),
            ("wall_contacts", _WALL_CONTACT_FIELDS, "_n_wall_contacts"),
        ):
            data = getattr(frame, gname)
            m0 = getattr(self, counter)
            m = len(data)
            for name in fields:
                a = self._array(f"{gname}/{name}")
                jobs.append((a, (m0 + m, *a.shape[1:]), slice(m0, m0 + m) if m else None, getattr(data, name)))
            setattr(self, counter, m0 + m)
        _append(jobs)
        # commit markers last, one after the other: a frame exists once its contacts' offsets entry does
        for gname, counter in (("wall_contacts", "_n_wall_contacts"), ("contacts", "_n_contacts")):
            _append([(self._array(f"{gname}/offsets"), (k + 2,), k + 1, getattr(self, counter))])
        self.n_frames = k + 1

    def set(self, **attrs) -> None:
        self.g.attrs.update(_jsonable(attrs))

    def complete(self, **attrs) -> None:
        """Mark the run complete: only after the last frame is written, with the manifest of
        what it holds (:mod:`gkin.store.integrity`)."""
        self.g.attrs.update(
            _jsonable({**attrs, "n_frames": self.n_frames, "manifest": manifest(self.g), "status": COMPLETE})
        )

    def fail(self, error: str) -> None:
        self.g.attrs.update({"status": FAILED, "error": error, "n_frames": self.n_frames})


# --------------------------------------------------------------------------- reading
class Run:
    """A stored run, read as numpy arrays."""

    # A complete run's frames never change: each of its arrays up to this size is read whole once
    # and kept (one zarr read instead of one per frame: the analyses read every frame of every
    # increment). Bigger arrays, a running run's, and a damaged run's are read slice by slice.
    WHOLE_BYTES = 64 << 20

    def __init__(self, group: zarr.Group, run_id: str):
        self.g = group
        self.id = run_id
        self._missing: set[str] | None = None
        self._whole_arrays: dict[str, np.ndarray | None] = {}
        self._names: dict[str, list] = {}

    def __repr__(self) -> str:
        return f"Run({self.id!r}, status={self.status!r}, frames={self.n_frames})"

    def _missing_keys(self) -> set[str]:
        """Keys of the manifest of a complete run that the store no longer has (one listing,
        once per Run): zarr would read them as zeros."""
        if self._missing is None:
            man = self.g.attrs.get("manifest") if self.complete else None
            if isinstance(man, dict):
                self._missing = set(man) - set(_own_keys(self.g)[1])
            else:
                self._missing = set()
        return self._missing

    def _require(self, keys) -> None:
        missing = self._missing_keys()
        if missing:
            gone = sorted(set(keys) & missing)
            if gone:
                raise StoreError(
                    f"run {self.id}: chunk {gone[0]} is missing from the store (it would read as "
                    f"zeros); gkin verify lists what else is damaged"
                )

    def _decoded(self, path: str, read):
        """``read()``, with a chunk that fails to decode (its zstd checksum, a truncated file)
        reported as a damaged store instead of a codec traceback."""
        try:
            return read()
        except RuntimeError as e:
            raise StoreError(
                f"run {self.id}: {path} cannot be decoded ({str(e).splitlines()[0]}): the store is "
                f"damaged; gkin verify lists what"
            ) from None

    def _whole(self, path: str) -> np.ndarray | None:
        """The whole array ``path`` of a complete, undamaged run, decoded once; None otherwise."""
        if path in self._whole_arrays:
            return self._whole_arrays[path]
        out = None
        if self.complete and not self._missing_keys():
            a = array_at(self.g, path)
            if int(np.prod(a.shape)) * a.dtype.itemsize <= self.WHOLE_BYTES:
                try:
                    out = self._decoded(path, lambda: a[...])
                except StoreError:  # a damaged chunk: read slice by slice, so the others still read
                    out = None
        self._whole_arrays[path] = out
        return out

    def _arrays_of(self, gname: str) -> list:
        """(name, array) of group ``gname`` (listed once per Run)."""
        if gname not in self._names:
            self._names[gname] = list(group_at(self.g, gname).arrays())
        return self._names[gname]

    def _chunk_keys(self, path: str, lo: int, hi: int) -> list[str]:
        """The chunk keys of array ``path`` holding rows lo..hi-1 (chunked along its first axis only)."""
        a = array_at(self.g, path)
        if hi <= lo:
            return []
        c0, tail = a.chunks[0], ["0"] * (a.ndim - 1)
        return ["/".join([path, "c", str(i), *tail]) for i in range(lo // c0, (hi - 1) // c0 + 1)]

    @property
    def attrs(self) -> dict:
        return dict(self.g.attrs)

    @property
    def status(self) -> str:
        return str(self.g.attrs.get("status", RUNNING))

    @property
    def complete(self) -> bool:
        return self.status == COMPLETE

    @property
    def params(self) -> dict:
        return cast(dict, self.g.attrs.get("params", {}))

    @property
    def parent(self) -> dict | None:
        return cast("dict | None", self.g.attrs.get("parent"))

    @property
    def n_frames(self) -> int:
        """Frames committed (their contacts' offsets entry exists; never more than frames/time holds)."""
        try:
            n = int(array_at(self.g, "contacts/offsets").shape[0]) - 1
        except KeyError:
            return 0
        try:
            t = int(array_at(self.g, "frames/time").shape[0])
        except KeyError:
            return 0
        if n > t:
            raise StoreError(
                f"run {self.id}: contacts/offsets declares {n} frames, frames/time holds {t} (not a run "
                "gkin wrote, or a damaged one)"
            )
        return max(n, 0)

    @property
    def n_grains(self) -> int:
        return int(array_at(self.g, "grains/radius").shape[0])

    def grains(self) -> dict[str, np.ndarray]:
        gg = group_at(self.g, "grains")
        return {name: np.asarray(a[...]) for name, a in gg.arrays()}

    def frame_index(self, k: int, name: str = "frame") -> int:
        """Frame k of this run as an index in [0, n_frames): negative counts from the end (−1 the
        last frame); the one rule of every reader (frames, contacts, increments)."""
        n = self.n_frames
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)):
            raise StoreError(f"{name} = {k!r} of run {self.id}: must be an integer frame index")
        if not -n <= k < n:
            raise StoreError(f"{name} = {k} of run {self.id}: must be in [0, {n - 1}] or [-{n}, -1] ({n} frames)")
        return int(k) % n

    def series(self, name: str) -> np.ndarray:
        """A per-frame quantity over all committed frames: 'time', 'strain', 'solver/…', …"""
        path = name if "/" in name else f"frames/{name}"
        if self._missing_keys():
            self._require(self._chunk_keys(path, 0, self.n_frames))
        return self._decoded(path, lambda: array_at(self.g, path)[: self.n_frames])

    def frame(self, k: int) -> dict[str, Any]:
        """Every per-frame array of frame k (positions, velocities, walls, tensors, …)."""
        k = self.frame_index(k)
        arrays = self._arrays_of("frames")
        names = [name for name, _ in arrays]
        if self._missing_keys():
            self._require([key for name in names for key in self._chunk_keys(f"frames/{name}", k, k + 1)])
        out = {}
        for name, a in arrays:
            whole = self._whole(f"frames/{name}")
            out[name] = whole[k].copy() if whole is not None else self._decoded(f"frames/{name}", lambda a=a: a[k])
        out["step"] = int(out["step"])
        return out

    def _ragged(self, gname: str, k: int) -> dict[str, np.ndarray]:
        k = self.frame_index(k)
        if self._missing_keys():
            self._require(self._chunk_keys(f"{gname}/offsets", k, k + 2))
        offsets = self._whole(f"{gname}/offsets")
        if offsets is None:
            offsets = np.asarray(array_at(self.g, f"{gname}/offsets")[k : k + 2])
            lo, hi = (int(v) for v in offsets)
        else:
            lo, hi = int(offsets[k]), int(offsets[k + 1])
        arrays = [(name, a) for name, a in self._arrays_of(gname) if name != "offsets"]
        if self._missing_keys():
            self._require([key for name, _ in arrays for key in self._chunk_keys(f"{gname}/{name}", lo, hi)])
        out = {}
        for name, a in arrays:
            whole = self._whole(f"{gname}/{name}")
            out[name] = (
                whole[lo:hi].copy() if whole is not None else self._decoded(f"{gname}/{name}", lambda a=a: a[lo:hi])
            )
        return out

    def contacts(self, k: int) -> dict[str, np.ndarray]:
        """Grain–grain contacts of frame k: pair, point, normal, fn, ft, sliding, slipping, bonded."""
        return self._ragged("contacts", k)

    def wall_contacts(self, k: int) -> dict[str, np.ndarray]:
        return self._ragged("wall_contacts", k)

    def analysis(self, path: str) -> dict:
        """A stored analysis entry, e.g. ``run/rotation`` or ``distribution/contact/centres``."""
        return read_entry(self, path)

    def entries(self) -> list[dict]:
        """Every stored analysis entry: path, status, arrays (name → shape)."""
        return list_entries(self)

    def to_xarray(self):
        """The run's frames as an xarray Dataset (dims frame, grain, component, wall, row, col),
        grain properties as coordinates; needs the optional ``xarray`` extra."""
        xr = need("xarray", "xarray", "Run.to_xarray")
        n = self.n_frames
        ds = xr.open_zarr(self.g.store, group=f"{self.g.path}/frames", consolidated=False, zarr_format=3)
        ds = ds.isel(frame=slice(0, n))
        grains = xr.open_zarr(self.g.store, group=f"{self.g.path}/grains", consolidated=False, zarr_format=3)
        ds = ds.assign_coords({f"grain_{k}": grains[k] for k in grains.data_vars})
        ds.attrs.update({"run_id": self.id, "status": self.status})
        return ds

    def state(self, k: int) -> dict[str, Any]:
        """Everything the engine needs to continue from frame k."""
        st = self.frame(k)
        st["contacts"] = self.contacts(k)
        st["wall_contacts"] = self.wall_contacts(k)
        return st


class Store:
    """A zarr store of runs: a local directory (default) or any fsspec URL."""

    def __init__(self, root: zarr.Group, path: str):
        self.root = root
        self.path = path
        self.broken: dict[str, str] = {}  # run id → why it cannot be read (filled by runs())
        self._sound: dict[str, Any] = {}  # run id → the status at which its metadata was found sound

    def __repr__(self) -> str:
        return f"Store({self.path!r}, runs={len(self.run_ids())})"

    def _runs_error(self, e: Exception) -> StoreError:
        if isinstance(e, zarr.errors.ContainsArrayError):
            return StoreError(f"store = {self.path!r}: 'runs' is an array, not a group of runs: not a gkin store")
        return StoreError(f"store = {self.path!r}: unreadable metadata runs/zarr.json ({type(e).__name__}: {e})")

    def _runs(self) -> zarr.Group:
        """The runs group, made if missing (writers)."""
        try:
            try:
                return self.root.require_group("runs")
            except zarr.errors.ContainsGroupError:  # another writer created it in between
                return group_at(self.root, "runs")
        except ValueError as e:  # an array there, or metadata that does not parse
            raise self._runs_error(e) from None

    def _list(self, prefix: str) -> list[str]:
        from zarr.core.sync import sync

        async def names():
            return [k async for k in self.root.store.list_dir(prefix)]

        return sync(names())

    def _has_run(self, run_id: str) -> bool:
        return "zarr.json" in self._list(f"runs/{run_id}/")

    def run_ids(self) -> list[str]:
        """The runs of the store, from the listing (a run with bad metadata is still listed:
        :meth:`run` then names the file)."""
        runs = self._list("runs/") if "zarr.json" in self._list("") else []
        if "zarr.json" not in runs:
            return []
        try:
            node = self.root["runs"]
        except ValueError as e:
            raise self._runs_error(e) from None
        if not isinstance(node, zarr.Group):
            raise self._runs_error(zarr.errors.ContainsArrayError("runs"))
        return sorted(n for n in runs if n != "zarr.json" and self._has_run(n))

    def runs(self) -> Iterator[Run]:
        """Every readable run; one whose metadata cannot be read is left out and named in
        ``broken`` (the others go on)."""
        for rid in self.run_ids():
            try:
                yield self.run(rid)
            except StoreError as e:
                self.broken[rid] = str(e)

    def __contains__(self, run_id: str) -> bool:
        return self._has_run(run_id)

    # ---- ensembles: the complete runs that differ by their seed only (gkin.store.ensembles)
    def ensembles(self, runs=None) -> list:
        """Every ensemble of the store's complete runs (of ``runs`` when given), each with its
        stored group when one was written."""
        from gkin.store.ensembles import group_runs

        out = group_runs(list(self.runs()) if runs is None else runs)
        if "ensembles" in self._list(""):
            for e in out:
                try:
                    e.g = self.root[f"ensembles/{e.key}"]
                except KeyError:
                    pass
        return out

    def ensemble(self, key: str):
        """The ensemble ``key`` (one of :meth:`ensembles`)."""
        for e in self.ensembles():
            if e.key == key:
                return e
        raise StoreError(
            f"ensemble = {key!r}: not in store {self.path} "
            f"(ensembles: {', '.join(e.key for e in self.ensembles()) or 'none'})"
        )

    def ensemble_group(self, key: str) -> zarr.Group:
        """The group of ensemble ``key``, made if missing (writers)."""
        return self.root.require_group(f"ensembles/{key}")

    def run(self, run_id: str) -> Run:
        if not self._has_run(run_id):
            raise StoreError(
                f"run = {run_id!r}: not in store {self.path} (runs: {', '.join(self.run_ids()) or 'none'})"
            )
        try:
            g = group_at(self._runs(), run_id)
            attrs = dict(g.attrs)
        except (ValueError, TypeError, KeyError) as e:
            raise StoreError(
                f"run = {run_id!r}: unreadable metadata runs/{run_id}/zarr.json in {self.path} "
                f"({type(e).__name__}: {e})"
            ) from None
        bad = attrs_problem(attrs)
        if bad is None and self._sound.get(run_id) != attrs.get("status"):
            from gkin.store.integrity import metadata_problem

            bad = metadata_problem(g)
            if bad is None:
                self._sound[run_id] = attrs.get("status")  # checked once per status, per opened store
        if bad:
            raise StoreError(
                f"run = {run_id!r}: runs/{run_id}/zarr.json in {self.path}: {bad} (not a run gkin wrote, "
                "or a damaged one)"
            )
        return Run(g, run_id)

    def create_run(self, run_id: str, attrs: dict) -> RunWriter:
        """A fresh group for ``run_id`` (an incomplete previous attempt is discarded)."""
        runs = self._runs()
        if self._has_run(run_id):
            try:
                del runs[run_id]
            except ValueError:  # its metadata cannot be read: remove the directory itself
                if not self.is_local():
                    raise StoreError(
                        f"run = {run_id!r}: unreadable metadata in {self.path}; remove it by hand"
                    ) from None
                import shutil

                shutil.rmtree(Path(self.path) / "runs" / run_id)
        g = runs.create_group(run_id)
        g.attrs.update(_jsonable({**attrs, "run_id": run_id, "status": RUNNING, "versions": versions()}))
        return RunWriter(g)

    def delete_run(self, run_id: str) -> None:
        del self._runs()[run_id]

    # ---- replacing a complete run (``--force``): written beside it, swapped at completion
    def is_local(self) -> bool:
        return "://" not in self.path

    def create_replacement(self, run_id: str, attrs: dict) -> RunWriter:
        """A fresh group ``staging/<run_id>`` for a run that will replace ``runs/<run_id>``;
        the stored run stays as it is until :meth:`commit_replacement` (local stores only)."""
        if not self.is_local():
            raise StoreError(
                f"store = {self.path!r}: --force needs a local store (a run is replaced by renaming "
                f"directories, which object stores cannot do atomically)"
            )
        staging = self.root.require_group("staging")
        if run_id in staging:
            del staging[run_id]  # a replacement that was killed before
        g = staging.create_group(run_id)
        g.attrs.update(_jsonable({**attrs, "run_id": run_id, "status": RUNNING, "versions": versions()}))
        return RunWriter(g)

    def commit_replacement(self, run_id: str) -> None:
        """Swap ``staging/<run_id>`` (complete) in for ``runs/<run_id>``: two directory renames."""
        import os
        import shutil

        base = Path(self.path)
        new, cur, old = base / "staging" / run_id, base / "runs" / run_id, base / "staging" / f"{run_id}.old"
        if old.exists():
            shutil.rmtree(old)
        if cur.exists():
            os.rename(cur, old)
        os.rename(new, cur)
        shutil.rmtree(old, ignore_errors=True)


def check_store_path(path: str) -> None:
    """Fail early (exit 2 in the CLI) when the store location cannot be a store."""
    if str(path).startswith("memory://"):
        raise StoreError(
            f"store = {str(path)!r}: a memory:// store vanishes with the process that made it "
            f"(and workers cannot see it); give a directory or an object-store URL"
        )
    if "://" in str(path):
        import fsspec

        proto = str(path).split("://", 1)[0]
        try:
            fsspec.get_filesystem_class(proto)
        except ValueError:
            raise StoreError(
                f"store = {str(path)!r}: unknown protocol {proto!r} (fsspec knows "
                f"{', '.join(sorted(fsspec.available_protocols())[:12])}, …)"
            ) from None
        except ImportError as e:
            extra = " (pip install 'gkin[s3]')" if proto in ("s3", "s3a") else ""
            raise StoreError(f"store = {str(path)!r}: protocol {proto!r} needs a package ({e}){extra}") from None
        return
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise StoreError(f"store = {str(p)!r}: is a file, not a directory (give a directory path)")
    if p.is_dir() and any(p.iterdir()) and not (p / "zarr.json").exists():
        raise StoreError(f"store = {str(p)!r}: an existing directory that is not a zarr store")


def check_writable(path: str | Path) -> None:
    """Raise the OSError a write into the local store ``path`` (or, when it does not exist yet,
    into the directory that would hold it) would meet — a read-only file system, no permission —
    by writing and removing a probe file; before a command starts workers that would each fail
    with a traceback of their own. Object stores are not probed."""
    path = str(path)
    if "://" in path:
        return
    p = Path(path)
    where = p if p.is_dir() else next((q for q in p.parents if q.is_dir()), Path("."))
    probe = where / f".gkin-write-probe-{os.getpid()}"
    try:
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as e:  # named by the store's path, not the probe's
        raise OSError(e.errno, e.strerror, str(where)) from None


_SECTIONS = ("sample", "contact", "time", "preparation", "consolidation", "compression", "cd", "backend")


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and not math.isnan(v)


def attrs_problem(attrs: dict) -> str | None:
    """What in a run's attributes is not of the schema gkin writes (None: nothing): every value
    read later is checked here, once, so that a foreign or damaged store is one line, never a
    traceback deep in a command."""

    def kind(v):
        return f"{type(v).__name__} {json.dumps(v, default=str)[:60]}"

    status = attrs.get("status", RUNNING)
    if status not in (COMPLETE, RUNNING, FAILED):
        return f"status is {kind(status)}, not one of {COMPLETE}, {RUNNING}, {FAILED}"
    params = attrs.get("params", {})
    if not isinstance(params, dict):
        return f"params is {kind(params)}, not a table of sections"
    for sec in _SECTIONS:
        if sec in params and not isinstance(params[sec], dict):
            return f"params.{sec} is {kind(params[sec])}, not a table"
    if "branch" in params and params["branch"] is not None and not isinstance(params["branch"], dict):
        return f"params.branch is {kind(params['branch'])}, not a table or null"
    parent = attrs.get("parent")
    if parent is not None and not (
        isinstance(parent, dict)
        and isinstance(parent.get("run_id"), str)
        and isinstance(parent.get("frame"), int)
        and not isinstance(parent.get("frame"), bool)
    ):
        return f"parent is {kind(parent)}, not null or {{run_id: text, frame: integer}}"
    for key in ("timings", "reference", "manifest", "loading", "versions", "preparation"):
        if key in attrs and attrs[key] is not None and not isinstance(attrs[key], dict):
            return f"{key} is {kind(attrs[key])}, not a table"
    timings = attrs.get("timings") or {}
    for k, v in timings.items():  # the seconds and steps are printed as numbers
        if (k.endswith("_s") or k.endswith("steps")) and not (_number(v) and 0 <= v < math.inf):
            return f"timings.{k} is {kind(v)}, not a number >= 0"
    reference = attrs.get("reference") or {}
    for k in ("width", "height"):  # every strain is divided by them
        if k in reference and not (_number(reference[k]) and 0 < reference[k] < math.inf):
            return f"reference.{k} is {kind(reference[k])}, not a positive length"
    if "step" in reference and not (
        isinstance(reference["step"], int) and not isinstance(reference["step"], bool) and reference["step"] >= 0
    ):
        return f"reference.step is {kind(reference['step'])}, not a step number >= 0"
    for key in ("error", "worker"):
        if attrs.get(key) is not None and not isinstance(attrs[key], str):
            return f"{key} is {kind(attrs[key])}, not text"
    return None


def open_store(path: str | Path, mode: Literal["r", "r+", "a", "w", "w-"] = "a") -> Store:
    """Open (or, with mode 'a' or 'w', create) a store. ``gkin.open(path)`` is this function."""
    path = str(path)
    check_store_path(path)
    if mode == "r" and "://" not in path and not Path(path).exists():
        raise StoreError(f"store = {path!r}: does not exist")
    from gkin.store.lease import local_path

    local = local_path(path)
    if local is not None and Path(local).is_dir():
        from gkin.store.integrity import outside_links

        links = outside_links(local)
        if links:  # never read, written or deleted through: nothing outside the store is touched
            rel, target = links[0]
            more = f" (and {len(links) - 1} more)" if len(links) > 1 else ""
            raise StoreError(
                f"store = {path!r}: {rel} is a symbolic link out of the store (to {target}){more}; "
                "gkin reads and writes only inside a store's own tree: replace the link by a copy"
            )
    try:
        root = zarr.open_group(path, mode=mode, zarr_format=3)
    except ValueError as e:  # JSONDecodeError, a foreign zarr format…
        raise StoreError(f"store = {path!r}: unreadable metadata zarr.json ({type(e).__name__}: {e})") from None
    except Exception as e:  # an object store's credentials, network, bucket, permissions
        if "://" not in path:
            raise
        first = str(e).strip().splitlines()[0] if str(e).strip() else ""
        raise StoreError(
            f"store = {path!r}: cannot be reached ({type(e).__name__}{': ' + first if first else ''})"
        ) from None
    fs = getattr(root.store, "fs", None)
    if fs is not None and hasattr(fs, "invalidate_cache"):
        # fsspec keeps one file system per URL and caches its listings: a store opened again in
        # a process (a sweep's coordinator after its workers wrote runs) must list what is there now
        fs.invalidate_cache()
    store = Store(root, path)
    if "schema" not in root.attrs and (root.attrs or store._list("") != ["zarr.json"]):
        raise StoreError(
            f"store = {path!r}: a zarr store not made by gkin (its root has no 'schema' attribute); "
            f"give a new or a gkin store"
        )
    store.run_ids()  # a 'runs' node that is not a readable group fails here, in one line
    if mode != "r":
        if "schema" not in root.attrs:
            root.attrs.update({"schema": SCHEMA, "gkin_version": __version__})
        store._runs()  # made by whoever opens the store first (the sweep's coordinator), not by racing workers
    return store
