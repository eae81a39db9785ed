"""gkin — change of scale of kinematic variables in granular materials.

Data flows one way: config → engines → store → analysis → figures.
"""

from gkin.version import __version__  # noqa: F401

from gkin.store import open_store as open  # noqa: E402,F401  (gkin.open(store) → Store)
