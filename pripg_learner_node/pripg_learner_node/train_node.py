"""`ros2 run pripg_learner_node train`: P2P-SAC (or a baseline) through the ROS 2 node graph.

Graph mode (default): the learner drives one or more sim nodes over their public topics and
asks their planners over the plan service; it never subscribes to a privileged topic. Sim and
planner nodes that are not running are started as child processes and stopped at the end.
In-process mode (--in-process): the same Runner and agent with the env and REAP planner as
Python objects, no ROS: for sweeps, and to measure what the graph costs.

The training loop, algorithms, logging and checkpoints are runner.Runner's; this file maps
flags to a RunConfig and wires the env and planner_fn.
"""

from __future__ import annotations

import argparse

import json
import logging
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from .config import ALGORITHMS, RunConfig

log = logging.getLogger("pripg_learner_node.train")

# The CPU protocol: about 30 minutes on a 2-core machine, through all three schedule phases.
CPU_PROTOCOL = dict(total_steps=300_000, plateau_steps=80_000, anneal_steps=20_000, num_envs=8,
                    eval_every=25_000, eval_episodes=16, learning_starts=2_000)
# The paper's budget (Section VI-B/C): T_p = 1e5, 1M-step curves.
PAPER_PROTOCOL = dict(total_steps=1_000_000, plateau_steps=100_000, anneal_steps=0, num_envs=8,
                      eval_every=50_000, eval_episodes=10, learning_starts=5_000)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="ros2 run pripg_learner_node train",
        description="Train P2P-SAC (paper Algorithm 1) or a baseline on the Go2 arena. Defaults: "
        "the CPU protocol (P2P-SAC, MuJoCo Go2, 8 envs, 300k env steps: plateau T_p = 80k, annealing "
        "T_d = 20k, then maturity; about 10 min on the 2-core development CPU); --paper gives the paper's budget (1M, T_p = 1e5, T_d = 0).",
    )
    p.add_argument("--algo", choices=ALGORITHMS, default="p2p_sac")
    p.add_argument("--backend", choices=["mujoco", "kinematic"], default="mujoco")
    p.add_argument("--num-envs", type=int, default=None, help="envs per sim node (default 8)")
    p.add_argument("--steps", type=int, default=None, help="total env steps (default 300k; --paper 1M)")
    p.add_argument("--plateau-steps", type=int, default=None, help="T_p of the maturity schedule")
    p.add_argument("--anneal-steps", type=int, default=None, help="T_d of the maturity schedule (paper: 0)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", default="auto", help="cpu, cuda or auto (CUDA when present)")
    p.add_argument("--out", default=None, help="run folder (default runs/<algo>-<backend>-s<seed>-<time>)")
    p.add_argument("--resume", default=None, metavar="DIR", help="continue the run in DIR exactly")
    p.add_argument("--paper", action="store_true", help="the paper's budget (1M steps, T_p = 1e5)")
    p.add_argument("--eval-every", type=int, default=None, help="env steps between evaluations")
    p.add_argument("--eval-episodes", type=int, default=None)
    p.add_argument("--torch-threads", type=int, default=1,
                   help="torch threads (default 1: the sim and planner nodes need the other core; 0: torch's default)")
    p.add_argument("--update-kernel", choices=["auto", "compiled", "python"], default=None,
                   help="the SAC update: compiled C on a CPU, or the Python one (default auto: "
                   "compiled where it applies; either can continue the other's run)")
    p.add_argument("--in-process", action="store_true", help="no ROS: env and planner in this process")
    p.add_argument("--no-planner", action="store_true", help="do not use or start a planner (h = 0)")
    p.add_argument("--sim-namespaces", nargs="+", default=[""], metavar="NS",
                   help="namespaces of the sim nodes to train on (default: the root namespace)")
    p.add_argument("--discovery-timeout", type=float, default=3.0,
                   help="seconds to look for running sim/planner nodes before starting them")
    p.add_argument("--step-timeout", type=float, default=30.0,
                   help="seconds a sim may take to answer one step before training stops")
    p.add_argument("--plan-timeout", type=float, default=0.5,
                   help="seconds to wait for the planner; later answers count as h = 0")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--record", nargs="?", const="", default=None, metavar="DIR",
                   help="record the training graph's topics (public and privileged, by a separate "
                   "recorder process) to a rosbag2 MCAP bag (default DIR: <run>/bag)")
    return p


