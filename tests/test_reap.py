"""REAP planner agent: eqs. (BarrierFunction), (REAP); Definition AnytimePlanner."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pripg_core.arena import Arena
from pripg_core.frames import world_to_body
from pripg_planner_node.closed_loop import run_closed_loop
from pripg_planner_node.config import ReapConfig
from pripg_planner_node.osqp_reference import OsqpReference
from pripg_planner_node.reap import ReapPlanner

ARENA = Arena()


@pytest.fixture(scope="module")
def planner() -> ReapPlanner:
    return ReapPlanner(ARENA, ReapConfig())


def _states(pl: ReapPlanner, n: int, seed: int, slack: float = 0.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    ar = pl.arena
    cand = rng.uniform([ar.x_min, ar.y_min], [ar.x_max, ar.y_max], size=(30 * n + 30, 2))
    return cand[pl.problem.strictly_inside(cand, slack)][:n]


class _ConstraintallChecker:
    """Checks eq. (Constraintall) with the dense rows (independent of the fast path)."""

    def __init__(self, pl: ReapPlanner) -> None:
        self.pl = pl
        self.worst = -np.inf
        self.count = 0

    def __call__(self, k, u, z0, lc, idx) -> None:
        eta, g = self.pl.problem.condense(z0, lc)
        c = np.einsum("bij,bj->bi", eta, u) + g
        assert np.isfinite(u).all()
        self.worst = max(self.worst, float(c.max()))
        self.count += 1


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), budget=st.integers(0, 25), steps=st.integers(1, 3),
       n=st.integers(1, 8))
def test_every_iterate_is_strictly_feasible(seed: int, budget: int, steps: int, n: int) -> None:
    pl = ReapPlanner(ARENA, ReapConfig())
    z = _states(pl, n, seed)
    check = _ConstraintallChecker(pl)
    for _ in range(steps):  # warm-started calls re-linearize around the shifted prediction
        res = pl.plan(z, np.zeros(len(z)), budget=budget, callback=check)
        assert res.valid.all()
        z = z + pl.config.dt * res.u_world
        keep = pl.problem.strictly_inside(z)
        if not keep.all():
            break
    assert check.count >= 1
    assert check.worst < 0.0


def test_warm_start_is_shift_and_append(planner: ReapPlanner) -> None:
    z = _states(planner, 5, 1)
    planner.reset()
    res = planner.plan(z, np.zeros(5), budget=10)
    u_shift, has = planner.warm_start()
    assert has.all()
    np.testing.assert_array_equal(u_shift[:, :-2], res.u_sequence[:, 2:])
    np.testing.assert_array_equal(u_shift[:, -2:], 0.0)
    # with budget 0 the next call returns the warm start's first input (it was used)
    z1 = z + planner.config.dt * res.u_world
    res0 = planner.plan(z1, np.zeros(5), budget=0)
    np.testing.assert_allclose(res0.u_world, res.u_sequence[:, 2:4])
    planner.reset(mask=np.array([True, False, False, False, False]))
    assert planner.warm_start()[1].tolist() == [False, True, True, True, True]
    res1 = planner.plan(z1, np.zeros(5), budget=0)
    np.testing.assert_array_equal(res1.u_world[0], 0.0)  # dropped: cold start u = 0
    u_before = planner.warm_start()[0]
    planner.keep(np.array([False, True, False, True, True]))  # envs 1, 3, 4 stay
    np.testing.assert_array_equal(planner.warm_start()[0], u_before[[1, 3, 4]])
    planner.reset()
    assert planner.warm_start() is None


def test_recovery_inside_the_margin_is_valid_and_never_goes_deeper(planner: ReapPlanner) -> None:
    c = ARENA.obstacle_centers()[0]
    r_inf = planner.problem.inflation[0]
    z = np.array([c + [0.0, -(r_inf - 0.02)],  # behind the entry cylinder, 2 cm into the margin
                  c + [0.03, -(r_inf - 0.03)],
                  [ARENA.x_min + planner.problem.wall_margin - 0.02, -1.0]])  # in the wall margin
    assert not ARENA.in_collision(z).any()
    planner = ReapPlanner(ARENA, ReapConfig(recovery="relax"))
    res = planner.plan(z, np.zeros(3), budget=20)
    assert res.valid.all() and (res.iterations > 0).all() and np.isfinite(res.u_world).all()
    d0 = np.linalg.norm(z[:2] - c, axis=1)
    d1 = np.linalg.norm(z[:2] + planner.config.dt * res.u_world[:2] - c, axis=1)
    slack = planner.config.recovery_slack
    assert (d1 >= d0 - slack - 1e-9).all()
    assert planner.config.dt * res.u_world[2, 0] >= -slack - 1e-9  # not deeper towards the wall
    assert (res.u_world[:2, 1] != 0).any() or (res.u_world[:2, 0] != 0).any()  # it does move
    strict = ReapPlanner(ARENA, ReapConfig(recovery="none")).plan(z, np.zeros(3))
    assert not strict.valid.any()


def test_relax_push_recovery_moves_out_and_keeps_progress() -> None:
    """relax_push: the relaxed plan plus an outward term proportional to the depth. From
    inside a cylinder's and a wall's margin (clear) the answer is valid, leaves the margin
    faster than the relaxed plan alone, grows with the depth, and still moves along the
    margin (not a pure radial push-out)."""
    cfg = ReapConfig(recovery="relax_push")
    pl = ReapPlanner(ARENA, cfg)
    relax = ReapPlanner(ARENA, ReapConfig(recovery="relax"))
    c = ARENA.obstacle_centers()[0]
    r_inf = pl.problem.inflation[0]
    side = np.array([np.sin(0.6), -np.cos(0.6)])  # below-right of the entry cylinder
    z = np.array([c + side * (r_inf - 0.02), c + side * (r_inf - 0.06),
                  [ARENA.x_min + pl.problem.wall_margin - 0.03, 2.2]])
    assert not ARENA.in_collision(z).any()
    res = pl.plan(z, np.zeros(3), budget=20)
    base = relax.plan(z, np.zeros(3), budget=20)
    assert res.valid.all() and np.isfinite(res.u_world).all()
    assert (np.abs(res.u_world) <= cfg.u_max + 1e-12).all()
    out = lambda u, zz: (u * (zz - c)).sum(-1) / np.linalg.norm(zz - c, axis=-1)  # noqa: E731
    radial = out(res.u_world[:2], z[:2])
    assert (radial > out(base.u_world[:2], z[:2]) + 1e-3).all()  # leaves faster than relax
    assert radial[1] > radial[0] > 0.0  # deeper -> stronger outward
    tangent = np.array([side[1], -side[0]])
    assert np.abs(res.u_world[:2] @ tangent).max() > 0.05  # still slides along the margin
    assert res.u_world[2, 0] > base.u_world[2, 0] and res.u_world[2, 0] > 0.0  # off the wall
    with pytest.raises(ValueError, match="recovery"):
        ReapConfig(recovery="relax_push", recovery_gain=-1.0)
    with pytest.raises(ValueError, match="recovery"):
        ReapConfig(recovery="sideways")


def test_unsafe_state_gives_defined_action_and_invalid(planner: ReapPlanner) -> None:
    c = ARENA.obstacle_centers()[0]
    r_inf = planner.problem.inflation[0]
    z = np.array([c + [0.0, -(r_inf - 0.02)],  # inside the margin, not colliding
                  c + [0.0, -0.1],  # inside the physical cylinder
                  [ARENA.x_min + ARENA.robot_radius + 0.05, 2.2],  # in the wall margin, clear
                  [0.5, -1.0]])  # fine
    assert ARENA.in_collision(z).tolist() == [False, True, False, False]
    planner = ReapPlanner(ARENA, ReapConfig(recovery="none"))  # every margin violation unsafe
    res = planner.plan(z, np.zeros(4))
    assert res.valid.tolist() == [False, False, False, True]
    assert np.isfinite(res.u_world).all() and np.isfinite(res.u_body).all()
    assert (np.abs(res.u_world) <= planner.config.u_max + 1e-12).all()
    z1 = z + planner.config.dt * res.u_world
    d0 = np.linalg.norm(z[:2] - c, axis=1)
    d1 = np.linalg.norm(z1[:2] - c, axis=1)
    assert (d1 >= d0).all() and d1[0] > d0[0]  # push-out moves away from the cylinder
    assert res.u_world[2, 0] > 0  # away from the wall
    zero = ReapPlanner(ARENA, ReapConfig(unsafe_action="zero", recovery="none")).plan(z, np.zeros(4))
    np.testing.assert_array_equal(zero.u_world[:3], 0.0)
    for recovery in ("push_out", "relax", "relax_push"):  # a clear robot in the margin recovers
        recovered = ReapPlanner(ARENA, ReapConfig(recovery=recovery)).plan(z, np.zeros(4))
        assert recovered.valid.tolist() == [True, False, True, True]
    push_out = ReapPlanner(ARENA, ReapConfig(recovery="push_out")).plan(z, np.zeros(4))
    np.testing.assert_array_equal(push_out.u_world[0], res.u_world[0])  # the same push-out


def test_converges_to_osqp_at_large_budget(planner: ReapPlanner) -> None:
    z = _states(planner, 24, 2, slack=0.01)
    planner.reset()
    res = planner.plan(z, np.zeros(len(z)), budget=150)
    lc = planner.problem.linearize_at_rest(z)  # the cold start's linearization
    u_star = OsqpReference(planner.problem).solve(z, lc)
    gap = np.linalg.norm(res.u_world - u_star[:, :2], axis=1)
    assert gap.max() <= 1e-3
    planner.reset()
    coarse = planner.plan(z, np.zeros(len(z)), budget=2)
    assert np.linalg.norm(coarse.u_world - u_star[:, :2], axis=1).mean() > gap.mean()
    planner.reset()


def test_batch_equals_per_env() -> None:
    cfg = ReapConfig()
    z = _states(ReapPlanner(ARENA, cfg), 6, 3)
    yaw = np.linspace(-3, 3, 6)
    batch = ReapPlanner(ARENA, cfg)
    single = [ReapPlanner(ARENA, cfg) for _ in range(6)]
    for _ in range(3):
        rb = batch.plan(z, yaw, budget=8)
        for i in range(6):
            ri = single[i].plan(z[i:i + 1], yaw[i:i + 1], budget=8)
            np.testing.assert_allclose(rb.u_sequence[i], ri.u_sequence[0], atol=1e-9)
            assert rb.valid[i] == ri.valid[0]
        z = z + cfg.dt * rb.u_world


def test_body_frame_output_and_time_budget(planner: ReapPlanner) -> None:
    z = _states(planner, 4, 4)
    yaw = np.array([0.0, np.pi / 2, -1.0, 2.5])
    planner.reset()
    res = planner.plan(z, yaw)
    np.testing.assert_allclose(res.u_body, world_to_body(res.u_world, yaw))
    planner.reset()
    res0 = planner.plan(z, yaw, t_cpu=0.0)  # no time: the feasible start u = 0
    assert res0.valid.all() and (res0.iterations == 0).all()
    np.testing.assert_array_equal(res0.u_world, 0.0)
    with pytest.raises(ValueError):
        planner.plan(np.array([[np.nan, 0.0]]), 0.0)
    with pytest.raises(ValueError):
        planner.plan(np.zeros((2, 3)), np.zeros(2))
    planner.reset()


def test_symmetric_trap_does_not_deadlock() -> None:
    # A mirror-symmetric arena: straight behind the entry cylinder at x = 0 the linearization
    # is symmetric; the tie-break must pick a side deterministically and reach the goal.
    # (Between the two x = 0 cylinders the inflated discs overlap at the default margin.)
    sym = Arena(x_min=-2.0, x_max=2.0)
    spawns = np.array([[0.0, -1.0], [0.0, -1.4]])
    res = run_closed_loop(ReapPlanner(sym, ReapConfig()), spawns, max_steps=800, budget=6)
    assert res.success.all() and not res.collision.any()
    stuck = run_closed_loop(ReapPlanner(sym, ReapConfig(tie_break_angle=0.0)), spawns, max_steps=800,
                            budget=6)
    assert not stuck.success.any()  # without the tie-break: the deadlock at the cylinder


def test_dead_end_between_cylinder_and_wall_is_avoided() -> None:
    # Behind-left of the cylinder at (-1.3, -0.45) the inflated disc meets the wall margin:
    # sliding along its left flank ends in a concave dead end. The planner must take the
    # open (right) flank and reach the goal.
    # (A spawn already inside the pocket, within ~2 cm of the wall margin, e.g. (-1.718,
    # -1.039), stays a deadlock: 1 of the 500 spawns of bench_planner.)
    pl = ReapPlanner(ARENA, ReapConfig())
    k = int(np.argmin(np.linalg.norm(ARENA.obstacle_centers() - [-1.3, -0.45], axis=1)))
    assert pl.problem.flank_blocked[k].tolist() == [True, False]
    spawns = np.array([[-1.69, -1.2], [-1.7, -1.146], [-1.63, -1.25]])
    res = run_closed_loop(pl, spawns, max_steps=900, budget=6)
    assert res.success.all() and not res.collision.any()
    # The plain tie-break leads into the dead end (without lag compensation, which on its own
    # happens to carry the third spawn past the pocket).
    blind = ReapPlanner(ARENA, ReapConfig(lag_lookahead=0.0))
    blind.problem.flank_blocked[:] = False
    assert not run_closed_loop(blind, spawns, max_steps=900, budget=6).success.any()
    assert run_closed_loop(ReapPlanner(ARENA, ReapConfig(lag_lookahead=0.0)), spawns,
                           max_steps=900, budget=6).success.all()
