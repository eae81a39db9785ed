"""A frame of a run: the record the biaxial protocol makes and the store keeps (one typed record
for both sides; conventions of :mod:`gkin.store`).

:class:`Frame` checks its own shapes when made: N grains in every per-grain array, four walls,
2×2 tensors, and each contact table's fields all of one length M (a missing field is an error
even when a frame has no contacts), so a writer never guesses a count from whichever field
comes first.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields

import numpy as np

from gkin.errors import InputError


class FrameError(InputError):
    """A frame whose arrays do not fit together (one line naming the field)."""


def _table(kind: str, obj, tails: dict) -> None:
    m = None
    for name, tail in tails.items():
        a = np.asarray(getattr(obj, name))
        object.__setattr__(obj, name, a)
        if a.shape[1:] != tail or a.ndim != 1 + len(tail):
            raise FrameError(f"{kind}.{name}: shape {a.shape}, must be (M{''.join(f', {t}' for t in tail)})")
        if m is None:
            m = len(a)
        elif len(a) != m:
            raise FrameError(f"{kind}.{name}: {len(a)} rows, the other fields have {m}")


@dataclass(frozen=True)
class Contacts:
    """Grain–grain contacts: pair (M,2) with normals from pair[:,1] to pair[:,0]; f_t along ẑ × n."""

    pair: np.ndarray
    point: np.ndarray
    normal: np.ndarray
    fn: np.ndarray
    ft: np.ndarray
    sliding: np.ndarray  # at the Coulomb limit (the one meaning of both engines)
    slipping: np.ndarray  # the engine's own slip flag
    bonded: np.ndarray

    TAILS = {
        "pair": (2,),
        "point": (2,),
        "normal": (2,),
        "fn": (),
        "ft": (),
        "sliding": (),
        "slipping": (),
        "bonded": (),
    }

    def __post_init__(self):
        _table("contacts", self, self.TAILS)

    def __len__(self) -> int:
        return len(self.pair)


@dataclass(frozen=True)
class WallContacts:
    """Grain–wall contacts: grain, wall (0–3), point, normal into the sample, f_n, f_t."""

    grain: np.ndarray
    wall: np.ndarray
    point: np.ndarray
    normal: np.ndarray
    fn: np.ndarray
    ft: np.ndarray

    TAILS = {"grain": (), "wall": (), "point": (2,), "normal": (2,), "fn": (), "ft": ()}

    def __post_init__(self):
        _table("wall_contacts", self, self.TAILS)

    def __len__(self) -> int:
        return len(self.grain)


@dataclass(frozen=True)
class GrainState:
    """The grains now, by grain id: position (N,2), velocity (N,2), spin (N,), rotation (N,)
    (what an engine's ``state()`` returns and ``set_state`` takes)."""

    position: np.ndarray
    velocity: np.ndarray
    spin: np.ndarray
    rotation: np.ndarray

    def __post_init__(self):
        n = len(np.asarray(self.position))
        for name, tail in (("position", (2,)), ("velocity", (2,)), ("spin", ()), ("rotation", ())):
            a = np.asarray(getattr(self, name), dtype=np.float64)
            if a.shape != (n, *tail):
                raise FrameError(f"state.{name}: shape {a.shape}, must be {(n, *tail)}")
            object.__setattr__(self, name, a)


@dataclass(frozen=True)
class WallState:
    """The four walls now (left, right, bottom, top): position (x of the side walls, y of the
    others), inward speed, the grains' normal force on each, and its number of contacts."""

    position: np.ndarray
    inward_speed: np.ndarray
    force: np.ndarray
    n_contacts: np.ndarray

    def __post_init__(self):
        for name in ("position", "inward_speed", "force", "n_contacts"):
            a = np.asarray(getattr(self, name))
            if a.shape != (4,):
                raise FrameError(f"wall_state.{name}: shape {a.shape}, must be (4,)")
            object.__setattr__(self, name, a)


@dataclass(frozen=True)
class Frame:
    time: float
    step: int
    axial_strain: float
    strain: np.ndarray  # (2, 2)
    stress: np.ndarray  # (2, 2), from the walls
    stress_love: np.ndarray  # (2, 2), Love–Weber from the contacts
    walls: np.ndarray  # (4,) positions
    wall_velocity: np.ndarray  # (4,)
    wall_force: np.ndarray  # (4,)
    position: np.ndarray  # (N, 2)
    velocity: np.ndarray  # (N, 2)
    rotation: np.ndarray  # (N,)
    spin: np.ndarray  # (N,)
    contacts: Contacts
    wall_contacts: WallContacts
    solver: dict = field(default_factory=dict)  # the engine's diagnostics (gkin.store: solver/)

    def __post_init__(self):
        for name in ("strain", "stress", "stress_love"):
            self._shaped(name, (2, 2))
        for name in ("walls", "wall_velocity", "wall_force"):
            self._shaped(name, (4,))
        n = len(np.asarray(self.position))
        for name, tail in (("position", (2,)), ("velocity", (2,)), ("rotation", ()), ("spin", ())):
            self._shaped(name, (n, *tail))
        if not isinstance(self.contacts, Contacts) or not isinstance(self.wall_contacts, WallContacts):
            raise FrameError("contacts / wall_contacts: must be Contacts / WallContacts (Frame.from_dict builds them)")
        if not isinstance(self.solver, dict):
            raise FrameError(f"solver = {self.solver!r}: must be a dict")

    def _shaped(self, name: str, shape: tuple) -> None:
        a = np.asarray(getattr(self, name), dtype=np.float64)
        if a.shape != shape:
            raise FrameError(f"frame.{name}: shape {a.shape}, must be {shape}")
        object.__setattr__(self, name, a)

    @property
    def n_grains(self) -> int:
        return len(self.position)

    @classmethod
    def from_dict(cls, d: dict) -> Frame:
        """From the nested dict form (``as_dict``; what ``Run.state`` reads back)."""
        names = {f.name for f in fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise FrameError(f"frame: unknown fields {sorted(unknown)}; allowed: {sorted(names)}")
        kw = dict(d)
        try:
            kw["contacts"] = Contacts(**d["contacts"]) if isinstance(d["contacts"], dict) else d["contacts"]
            kw["wall_contacts"] = (
                WallContacts(**d["wall_contacts"]) if isinstance(d["wall_contacts"], dict) else d["wall_contacts"]
            )
            return cls(**kw)
        except KeyError as e:
            raise FrameError(f"frame: missing field {e.args[0]!r}") from None
        except TypeError as e:  # a contact table missing a field, or an unknown one
            raise FrameError(f"frame: {e}") from None

    def as_dict(self) -> dict:
        """Plain nested dict (contacts and wall contacts as dicts of arrays)."""
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        out["contacts"] = asdict(self.contacts)
        out["wall_contacts"] = asdict(self.wall_contacts)
        return out