def run_config(flags: argparse.Namespace) -> RunConfig:
    proto = PAPER_PROTOCOL if flags.paper else CPU_PROTOCOL
    pick = lambda value, key: proto[key] if value is None else value  # noqa: E731
    config = RunConfig(
        algo=flags.algo,
        total_steps=pick(flags.steps, "total_steps"),
        seed=flags.seed,
        device=flags.device,
        num_envs=pick(flags.num_envs, "num_envs"),
        eval_every=pick(flags.eval_every, "eval_every"),
        eval_episodes=pick(flags.eval_episodes, "eval_episodes"),
        torch_threads=flags.torch_threads,
        progress=not flags.no_progress,
        run_dir=flags.out or flags.resume or time.strftime(f"runs/{flags.algo}-{flags.backend}-s{flags.seed}-%Y%m%d-%H%M%S"),
    )
    config.sac.learning_starts = proto["learning_starts"]
    sched = config.p2p.schedule
    sched.plateau_steps = pick(flags.plateau_steps, "plateau_steps")
    sched.anneal_steps = pick(flags.anneal_steps, "anneal_steps")
    if flags.plateau_steps is not None or not flags.paper:  # Accel. SAC follows the same budget
        scale = sched.plateau_steps / PAPER_PROTOCOL["plateau_steps"]
        accel = config.accel.schedule
        accel.plateau_steps = sched.plateau_steps
        accel.anneal_steps = int(round(accel.anneal_steps * scale))
    return RunConfig.from_dict(config.to_dict())  # validates


def _in_process(config: RunConfig, flags: argparse.Namespace):
    from pripg_planner_node.reap import ReapPlanner
    from pripg_sim_node.vector_env import make_vector_env

    from .runner import Runner, reap_planner_fn

    env = make_vector_env(flags.backend, config.num_envs, seed=config.seed)
    eval_env = make_vector_env(flags.backend, min(config.num_envs, config.eval_episodes), seed=config.seed + 1)
    planner = None if flags.no_planner else ReapPlanner(env.arena)
    return Runner(config, env, None if planner is None else reap_planner_fn(planner), eval_env,
                  planner_reset=None if planner is None else planner.reset)


def _start_recording(node, executor, launcher, env, flags: argparse.Namespace, config: RunConfig) -> None:
    """A recorder child process for every graph topic of every sim namespace, plus metrics."""
    from pripg_core import topics
    from pripg_bag.bag_io import record_command

    from .graph_launcher import wait_for_recorder
    from .ros_vector_env import namespaced_topic

    names = [topics.OBSERVATION, topics.ACTION, topics.PRIVILEGED_STATE, topics.PRIVILEGED_ARENA]
    recorded = [namespaced_topic(ns, name) for ns in flags.sim_namespaces for name in names] + ["/" + topics.METRICS]
    bag = Path(flags.record or Path(config.run_dir) / "bag")
    if bag.exists():
        raise ValueError(f"--record {bag}: already exists (a bag is never overwritten)")
    argv = record_command(bag, recorded, stop_with_parent=True,
                          custom_data={"pripg.run_dir": str(config.run_dir), "pripg.algo": config.algo})
    launcher.start_argv("recorder", argv)
    for topic in recorded[:-1]:  # every topic that has a publisher now (metrics may have none)
        wait_for_recorder(node, executor, topic, 30.0, launcher)
    deadline = time.monotonic() + 30.0  # and our own action publishers have matched it
    while any(sim.publisher.get_subscription_count() < 2 for sim in env.sims):
        if time.monotonic() > deadline:
            raise RuntimeError("the recorder did not match the action publisher within 30 s")
        executor.spin_once(timeout_sec=0.05)
    node.get_logger().info(f"recording {len(recorded)} topics to {bag}")


