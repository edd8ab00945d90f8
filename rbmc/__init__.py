"""rbmc: batched Monte-Carlo evaluation of stance and tension plans for ReachBot-style robots.

Importing rbmc pulls in numpy, scipy and JAX only: no solver, GUI or Rerun import happens until
a planner, the dashboard or the CLI asks for it.
"""

from rbmc.models import (
    Cave as Cave,
    Morphology as Morphology,
    Robot as Robot,
    Task as Task,
    TaskFamily as TaskFamily,
    hold_task as hold_task,
    pick_and_place_task as pick_and_place_task,
    sample_cave as sample_cave,
)

__version__ = "0.3.0"
