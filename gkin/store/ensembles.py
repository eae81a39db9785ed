"""Ensembles: the complete runs of a store that differ only by their seed — replicas of one
physics — and their analyses.

A run's *ensemble key* is a hash of its parameters without ``seed`` (and, for a branch, without
``branch.parent``: the branches of every replica of one parent ensemble under one condition
are one ensemble). The store lists them (:meth:`gkin.store.Store.ensembles`); what is computed
over an ensemble is stored beside the runs::

    STORE.zarr/ensembles/<key>/      attrs: key, members (run ids, sorted)
        analysis/<path>              entries, as a run's (gkin.store.entries): written by
                                     gkin.analysis.ensemble

An ensemble's entries record the members and the entries of theirs they were computed from, so
adding a replica (or recomputing one of its entries) makes them stale, and they are recomputed.
"""

from __future__ import annotations

import hashlib
import json

IGNORED = ("seed", "branch.parent")  # what replicas of one physics may differ by


def ensemble_key(params: dict) -> str:
    """The ensemble of a run of parameters ``params`` (12 hex digits)."""
    from gkin.core.config import flatten

    flat = {k: v for k, v in flatten(params).items() if k not in IGNORED}
    text = json.dumps(flat, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:12]


class Ensemble:
    """The complete replicas of one physics (``members``, sorted by run id) and the ensemble's
    group in the store (``g``: None until something is written for it). Reads its entries as a
    run does (:meth:`analysis`, :meth:`entries`)."""

    def __init__(self, key: str, members: list, group=None):
        self.key = key
        self.id = key  # (what entry readers name it by)
        self.members = sorted(members, key=lambda r: r.id)
        self.g = group

    def __repr__(self) -> str:
        return f"Ensemble({self.key!r}, members={[r.id for r in self.members]})"

    @property
    def n(self) -> int:
        return len(self.members)

    @property
    def params(self) -> dict:
        """The parameters its members share (those of the first; they differ by the seed only)."""
        return self.members[0].params

    @property
    def seeds(self) -> list[int]:
        return [int(r.params.get("seed", 0)) for r in self.members]

    @property
    def parent(self):
        return self.members[0].parent

    def analysis(self, path: str) -> dict:
        from gkin.store.entries import read_entry

        if self.g is None:
            from gkin.store.arrays import StoreError

            raise StoreError(
                f"entry = {path!r} of ensemble {self.key}: not stored; no analysis is stored for this "
                f"ensemble (gkin analyze STORE)"
            )
        return read_entry(self, path)

    def entries(self) -> list[dict]:
        from gkin.store.entries import list_entries

        return list_entries(self) if self.g is not None else []


def group_runs(runs) -> list[Ensemble]:
    """The ensembles of ``runs`` (complete runs only), sorted by key."""
    groups: dict[str, list] = {}
    for r in runs:
        if r.complete:
            groups.setdefault(ensemble_key(r.params), []).append(r)
    return [Ensemble(k, v) for k, v in sorted(groups.items())]


def ensemble_of(run):
    """The stored group of the ensemble ``run`` belongs to (None when none is written)."""
    import zarr

    key = ensemble_key(run.params)
    try:
        root = zarr.open_group(store=run.g.store, mode="r")
        return root[f"ensembles/{key}"]
    except (KeyError, FileNotFoundError, ValueError):
        return None
