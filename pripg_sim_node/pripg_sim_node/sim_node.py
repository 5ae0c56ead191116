"""`ros2 run pripg_sim_node sim`: the navigation vector env as a lock-step ROS 2 node.

Each ActionBatch (step k) steps all B environments once; the node then publishes, in this
order, the privileged state (step k+1, planner only) and the learner observation batch
(step k+1). An ActionBatch with reset=true resets every environment and answers with step 0.
The arena geometry is published latched on the privileged arena topic (again when per-episode
obstacle randomization changes it). Bad action batches (wrong step, size, NaN/inf) are logged
and do not step the environments. The service pripg/sim_state (pripg_msgs/SimState) saves and
restores every env's state (the learner's checkpoint holds it); the node keeps the state before
its last step too, for a learner that lost the answer to its last action. The node holds no
algorithm: the env is pripg_sim_node's vector_env.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
from collections.abc import Sequence

import numpy as np
from rclpy.node import Node

from pripg_core import topics
from pripg_core.arena import load_arena
from pripg_core.task import TaskConfig
from pripg_ros import codecs, entry, executors, markers, parameters, qos
from pripg_ros.live_viz import LiveMarkers

from . import env_state
from .env_state import EnvStateError
from .vector_env import NavigationVectorEnv, make_vector_env

TICK_ENV = "PRIPG_GO2_TICK"  # go2_mujoco.TICK_ENV (not imported here: it loads MuJoCo)
# The node's own flags, ROS parameters of the same names (config/sim.yaml).
PARAMETERS = ["backend", "num_envs", "seed", "tick", "viz_rate", "executor", "arena_file"]
# Flags that set the TaskConfig field of the same name. Every TaskConfig field is a ROS parameter
# of its own name too (the arena's as arena.<field>; arena.obstacles flattened x0, y0, x1, ...).
TASK_FLAGS = ["randomize_obstacles", "obstacle_jitter", "t_max"]
RANGES = {"num_envs": (1, None), "viz_rate": (0.0, None)}
TASK_RANGES = {"control_dt": (0.0, None), "t_max": (1, None), "fall_height": (0.0, None),
               "obstacle_jitter": (0.0, None), "yaw_rate_limit": (0.0, None),
               "arena.obstacle_radius": (0.0, None), "arena.goal_radius": (0.0, None),
               "arena.robot_radius": (0.0, None), "arena.spawn_clearance": (0.0, None)}


class SimNode(Node):
    def __init__(self, flags: argparse.Namespace) -> None:
        super().__init__("pripg_sim")
        from pripg_msgs.msg import ActionBatch, ArenaGeometry, ObservationBatch, PrivilegedStateBatch
        from pripg_msgs.srv import SimState

        parameters.declare_flags(self, flags, build_parser(), PARAMETERS, ranges=RANGES)
        task = dataclasses.replace(TaskConfig(), **{name: getattr(flags, name) for name in TASK_FLAGS})
        if flags.arena_file:  # the arena file's geometry; arena.* parameters still override it
            task = dataclasses.replace(task, arena=load_arena(flags.arena_file))
        config = parameters.declare_config(self, task, ranges=TASK_RANGES)
        parameters.warn_unused_overrides(self)
        self.executor_kind = flags.executor  # entry.spin_until_stopped spins on it
        backend_kwargs = {}
        if flags.backend == "mujoco":
            from .go2_mujoco import Go2Config

            backend_kwargs["go2"] = Go2Config(control_dt=config.control_dt, fall_height=config.fall_height,
                                              tick=flags.tick)
        self.env: NavigationVectorEnv = make_vector_env(flags.backend, flags.num_envs, seed=flags.seed, config=config,
                                                        **backend_kwargs)
        seed = flags.seed
        self.step_count = 0
        self.arena_version = 0
        self._msgs = (ObservationBatch, PrivilegedStateBatch)
        self.obs_pub = self.create_publisher(ObservationBatch, topics.OBSERVATION, qos.BATCH_QOS)
        self.state_pub = self.create_publisher(PrivilegedStateBatch, topics.PRIVILEGED_STATE, qos.BATCH_QOS)
        self.arena_pub = self.create_publisher(ArenaGeometry, topics.PRIVILEGED_ARENA, qos.LATCHED_QOS)
        self.create_subscription(ActionBatch, topics.ACTION, self.on_action, qos.BATCH_QOS)
        self._ops = SimState.Request
        self.previous: tuple[int, dict] | None = None  # (step, env snapshot) before the last step
        self.create_service(SimState, topics.SIM_STATE, self.on_sim_state)
        self.paths = markers.RecentPaths(self.env.num_envs)  # live markers (viz_rate)
        self._reset(seed)
        self.viz = LiveMarkers(self, topics.VIZ, flags.viz_rate, self._markers)
        tick = ""
        if flags.backend == "mujoco":
            tick = " (compiled tick)" if self.env.backend.compiled is not None else " (Python tick)"
        self.get_logger().info(
            f"{self.env.num_envs} envs on the {type(self.env.backend).__name__} backend{tick}; waiting for "
            f"{self.resolve_topic_name(topics.ACTION)}"
        )

    # ---------------------------------------------------------------------------- steps
    def _reset(self, seed: int | None) -> None:
        obs, _ = self.env.reset(seed=seed)
        self.step_count = 0
        self.previous = None
        self._publish_arena()
        b = self.env.num_envs
        zeros = np.zeros(b)
        self._publish(obs, obs, zeros, np.zeros(b, bool), np.zeros(b, bool),
                      np.zeros(b, np.uint8), {}, np.ones(b, bool))

    def on_action(self, msg) -> None:
        if msg.reset:
            self._reset(int(msg.seed) if msg.seed >= 0 else None)
            return
        b = self.env.num_envs
        try:
            if msg.num_envs != b or msg.action_dim != 2:
                raise ValueError(f"batch is {msg.num_envs} x {msg.action_dim}, this sim has {b} x 2")
            if msg.step != self.step_count:
                raise ValueError(f"action for step {msg.step}, the sim is at step {self.step_count}")
            actions = codecs.read_f32(msg.action, (b, 2))
            if not np.isfinite(actions).all():
                raise ValueError("actions contain NaN or inf")
        except ValueError as err:
            self.get_logger().error(f"bad action batch ignored, no step: {err}")
            return
        self.previous = (self.step_count, self.env.snapshot())
        obs, reward, terminated, truncated, info = self.env.step(actions)
        self.step_count += 1
        ended = info["ended"]
        if ended.any() and self.env.config.randomize_obstacles:
            self._publish_arena()
        self._publish(obs, info["final_obs"], reward, terminated, truncated,
                      info["outcome"], info if ended.any() else {}, ended)

    # ---------------------------------------------------------------- save / restore
    def on_sim_state(self, request, response):
        """pripg/sim_state (pripg_msgs/SimState): GET the packed state at request.step (the
        current step or the one before the last; -1: current), or SET one and publish that
        step's privileged state and observation again (the planner needs the state)."""
        response.num_envs = self.env.num_envs
        try:
            if request.op == self._ops.GET:
                step, snap = self._state_at(int(request.step))
                response.state = env_state.pack(snap)
            elif request.op == self._ops.SET:
                if request.step < 0:
                    raise EnvStateError(f"SET needs the state's step, got {request.step}")
                self.env.restore(env_state.unpack(bytes(request.state)))
                step = self.step_count = int(request.step)
                self.previous = None
                self._publish_restored()
                self.get_logger().info(f"envs restored at step {step}")
            else:
                raise EnvStateError(f"unknown op {request.op} (GET {self._ops.GET}, SET {self._ops.SET})")
        except EnvStateError as err:
            self.get_logger().error(f"sim state request refused: {err}")
            response.ok, response.message, response.step = False, str(err), self.step_count
            return response
        response.ok, response.step = True, step
        return response

    def _state_at(self, step: int) -> tuple[int, dict]:
        if step in (-1, self.step_count):
            return self.step_count, self.env.snapshot()
        if self.previous is not None and self.previous[0] == step:
            return self.previous
        raise EnvStateError(f"no state for step {step}: the sim is at step {self.step_count} and keeps "
                            "only that one and the one before")

    def _publish_restored(self) -> None:
        """After a restore: the arena and the current step's messages, as episode starts (a
        planner drops its warm starts)."""
        self._publish_arena()
        b = self.env.num_envs
        obs, zeros = self.env.observation(), np.zeros(b)
        self._publish(obs, obs, zeros, np.zeros(b, bool), np.zeros(b, bool), np.zeros(b, np.uint8), {},
                      np.ones(b, bool))

    def destroy_node(self) -> None:
        self.env.close()
        super().destroy_node()

    # -------------------------------------------------------------------------- output
    def _markers(self) -> list:
        """Live markers: the arena, each robot's heading and recent path (pripg_ros.markers)."""
        priv = self.env.privileged()
        arenas = self.env.arenas if self.env.config.randomize_obstacles else [self.env.arena]
        return (markers.arena_markers(arenas) + markers.robot_markers(priv.position, priv.yaw)
                + markers.path_markers(self.paths.paths()))

    def _publish_arena(self) -> None:
        arenas = self.env.arenas if self.env.config.randomize_obstacles else [self.env.arena]
        msg = codecs.arena_to_msg(arenas, self.arena_version)
        codecs.stamp(self, msg.header)
        self.arena_pub.publish(msg)
        self.arena_version += 1

    def _publish(self, obs, final_obs, reward, terminated, truncated, outcome, ep, episode_start) -> None:
        observation_cls, state_cls = self._msgs
        b = self.env.num_envs
        priv = self.env.privileged()
        state = state_cls()
        codecs.stamp(self, state.header)
        state.step = self.step_count
        state.num_envs = b
        state.position = codecs.f32(priv.position)
        state.yaw = codecs.f32(priv.yaw)
        state.episode_start = [bool(v) for v in episode_start]
        state.state_dim = priv.full_state.shape[1]
        state.full_state = codecs.f32(priv.full_state)
        self.paths.append(priv.position, episode_start)
        self.state_pub.publish(state)  # before the observation: the planner needs it first

        msg = observation_cls()
        codecs.stamp(self, msg.header)
        msg.step = self.step_count
        msg.num_envs = b
        msg.obs_dim = obs.shape[1]
        msg.observation = codecs.f32(obs)
        msg.final_observation = codecs.f32(final_obs)
        msg.reward = codecs.f32(reward)
        msg.terminated = [bool(v) for v in terminated]
        msg.truncated = [bool(v) for v in truncated]
        msg.outcome = np.asarray(outcome, np.uint8).tobytes()
        if ep:
            msg.episode_return = codecs.f32(np.nan_to_num(ep["episode_return"]))
            msg.episode_length = codecs.u32(ep["episode_length"])
            msg.path_length = codecs.f32(np.nan_to_num(ep["path_length"]))
            goal = np.asarray(self.env.arena.goal)
            msg.spawn_distance = codecs.f32(np.nan_to_num(np.linalg.norm(ep["spawn"] - goal, axis=-1)))
        else:
            zeros = np.zeros(b)
            msg.episode_return = msg.path_length = msg.spawn_distance = codecs.f32(zeros)
            msg.episode_length = codecs.u32(zeros)
        self.obs_pub.publish(msg)


