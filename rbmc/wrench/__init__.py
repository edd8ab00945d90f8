"""Wrench geometry in JAX: boom unit wrenches at a pose, the exact facet description of the L-inf
wrench space (eq. 1), membership, signed distance and the paper's stance metric."""

from rbmc.wrench.geometry import cone_cosines as cone_cosines, unit_wrenches as unit_wrenches
from rbmc.wrench.stance import stance_metric as stance_metric
from rbmc.wrench.zonotope import (
    Facets as Facets,
    contains as contains,
    default_tol as default_tol,
    facets as facets,
    is_degenerate as is_degenerate,
    polytope_metric as polytope_metric,
    ray_extent as ray_extent,
    signed_distance as signed_distance,
    subsets as subsets,
)
