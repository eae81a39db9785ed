"""The DEM kernels' named parameters, state and diagnostics (:class:`~gkin.engines.shared.slots.Slots`),
error codes and the passes' block size."""

from gkin.engines.shared.slots import Slots

# float parameters
PRM = Slots("DT", "KN", "KS", "MU", "ALPHA", "BETA_N", "BETA_S", "GX", "GY", "SCALE", "GROW")
# int state
IST = Slots("CONDITION", "REBUILD", "ERROR", "STEP", "N_BOUNDARY", "GO", "DONE")
# diagnostics (accumulated on the last step of a chunk)
DIAG = Slots("UNBAL", "SUMFN", "NCONTACT", "KE", "SLIDING")

ERR_OVERFLOW = 1
ERR_THREADS = 2  # the slab kernel's threads did not meet at a barrier
PASS_BLOCK = 256  # grains a block of the two passes (forces, then moves): ~40 kB, cache-resident
