"""The bottom layer, numpy only: run configurations (:mod:`.config`), frames (:mod:`.frame`),
geometry, mechanics and the time step. Everything else may import it; it imports nothing of gkin
but :mod:`gkin.version`."""
