"""PlannerAgent, REAP as both training paths use it: u_dagger in the paper's action box (the
body-frame clip), the wire's precision, and warm starts that a restored agent plans from exactly."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pripg_core import packed_state
from pripg_core.arena import Arena
from pripg_planner_node.config import ReapConfig
from pripg_planner_node.planner_agent import PlannerAgent, PlannerStateError, u_dagger, unpack
from pripg_planner_node.reap import PlanResult

ARENA = Arena()


def _result(u_world: np.ndarray, yaw: np.ndarray) -> PlanResult:
    from pripg_core.frames import world_to_body

    b = len(u_world)
    return PlanResult(u_world=u_world, u_body=world_to_body(u_world, yaw), valid=np.ones(b, bool),
                      iterations=np.zeros(b, np.int64), compute_time_s=0.0, u_sequence=np.zeros((b, 30)))


def test_u_dagger_is_the_papers_map_at_the_reference_heading_and_stays_in_the_box():
    corner = np.array([[0.5, 0.5], [-0.5, 0.5], [0.3, -0.1]])
    at_ref = u_dagger(_result(corner, np.full(3, math.pi / 2)), 0.5)
    np.testing.assert_allclose(at_ref, np.stack([corner[:, 1], -corner[:, 0]], 1), atol=1e-7)  # (u_y, -u_x)
    assert at_ref.dtype == np.float32
    tilted = _result(corner, np.full(3, math.pi / 2 + 0.2))  # the yaw hold 0.2 rad off
    assert np.abs(tilted.u_body).max() > 0.58  # the rotated box's corner: 0.5 (cos 0.2 + sin 0.2)
    clipped = u_dagger(tilted, 0.5)
    assert np.abs(clipped).max() == np.float32(0.5)
    np.testing.assert_array_equal(clipped[2], tilted.u_body[2].astype(np.float32))  # inside: untouched


def _spawns(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.stack([rng.uniform(-1.0, 1.0, n), rng.uniform(-1.8, -1.4, n)], 1)


def _roll(agent: PlannerAgent, z: np.ndarray, steps: int, starts: dict[int, np.ndarray] | None = None):
    """Single-integrator closed loop on REAP's own world input; the answers per step."""
    out = []
    for k in range(steps):
        if starts and k in starts:
            agent.reset(starts[k])
        result = agent.plan(z, np.full(len(z), math.pi / 2))
        out.append((agent.u_dagger(result), result.valid.copy(), result.iterations.copy()))
        z = z + 0.02 * result.u_world
    return z, out


def _assert_same(a, b):
    for x, y in zip(a, b):
        for u, v in zip(x, y):
            np.testing.assert_array_equal(u, v)


@pytest.mark.parametrize("lag", [0.2, 0.0])
def test_a_restored_agent_plans_exactly_as_the_original(lag):
    config = ReapConfig(lag_lookahead=lag, max_iterations=3)  # a short budget: the warm start matters
    agent = PlannerAgent([ARENA], config)
    z, _ = _roll(agent, _spawns(4, 1), 40, {25: np.array([False, True, False, False])})
    saved = agent.state()
    assert isinstance(saved, bytes)
    _, expected = _roll(agent, z, 30)
    other = PlannerAgent([ARENA], config)
    _roll(other, _spawns(4, 9), 5)  # somewhere else
    other.set_state(saved)
    _, again = _roll(other, z, 30)
    _assert_same(again, expected)
    _, cold = _roll(PlannerAgent([ARENA], config), z, 30)
    # the warm start matters: a cold planner's answers or iteration counts differ
    assert any(not np.array_equal(u, v) for c, e in zip(cold, expected) for u, v in zip(c, e))


def test_per_env_arenas_keep_one_planner_each():
    moved = Arena(obstacles=tuple((x + 0.1, y) for x, y in Arena().obstacles))
    agent = PlannerAgent([ARENA, moved, ARENA], ReapConfig(max_iterations=3))
    assert agent.per_env and len(agent.planners) == 3
    z, _ = _roll(agent, _spawns(3, 2), 10)
    other = PlannerAgent([ARENA, moved, ARENA], ReapConfig(max_iterations=3))
    other.set_state(agent.state())
    _assert_same(_roll(other, z, 10)[1], _roll(agent, z, 10)[1])
    with pytest.raises(PlannerStateError, match="planner state of 3 planners, these envs have 1"):
        PlannerAgent([ARENA]).set_state(agent.state())


def test_plans_from_the_wire_precision():
    agent, wire = PlannerAgent([ARENA], ReapConfig(lag_lookahead=0.0)), PlannerAgent([ARENA], ReapConfig(lag_lookahead=0.0))
    z = _spawns(3, 4) + 1e-9  # not a float32
    a = agent.plan(z, np.full(3, math.pi / 2 + 1e-9))
    b = wire.plan(z.astype(np.float32), np.full(3, math.pi / 2, np.float32))
    np.testing.assert_array_equal(a.u_world, b.u_world)


def test_bad_planner_states_are_one_line_errors():
    agent = PlannerAgent([ARENA])
    _roll(agent, _spawns(2, 3), 3)
    before = agent.state()
    with pytest.raises(PlannerStateError, match=r"^not a packed planner state \(no .npz archive\)$"):
        agent.set_state(b"junk")
    with pytest.raises(PlannerStateError, match="^not a pripg-planner-state-v1 planner state$"):
        agent.set_state(packed_state.pack({"x": 1}, "pripg-sim-state-v1"))
    no_lag = PlannerAgent([ARENA], ReapConfig(lag_lookahead=0.0))
    with pytest.raises(PlannerStateError, match="lag compensation"):
        no_lag.set_state(before)
    other_horizon = PlannerAgent([ARENA], ReapConfig(horizon=10))
    _roll(other_horizon, _spawns(2, 3), 1)
    with pytest.raises(PlannerStateError, match="warm start u"):
        agent.set_state(other_horizon.state())
    kept = unpack(agent.state())["planners"][0]  # a refused state changes nothing
    for key, value in unpack(before)["planners"][0]["warm"].items():
        np.testing.assert_array_equal(kept["warm"][key], value)


@pytest.mark.parametrize("jitter", [0.0, 0.0137])
def test_the_in_process_arena_is_the_one_the_node_receives(jitter):
    """wire_arena(arena) is the arena the planner node reads from the serialized ArenaGeometry."""
    from rclpy.serialization import deserialize_message, serialize_message

    from pripg_msgs.msg import ArenaGeometry
    from pripg_planner_node.planner_agent import wire_arena
    from pripg_ros import codecs

    arena = Arena(obstacles=tuple((x + jitter, y - jitter) for x, y in Arena().obstacles), goal_radius=0.3 + jitter)
    wire = deserialize_message(serialize_message(codecs.arena_to_msg([arena], version=0)), ArenaGeometry)
    [received] = codecs.arenas_from_msg(wire)
    assert received == wire_arena(arena) and wire_arena(received) == received
    assert PlannerAgent([arena]).planners[0].arena == received