def build_parser() -> argparse.ArgumentParser:
    task = TaskConfig()
    parser = argparse.ArgumentParser(
        prog="ros2 run pripg_sim_node sim",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
        description="Lock-step navigation envs (paper Section VI): learner observations on "
        f"{topics.OBSERVATION}, actions on {topics.ACTION}, planner state and arena on "
        f"{topics.PRIVILEGED_PREFIX}*. ROS parameters of the same names override the flags, and every "
        "TaskConfig field is a parameter too (`ros2 param describe`; all of them: config/sim.yaml, "
        "`--ros-args --params-file config/sim.yaml`).",
    )
    parser.add_argument("--backend", choices=["mujoco", "kinematic"], default="mujoco",
                        help="the MuJoCo Go2 under its walking policy, or the kinematic model of the same "
                        "interface")
    parser.add_argument("--num-envs", dest="num_envs", type=int, default=8,
                        help="environments B stepped per action batch")
    parser.add_argument("--seed", type=int, default=0, help="seed of the start-up reset (spawns)")
    parser.add_argument("--randomize-obstacles", dest="randomize_obstacles", action="store_true",
                        help="move every cylinder by up to --obstacle-jitter per episode (a harder POMDP)")
    parser.add_argument("--obstacle-jitter", dest="obstacle_jitter", type=float, default=task.obstacle_jitter,
                        help="half-width of the uniform per-axis obstacle displacement (m)")
    parser.add_argument("--t-max", dest="t_max", type=int, default=task.t_max,
                        help="T_max, episode time limit in steps (a truncation)")
    parser.add_argument("--arena", dest="arena_file", default="", metavar="FILE",
                        help="arena file (walls, cylinders, goal, spawn region; config/arena_paper.yaml is the "
                        "paper's, the default); the arena.* parameters override its fields")
    parser.add_argument("--tick", choices=["auto", "compiled", "python"], default=os.environ.get(TICK_ENV, "auto"),
                        help="MuJoCo control tick: compiled C (python -m pripg_sim_node.go2_tick builds it), "
                        f"Python, or auto: compiled where it is built; ${TICK_ENV} overrides the default")
    parser.add_argument("--viz-rate", dest="viz_rate", type=float, default=5.0,
                        help=f"Hz of the live markers on {topics.VIZ} (arena, robots, recent paths; "
                        "published only while someone subscribes), 0: off (default: %(default)s)")
    executors.add_executor_flag(parser)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    return entry.run_node("sim", SimNode, build_parser(), argv)
