"""The Monte-Carlo evaluator: sweep cells -> stances -> batched trials -> records and summaries."""

from rbmc.mc.evaluator import evaluate_cell as evaluate_cell
from rbmc.mc.outcomes import Outcome as Outcome
from rbmc.mc.run import run as run
