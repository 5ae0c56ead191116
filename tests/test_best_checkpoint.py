"""The best checkpoint's rule (evaluation.better): success, then runtime, then path (the
authors' rule); evaluations without a success are ranked by crash %, then return, so a run that
never reaches the goal does not keep its first evaluation as best for good."""

from __future__ import annotations

import math

from pripg_learner_node.evaluation.evaluation import EvalResult, best_key, better

NAN = math.nan


def row(success: float, crash: float, ret: float, runtime: float = NAN, path: float = NAN) -> dict:
    return {"success_rate": success, "crash_rate": crash, "mean_return": ret, "runtime_s": runtime,
            "path_optimality": path}


def best_of(rows: list[dict]) -> int:
    """Index of the best row as the Runner keeps it (replaced on a strict improvement)."""
    best = None
    for i, r in enumerate(rows):
        if better(None if best is None else rows[best], r):
            best = i
    return best


def test_success_then_runtime_then_path_the_authors_order():
    assert better(row(50, 50, -10, 9.0, 1.05), row(60, 40, -900, 12.0, 1.3))  # success first
    assert better(row(60, 40, -10, 9.0, 1.05), row(60, 40, -900, 8.0, 1.3))  # then shorter runtime
    assert better(row(60, 40, -10, 9.0, 1.05), row(60, 40, -900, 9.0, 1.04))  # then shorter path
    # success ahead of the crash rate and return, even when the success is worse on both
    assert not better(row(60, 0, -10, 9.0, 1.0), row(50, 0, 100, 1.0, 1.0))


def test_ties_at_zero_success_go_to_the_lowest_crash_rate_then_the_highest_return():
    # a SAC-like run: first evaluation crashes everywhere, later ones time out
    rows = [row(0, 100, -1047), row(0, 100, -450), row(0, 6.25, -7515), row(0, 0, -8000.24),
            row(0, 0, -8000.40)]
    assert best_of(rows) == 3
    assert better(row(0, 50, -500), row(0, 12.5, -7000))
    assert better(row(0, 0, -8000.4), row(0, 0, -8000.2))
    assert not better(row(0, 0, -8000.2), row(0, 0, -8000.4))


def test_an_equal_evaluation_keeps_the_earlier_one():
    assert not better(row(0, 0, -8000.0), row(0, 0, -8000.0))
    assert not better(row(100, 0, -5, 8.0, 1.07), row(100, 0, -5, 8.0, 1.07))
    assert best_of([row(100, 0, -5, 8.0, 1.07), row(100, 0, -5, 8.0, 1.07)]) == 0


def test_a_success_beats_any_evaluation_without_one_and_nan_return_ranks_last():
    assert better(row(0, 0, 0.0), row(6.25, 93.75, -9000, 20.0, 2.0))
    assert better(row(0, 0, NAN), row(0, 0, -1e9))


def test_envs_without_outcomes_rank_by_return_and_eval_results_work_as_rows():
    a = EvalResult(episodes=4, mean_return=-200.0, mean_length=200.0)
    b = EvalResult(episodes=4, mean_return=-150.0, mean_length=200.0)
    assert better(a, b) and not better(b, a) and better(None, a)
    assert best_key(a) == (-200.0,)
    c = EvalResult(episodes=4, mean_return=-8000.0, mean_length=400.0, success_rate=0.0, crash_rate=0.0)
    d = EvalResult(episodes=4, mean_return=-400.0, mean_length=40.0, success_rate=0.0, crash_rate=25.0)
    assert better(d, c) and not better(c, d)
