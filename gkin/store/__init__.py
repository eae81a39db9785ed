"""The zarr v3 store: every frame of every run, and the analyses next to them.

Layout (every array has ``dimension_names``, so xarray can open any group)::

    STORE.zarr/                      attrs: schema, gkin_version
      runs/<run_id>/                 attrs: run_id, params, status, error, parent, reference,
                                            timings, versions, backend
        grains/    radius (N), mass (N), inertia (N), shape (N)          [grain]
                   vertices (N,V,2), n_vertices (N) for polygons          [grain, vertex, component]
        frames/    time, step, axial_strain                               [frame]
                   strain, stress, stress_love                            [frame, row, col]
                   walls, wall_velocity, wall_force                       [frame, wall]
                   position, velocity (F,N,2); rotation, spin (F,N)       [frame, grain(, component)]
        contacts/  offsets (F+1)  [frame_edge]; pair (M,2), point, normal (M,2); fn, ft, sliding,
                   slipping, bonded (M)     [contact(, end|component)]
        wall_contacts/ offsets (F+1); grain, wall, fn, ft (M); point, normal (M,2)
        solver/    unbalanced_ratio, kinetic_energy, n_contacts, n_sliding, rebuilds;    [frame]
                   iterations, residual, mean_iterations, unconverged_steps (engine "cd")
        analysis/<name>/…            written by gkin.analysis

Ragged contacts are flat arrays plus an ``offsets`` array whose entry F+1 is written *last* for
frame F: a frame exists once its offsets entry does (the commit marker). ``status`` becomes
``complete`` only after the last frame is flushed; a run killed midway stays ``running`` and a run
that raised is ``failed`` with its traceback in ``error`` — neither is ever taken for complete.
The complete mark carries the run's ``manifest`` (every key, its size and CRC-32:
:mod:`gkin.store.integrity`), against which ``gkin verify`` and the analyses check it.

Conventions (stated once, see docs/conventions.md): SI units; tensors tension/extension
positive; normals of grain contacts point from ``pair[:,1]`` to ``pair[:,0]``; ``ft`` is the shear
force on ``pair[:,0]`` along ẑ × n; rotations counter-clockwise positive, cumulative (rad).
"""

from gkin.store.arrays import COMPRESSORS, StoreError, new_array  # noqa: F401
from gkin.store.runs import (  # noqa: F401
    COMPLETE,
    FAILED,
    RUNNING,
    SCHEMA,
    Run,
    RunWriter,
    Store,
    check_store_path,
    check_writable,
    open_store,
    versions,
)
