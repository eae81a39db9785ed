"""Kinematic analyses of stored runs, as pluggy plugins (the built-ins use the same hooks).

The built-ins as plain functions, for notebooks and plugin authors::

    from gkin.analysis import best_fit, isotropic, bagi, centres, contact_point
    from gkin.analysis import distance_pairs, radius_pairs, delaunay_pairs, orientation_distribution
"""

from gkin.analysis.distributions import (  # noqa: F401
    continuum_curves,
    discrepancy,
    orientation_distribution,
    prediction_curves,
    uniform_strain_prediction,
)
from gkin.analysis.estimators import bagi, best_fit, isotropic, triangle_gradients  # noqa: F401
from gkin.analysis.increment import Increment  # noqa: F401
from gkin.analysis.items import LocalVariable, NeighbourDefinition, RunAnalysis, StrainEstimator  # noqa: F401
from gkin.analysis.neighbours import canonical_pairs, delaunay_pairs, distance_pairs, radius_pairs  # noqa: F401
from gkin.analysis.plugins import hookimpl  # noqa: F401  (plugins write @gkin.analysis.hookimpl)
from gkin.analysis.variables import centres, contact_point, cross_e3, rotate_minus_identity  # noqa: F401
