"""rbmc.vocab holds the run directory's names and codes: they must stay what existing runs stored,
and the config schema (which spells its allowed values as literals) must agree with them."""

from __future__ import annotations

import json
import typing

import numpy as np

from rbmc import vocab


def test_codes_are_the_stored_ones():
    # records.parquet / summary.json of existing runs (e.g. results/, tests/commands fixtures)
    assert [(o.name, int(o)) for o in vocab.StaticOutcome] == [
        ("SUCCESS", 0), ("GEOMETRIC_FAILURE", 1), ("STOCHASTIC_FAILURE", 2), ("NOT_EVALUATED", 3)]
    assert [(o.name, int(o)) for o in vocab.PhysicsOutcome] == [("HELD", 0), ("RECOVERED", 1), ("UNSETTLED", 2),
                                                                  ("LOST", 3)]
    assert vocab.NOT_SIMULATED == -1 and vocab.NOT_SIMULATED not in set(map(int, vocab.PhysicsOutcome))
    assert [(s.name, int(s)) for s in vocab.TensionStatus] == [
        ("OPTIMAL", 0), ("INFEASIBLE", 1), ("OUT_OF_SPAN", 2), ("MAX_ITERATIONS", 3), ("UNDECIDED", 4),
        ("DEGENERATE", 5), ("NEAR_OPTIMAL", 6)]
    # the records' rbmc.labels metadata, byte for byte (runs without the robust planner: as before it)
    old = ('{"planner": ["naive", "optimal"], "morphology": ["cable", "boom"], '
           '"family": ["single_pose", "pick_and_place"]}')
    for planners in (["naive", "optimal"], ["optimal"], ["naive"], ["optimal", "naive"]):
        assert json.dumps(vocab.labels(planners)) == old
    assert json.dumps(vocab.labels(["optimal", "robust"])) == old.replace('"optimal"]', '"optimal", "robust"]')
    assert vocab.LABELS["planner"] == ["naive", "optimal", "robust"]
    assert vocab.FAMILY_INDEX == {"single_pose": 0, "pick_and_place": 1}  # folded into task and trial seeds
    assert vocab.STATIC_OUTCOMES[:3] == vocab.RATED_OUTCOMES


def test_the_two_outcome_enums_are_distinct_types():
    # same codes, different meanings: a comparison across them must be explicit
    assert vocab.StaticOutcome is not vocab.PhysicsOutcome
    assert not set(vocab.STATIC_OUTCOMES) & set(vocab.PHYSICS_OUTCOMES)


def _literals(model, field):
    (inner,) = typing.get_args(model.model_fields[field].annotation)
    return list(typing.get_args(inner))


def test_config_schema_allows_exactly_the_vocabulary():
    from rbmc.config import schema

    assert _literals(schema.Planning, "planners") == vocab.PLANNERS
    assert _literals(schema.RobotConfig, "morphologies") == vocab.MORPHOLOGIES
    assert _literals(schema.Tasks, "families") == vocab.FAMILIES


def test_users_share_the_objects():
    from rbmc.models import Morphology, TaskFamily
    from rbmc.plan.tension import TensionStatus
    from rbmc.sim import PhysicsOutcome

    assert Morphology is vocab.Morphology and TaskFamily is vocab.TaskFamily
    assert TensionStatus is vocab.TensionStatus and PhysicsOutcome is vocab.PhysicsOutcome
    assert Morphology.parse(" Boom ") is Morphology.BOOM


def test_rates_follow_the_codes():
    from rbmc.results.summary import rates

    o = np.array([0, 0, 1, 2, 2, 2, 3, 3], np.int8)  # 2 success, 1 geometric, 3 stochastic, 2 not evaluated
    r = rates(o)
    assert r["n_trials"] == 8 and r["n_evaluated"] == 6
    assert [r[k]["count"] for k in vocab.RATED_OUTCOMES] == [2, 1, 3]
    assert r["stochastic_failure"]["rate"] == 0.5
