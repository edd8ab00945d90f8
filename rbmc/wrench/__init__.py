"""Wrench geometry: boom unit wrenches at a pose, the exact facet description of the L-inf wrench
space (eq. 1), membership, signed distance (and ``check``: the same test in one pass per facet,
for the Monte-Carlo kernels), ray extents and the paper's stance metric, the
shoulder-assisted boom margin, and the small SPD solve they share with the tension planner.

The zonotope functions take ``xp`` (``jax.numpy`` by default, or ``numpy``): one implementation
for the JAX kernels and the numpy stance search."""

from rbmc.wrench.check import Check as Check, check as check
from rbmc.wrench.geometry import cone_cosines as cone_cosines, unit_wrenches as unit_wrenches
from rbmc.wrench.rays import (
    ExitFacets as ExitFacets,
    exit_facets as exit_facets,
    polytope_metric as polytope_metric,
    ray_extent as ray_extent,
)
from rbmc.wrench.shoulder import ShoulderMargin as ShoulderMargin, shoulder_margin as shoulder_margin
from rbmc.wrench.spd import cholesky_solve as cholesky_solve
from rbmc.wrench.stance import stance_metric as stance_metric
from rbmc.wrench.zonotope import (
    Facets as Facets,
    contains as contains,
    default_tol as default_tol,
    facets as facets,
    is_degenerate as is_degenerate,
    rank_rtol as rank_rtol,
    signed_distance as signed_distance,
    subsets as subsets,
)
