"""The soft-contact DEM (PFC2D's scheme, Tab. I of the paper): the system and its kernels
(:mod:`gkin.engines.dem.system`), its walls (:mod:`gkin.engines.dem.walls`)."""

from gkin.engines.dem.system import DEM  # noqa: F401
