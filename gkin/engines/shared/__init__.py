"""What both engines share: the engine interface and its base (:mod:`.engine`), the biaxial
protocol that drives either (:mod:`.biaxial`), the preparation (:mod:`.preparation`), grains,
walls' geometry, the cell grid and pair list (:mod:`.broadphase`), the Taichi backend and the
pool of compiled systems."""
