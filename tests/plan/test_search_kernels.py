"""The exact search's compiled loops (``rbmc.plan.stance.search_kernels``) against the numpy
expressions their docstrings give, bit for bit, on random bounds and coefficients: the search's
nodes, cuts and optima are those of the numpy formulation only if every kept value is the same
float. (The search itself is checked against brute force and the paper MILP in test_stance*.py.)"""

from __future__ import annotations

import numpy as np
import pytest

from rbmc.plan.stance import search_kernels as kern


def _case(seed: int, N=37, H=20, c=9, ns=14):
    rng = np.random.default_rng(seed)
    bt = rng.normal(10.0, 3.0, (N, H))
    C = np.abs(rng.normal(0.0, 2.0, (c, H)))
    C[:, 3] = C[:, 2]  # exact ties between cuts
    cs = rng.choice(ns, c, replace=False).astype(np.int64)
    used = rng.random((N, ns)) < 0.2
    return rng, bt, C, cs, used


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("k1, pin", [(6, True), (6, False), (20, True), (1, True)])
def test_level_bounds_are_the_full_minimum_where_kept(seed, k1, pin):
    rng, bt, C, cs, used = _case(seed)
    full = (bt[:, None, :] + C[None, :, :]).min(-1)
    target = float(np.quantile(full, 0.5))  # about half the tuples pruned
    want = np.where(used[:, cs] | (full <= target), -np.inf, full)
    got = kern.level_bounds(bt, C, cs, used, target, k1, pin)
    np.testing.assert_array_equal(got, want)
    assert 0 < np.count_nonzero(np.isfinite(got)) < got.size


def test_level_bounds_keep_a_tuple_exactly_at_the_target_out():
    bt = np.array([[1.0, 5.0, 2.0]])
    C = np.array([[1.0, 0.0, 0.0], [2.0, 0.0, 1.0]])
    cs = np.array([0, 1], np.int64)
    used = np.zeros((1, 2), bool)
    got = kern.level_bounds(bt, C, cs, used, 2.0, 1, True)  # first candidate: min 2.0 = target
    np.testing.assert_array_equal(got, [[-np.inf, 3.0]])


@pytest.mark.parametrize("seed", range(3))
def test_advance_is_the_folded_update(seed):
    rng, bt, C, cs, used = _case(seed)
    ns, H = used.shape[1], bt.shape[1]
    ti = rng.integers(0, bt.shape[0], 50).astype(np.int64)
    si = rng.integers(0, C.shape[0], 50).astype(np.int64)
    s1 = rng.integers(0, ns, H).astype(np.int64)
    v1, v2 = rng.normal(size=H), rng.normal(size=H)
    D = rng.normal(size=(ns, H))
    want = bt[ti] + C[si] - np.where(used[ti][:, s1], v2, v1) - D[cs[si]]
    np.testing.assert_array_equal(kern.advance(bt, C, ti, si, cs, used, s1, v1, v2, D), want)


@pytest.mark.parametrize("d", [1, 2, 5])
def test_gather_sum_sums_left_to_right(d):
    rng = np.random.default_rng(d)
    const, M = rng.normal(size=30), rng.normal(1e3, 1.0, (40, 30))  # large terms: order matters
    ids = rng.integers(0, 40, (25, d)).astype(np.int64)
    want = const[None, :] + M[ids[:, 0]]
    for j in range(1, d):
        want = want + M[ids[:, j]]
    np.testing.assert_array_equal(kern.gather_sum(const, M, ids), want)


@pytest.mark.parametrize("j0", [0, 2])
def test_min_of_sums_is_min_and_first_argmin(j0):
    rng = np.random.default_rng(7 + j0)
    base = rng.normal(size=(6, 50))
    base[:, 11] = base[:, 4]  # ties: the first index wins
    root = rng.integers(0, 6, 33).astype(np.int64)
    M = np.zeros((20, 50))
    M[:, :] = rng.normal(size=(20, 1))  # the same shift on every cut keeps the ties
    ids = rng.integers(0, 20, (33, 4)).astype(np.int64)
    vals = base[root].copy()
    for j in range(j0, ids.shape[1]):
        vals += M[ids[:, j]]
    b, am = kern.min_of_sums(base, root, M, ids, j0)
    np.testing.assert_array_equal(b, vals.min(-1))
    np.testing.assert_array_equal(am, vals.argmin(-1))


def test_numba_is_imported_only_when_a_search_starts():
    """Evaluation (a GPU host carries no numba) and the CLI never import numba; the exact search
    does, when it starts."""
    import json
    import os
    import subprocess
    import sys

    code = ("import sys, json, rbmc, rbmc.mc.run, rbmc.mc.evaluator, rbmc.plan.stance, rbmc.cli; "
            "rbmc.cli.build_parser(); before = 'numba' in sys.modules; "
            "from rbmc.models import Robot, hold_task, sample_cave; from rbmc.plan.stance import plan_stance; "
            "r = Robot(); plan_stance(r, sample_cave(9, 0), hold_task(r), 'optimal', formulation='fast'); "
            "print(json.dumps([before, 'numba' in sys.modules]))")
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=root, timeout=300)
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout.strip().splitlines()[-1]) == [False, True]