def _metrics_publisher(node, config: RunConfig):
    """A MetricsWriter sink that publishes every train/eval row as pripg_msgs/TrainingMetrics."""
    import math

    from pripg_msgs.msg import TrainingMetrics

    from pripg_core import topics
    from pripg_ros import codecs, qos

    pub = node.create_publisher(TrainingMetrics, topics.METRICS, qos.BATCH_QOS)
    run_id = Path(config.run_dir).name

    def publish(group: str, env_step: int, row: dict) -> None:
        items = [(f"{group}/{k}", float(v)) for k, v in row.items()
                 if k != "env_steps" and not math.isnan(float(v))]
        msg = TrainingMetrics(run_id=run_id, env_step=int(env_step), update_step=int(row.get("updates", 0)),
                              names=[k for k, _ in items], values=[v for _, v in items])
        codecs.stamp(node, msg.header)
        pub.publish(msg)
    return publish


def _train_graph(config: RunConfig, flags: argparse.Namespace, ros_argv: list[str]) -> dict:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from pripg_sim_node.vector_env import make_vector_env

    from .graph_launcher import GraphLauncher, ensure_graph
    from .ros_vector_env import RosPlanner, RosVectorEnv
    from .runner import Runner

    rclpy.init(args=ros_argv)
    node = rclpy.create_node("pripg_learner")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    launcher = GraphLauncher(Path(config.run_dir) / "nodes")
    try:
        env = RosVectorEnv(node, executor, flags.sim_namespaces, timeout=flags.step_timeout)
        sim_args = ["--backend", flags.backend, "--num-envs", str(config.num_envs)]
        started = ensure_graph(launcher, env, flags.sim_namespaces, sim_args, [], flags.discovery_timeout,
                               start_timeout=120.0, need_planner=not flags.no_planner)
        node.get_logger().info(f"graph ready (started: {', '.join(started) or 'nothing, all running'})")
        if flags.record is not None:
            _start_recording(node, executor, launcher, env, flags, config)
        eval_env = make_vector_env(flags.backend, min(config.num_envs, config.eval_episodes), seed=config.seed + 1)
        planner_fn = None if flags.no_planner else RosPlanner(env, timeout=flags.plan_timeout)
        env.reset(seed=config.seed)  # learns the batch size of every sim
        config.num_envs = env.num_envs
        runner = Runner(config, env, planner_fn, eval_env, metrics_sinks=(_metrics_publisher(node, config),))
        result = runner.train(resume=bool(flags.resume))
        if planner_fn is not None:
            result["planner_unanswered_steps"] = planner_fn.unanswered_steps
        return result
    finally:
        launcher.stop()
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()


def main(argv: Sequence[str] | None = None) -> int:
    from rclpy.utilities import remove_ros_args

    full = list(sys.argv if argv is None else argv)
    flags = build_parser().parse_args(remove_ros_args(full)[1:])
    logging.basicConfig(level=logging.INFO, format="[%(levelname)s] [%(name)s]: %(message)s")
    try:
        if flags.resume:
            resume_cfg = Path(flags.resume) / "config.json"
            if not resume_cfg.is_file():
                raise ValueError(f"--resume {flags.resume}: no config.json there (not a run folder)")
            config = RunConfig.from_dict(json.loads(resume_cfg.read_text()))
            config.total_steps = flags.steps or config.total_steps
            config.run_dir = flags.resume
        else:
            config = run_config(flags)
        if flags.update_kernel is not None:
            config.sac.update_kernel = flags.update_kernel
        if flags.in_process:
            runner = _in_process(config, flags)
            result = runner.train(resume=bool(flags.resume))
        else:
            result = _train_graph(config, flags, full)
    except (ValueError, RuntimeError, FileNotFoundError) as err:
        print(f"train: error: {err}", file=sys.stderr)
        return 2
    summary = {k: v for k, v in result.items() if k != "recent"} | {"recent": result.get("recent", {})}
    print(json.dumps({"run_dir": config.run_dir, **summary}, default=float))
    return 0



