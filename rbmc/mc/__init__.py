"""The Monte-Carlo evaluator: sweep cells -> stances -> batched trials -> records and summaries.

Import ``rbmc.mc.run.run`` / ``rbmc.mc.evaluator.evaluate_cell`` for the pipeline; this package
itself stays light so the batched kernels can be imported without the planners' solvers. The
records' outcome codes are rbmc.vocab.StaticOutcome (static check) and rbmc.vocab.PhysicsOutcome
(physics rollouts)."""
