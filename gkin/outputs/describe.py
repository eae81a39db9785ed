"""What a run is, in words, for tables: its material and what tells it apart from its siblings
(``gkin show`` and the report; no plotting library imported here, so the terminal's commands
start fast)."""

from __future__ import annotations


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
            out[r.id] = ", ".join(
                f"{k.rsplit('.', 1)[-1]}={flat[r.id].get(k)}" for k in vary if flat[r.id].get(k) is not None
            )
    return out
