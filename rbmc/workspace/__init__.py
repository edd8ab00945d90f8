"""Manipulation workspaces of a stance (grid or Monte-Carlo, batched in JAX) and wrench-space
quality metrics (the paper's Fig. 6 and Sec. IV-C)."""

from rbmc.workspace.core import (
    PointChecks as PointChecks,
    Workspace as Workspace,
    WorkspaceOptions as WorkspaceOptions,
    body_corners as body_corners,
    check_points as check_points,
    grid_points as grid_points,
    grid_volume as grid_volume,
    inside_cylinder as inside_cylinder,
    sample_volume as sample_volume,
    stance_arrays as stance_arrays,
    workspace as workspace,
)
from rbmc.wrench.shoulder import ShoulderMargin as ShoulderMargin, shoulder_margin as shoulder_margin
from rbmc.workspace.quality import (
    ball_radius as ball_radius,
    ellipsoid_scale as ellipsoid_scale,
    min_singular_value as min_singular_value,
    task_polytope_metric as task_polytope_metric,
)
