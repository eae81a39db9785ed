"""The engines behind one interface: both implement what the protocol calls, share one table of
wall normals, name their kernel slots, and raise gkin's own errors."""

import numpy as np
import pytest
import taichi as ti

from gkin.engines import engine_class
from gkin.engines.cd import ContactDynamics
from gkin.engines.cd.parameters import PAIR_SLOTS, WALL_SLOTS, decode_slot, decode_slots, encode_slot, encode_wall_slot
from gkin.engines.dem import DEM
from gkin.engines.shared import walls
from gkin.engines.shared.engine import Engine, EngineError
from gkin.engines.shared.slots import Slots


def _members(proto) -> set[str]:
    names = {n for n in vars(proto) if not n.startswith("_")}
    return names | set(getattr(proto, "__annotations__", {}))


@pytest.mark.parametrize("cls", [DEM, ContactDynamics], ids=["dem", "cd"])
def test_both_engines_implement_the_interface(cls):
    missing = sorted(n for n in _members(Engine) if not hasattr(cls, n) and n not in ("n", "average_steps"))
    assert not missing, f"{cls.__name__} lacks {missing}"
    assert engine_class({"DEM": "dem", "ContactDynamics": "cd"}[cls.__name__]) is cls


def test_unknown_engine_is_named():
    with pytest.raises(ValueError, match="engine 'lammps': must be one of dem, cd"):
        engine_class("lammps")


def test_one_table_of_wall_normals():
    n = walls.normals()
    assert n.shape == (4, 2) and np.allclose(np.linalg.norm(n, axis=1), 1.0)
    pos = np.array([-1.0, 2.0, -3.0, 4.0])  # left, right, bottom, top
    x = np.array([[0.5, 0.25]])
    g = walls.gaps(x, pos)[0]
    # the gap is the distance along each inward normal from the wall's line
    lines = np.array([[pos[0], 0.0], [pos[1], 0.0], [0.0, pos[2]], [0.0, pos[3]]])
    np.testing.assert_allclose(g, np.einsum("ka,ka->k", x - lines, n))
    assert walls.box(pos) == (3.0, 7.0) and list(walls.lengths(pos)) == [7.0, 7.0, 3.0, 3.0]


def test_slots_name_every_entry_once():
    s = Slots("A", "B", "C")
    assert (s.A, s.B, s.C, s.size) == (0, 1, 2, 3)
    with pytest.raises(ValueError, match="repeated"):
        Slots("A", "A")


@ti.kernel
def _round_trip(src: ti.types.ndarray(), out: ti.types.ndarray()):
    for q in range(src.shape[0]):
        wall, owner, s = decode_slot(src[q])
        out[q, 0], out[q, 1], out[q, 2] = wall, owner, s
        if wall < 0:
            out[q, 3] = encode_slot(owner, s)
        else:
            out[q, 3] = encode_wall_slot(owner, wall, s)


def test_contact_slots_encode_and_decode_one_to_one():
    pairs = [(k, s) for k in range(5) for s in range(PAIR_SLOTS)]
    wall_pts = [(i, kw, s) for i in range(3) for kw in range(4) for s in range(WALL_SLOTS)]
    src = np.array(
        [PAIR_SLOTS * k + s for k, s in pairs] + [-1 - (4 * i + kw) * WALL_SLOTS - s for i, kw, s in wall_pts],
        dtype=np.int32,
    )
    assert len(set(src.tolist())) == len(src)  # no two contacts share a slot
    out = np.zeros((len(src), 4), np.int32)
    _round_trip(src, out)
    np.testing.assert_array_equal(out[:, 3], src)  # encode ∘ decode = identity
    w, o, s = decode_slots(src)
    np.testing.assert_array_equal(np.column_stack([w, o, s]), out[:, :3])  # host and kernel agree
    assert np.all(w[: len(pairs)] == -1) and sorted(set(w[len(pairs) :].tolist())) == [0, 1, 2, 3]


def test_a_released_system_raises_an_engine_error():
    from gkin.engines.shared.grains import disks

    g = disks([1e-3, 1e-3], 2650.0)
    sys = DEM(g.radius, g.mass, g.inertia, region=(-0.01, -0.01, 0.01, 0.01), skin=2e-4)
    sys.destroy()
    with pytest.raises(EngineError, match="this DEM system was released"):
        sys.advance(1)
    with pytest.raises(ValueError, match="rotation condition 'frozen'"):
        DEM._check_condition("frozen")


def test_the_pool_keeps_the_most_recently_released_systems():
    """A new instance compiles afresh (seconds): the pool gives back a released system of the same
    shape, keeps the most recently released ones and frees the least recently released first,
    beyond its count and its grains (it used to free the newcomer and keep the oldest forever)."""
    from gkin.engines.shared.pool import PooledSystem

    freed = []

    class Tree:
        def __init__(self, name):
            self.name = name

        def destroy(self):
            freed.append(self.name)

    class Fake(PooledSystem):
        _POOL: dict = {}
        _POOL_MAX = 3
        _POOL_GRAINS = 1000

        def __init__(self, key, n=10):
            self._key, self.n, self._tree, self._released = key, n, Tree(key), False

        def destroy(self):
            self._tree.destroy()
            self._tree = None

    systems = [Fake(k) for k in "abcd"]
    for s in systems:
        s.release()
    assert freed == ["a"]  # the oldest, not the newcomer
    assert Fake._idle("b") is systems[1] and Fake._idle("b") is None
    systems[1]._released = False
    systems[1].release()  # b again: now the most recent
    Fake("e").release()
    assert freed == ["a", "c"]
    big = Fake("f", n=2000)
    big.release()  # over the grains a pool keeps: freed at once, nothing else
    assert freed == ["a", "c", "f"] and Fake._idle("d") is systems[3]
