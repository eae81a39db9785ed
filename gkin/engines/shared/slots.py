"""Named entries of the small parameter and state fields kernels read.

A kernel reads ``self.prm[PRM.DT]``, never ``self.prm[0]``; the field is made by
:meth:`Slots.field`, exactly as long as its names, so a slot can neither be missing nor collide.
"""

import taichi as ti


class Slots:
    """Named entries of a small kernel field: ``Slots("DT", "KN")`` has ``.DT == 0``,
    ``.KN == 1`` and ``.size == 2``; :meth:`field` makes a field of exactly that size."""

    def __init__(self, *names: str):
        if len(set(names)) != len(names):
            raise ValueError(f"repeated slot names in {names}")
        self.names = names
        self.size = len(names)
        for i, name in enumerate(names):
            setattr(self, name, i)

    def field(self, dtype, fb: ti.FieldsBuilder):
        f = ti.field(dtype)
        fb.dense(ti.i, self.size).place(f)
        return f
