"""Numpy models of the robot, the cave and its grasp sites, and tasks (frozen, validated)."""

from rbmc.models.cave import Cave as Cave, StrengthPriors as StrengthPriors, sample_cave as sample_cave
from rbmc.models.physics import PhysicsOptions as PhysicsOptions
from rbmc.models.robot import Morphology as Morphology, Robot as Robot, cube_corners as cube_corners
from rbmc.models.task import (
    Task as Task,
    TaskFamily as TaskFamily,
    default_basis as default_basis,
    hold_task as hold_task,
    pick_and_place_task as pick_and_place_task,
    sample_task_instances as sample_task_instances,
)
