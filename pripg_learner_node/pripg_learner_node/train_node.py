"""`ros2 run pripg_learner_node train`: P2P-SAC (or a baseline) through the ROS 2 node graph.

Graph mode (default): the learner drives one or more sim nodes over their public topics and
asks their planners over the plan service; it never subscribes to a privileged topic. Sim and
planner nodes that are not running are started as child processes and stopped at the end.
In-process mode (--in-process): the same Runner and agent with the env and REAP planner as
Python objects, no ROS: for sweeps, and to measure what the graph costs.

The training loop, algorithms, logging and checkpoints are runner.Runner's; this file resolves
the configuration (a protocol file of config/, the flags, --set: RunConfig, ReapConfig and
TaskConfig) and wires the env and planner_fn.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from rclpy.node import Node

from pripg_core import config_io
from pripg_core.atomic_file import write_text_atomically
from pripg_learner_node.config import ALGORITHMS, BACKENDS, EXECUTOR_KINDS, PIN_MODES, GraphConfig, RunConfig
from pripg_learner_node.ros import cpu_pinning
from pripg_ros import entry, executors

log = logging.getLogger("pripg_learner_node.train")

# A protocol file (config/*.yaml) and a run's config.json: RunConfig fields at the top, the
# planner's ReapConfig under `reap`, the task's TaskConfig under `task`; scripts/
# reproduce_results.py reads its own section, `reproduce`, which train ignores.
REPRODUCE_SECTION = "reproduce"
DEFAULT_PROTOCOL, PAPER_PROTOCOL = "cpu", "paper"
# Seconds after the reset that the learner waits for the planner's first plans (the arena may
# reach the planner node after the first state; RosPlanner.wait_until_planning).
PLANNER_READY_TIMEOUT = 10.0
GRAPH_SECTION = "graph"  # GraphConfig: how train runs (backend, the node graph, or in-process)
# Every flag but --config, --paper, --set, --resume and --print-config is an alias of one key of
# the configuration (flag dest -> dotted key); the help prints the key and its default.
FLAG_KEYS = {"algo": "algo", "steps": "total_steps", "num_envs": "num_envs", "seed": "seed",
             "device": "device", "eval_every": "eval_every", "eval_episodes": "eval_episodes",
             "torch_threads": "torch_threads", "update_kernel": "sac.update_kernel",
             "plateau_steps": "p2p.schedule.plateau_steps", "anneal_steps": "p2p.schedule.anneal_steps",
             "out": "run_dir", "progress": "progress",
             "backend": "graph.backend", "in_process": "graph.in_process", "planner": "graph.planner",
             "sim_namespaces": "graph.sim_namespaces", "discovery_timeout": "graph.discovery_timeout",
             "step_timeout": "graph.step_timeout", "plan_timeout": "graph.plan_timeout",
             "pin_cpus": "graph.pin_cpus", "executor": "graph.executor", "record": "graph.record"}
# What a flag may still change on --resume: how the run is driven, not what it learns.
RESUME_FLAGS = {"steps", "update_kernel", "progress", "torch_threads", "device",
                *(d for d, k in FLAG_KEYS.items() if k.startswith("graph."))}


def _default_values() -> dict[str, Any]:
    """Dotted key -> value of the default protocol (what the help shows as each flag's default)."""
    try:
        data = config_io.load_yaml(find_protocol(DEFAULT_PROTOCOL))
        data.pop(REPRODUCE_SECTION, None)
        configs = default_configs().merge(data)
    except (ValueError, OSError):  # no protocol file found: the dataclasses' own defaults
        configs = default_configs()
    return _flatten(configs.to_dict())


def _flatten(data: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in data.items():
        if isinstance(value, dict):
            out.update(_flatten(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="ros2 run pripg_learner_node train",
        description="Train P2P-SAC (paper Algorithm 1) or a baseline on the Go2 arena. Defaults: the CPU "
        "protocol, config/cpu.yaml (P2P-SAC, MuJoCo Go2, 8 envs, 300k env steps); --paper gives the paper's "
        "(config/paper.yaml). Every flag below [in brackets] is an alias of a configuration key, which --set "
        "and a protocol file also reach. Precedence: the protocol file < these flags < --set. --print-config "
        "prints the resolved configuration; each run writes it to its config.json.",
    )
    defaults = _default_values()

    def alias(*names: str, dest: str, text: str, **kwargs: Any) -> None:
        key = FLAG_KEYS[dest]
        shown = "" if dest == "out" else f"; default: {defaults.get(key)!r}"  # run_dir: named per run
        p.add_argument(*names, dest=dest, default=None, help=f"{text} [{key}{shown}]", **kwargs)

    p.add_argument("--config", default=None, metavar="FILE",
                   help="protocol file: a path, or the name of one in the installed config folder "
                   "(smoke, cpu, paper; default: cpu)")
    p.add_argument("--arena", default=None, metavar="FILE",
                   help="arena file (walls, cylinders, goal, spawn region) for the sim, the planner and the "
                   "policy file (default: the protocol's task.arena, the paper's: config/arena_paper.yaml)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override any key of the run (sac.batch_size=128), the planner (reap.max_iterations=5), "
                   "the task (task.arena.goal_radius=0.25) or the graph (graph.plan_timeout=1.0); VALUE is "
                   "YAML, checked against the field's type; repeatable")
    p.add_argument("--paper", action="store_true", help="the paper's protocol: --config paper")
    p.add_argument("--resume", default=None, metavar="DIR",
                   help="continue the run in DIR exactly (its config.json); only the flags of how it runs "
                   "(--steps, --update-kernel, --torch-threads, --device, --no-progress and the graph's) may change")
    p.add_argument("--print-config", action="store_true",
                   help="print the resolved configuration as YAML (what --config reads back) and exit")
    alias("--algo", dest="algo", choices=ALGORITHMS, text="learner")
    alias("--steps", dest="steps", type=int, text="total env steps")
    alias("--num-envs", dest="num_envs", type=int, text="envs per sim node")
    alias("--seed", dest="seed", type=int, text="seeds python, numpy, torch and the envs")
    alias("--device", dest="device", text="cpu, cuda or auto (CUDA when present)")
    alias("--eval-every", dest="eval_every", type=int, text="env steps between evaluations")
    alias("--eval-episodes", dest="eval_episodes", type=int, text="episodes per evaluation")
    alias("--torch-threads", dest="torch_threads", type=int,
          text="torch threads (1 leaves the other core to the sim and planner nodes; 0: torch's default)")
    alias("--update-kernel", dest="update_kernel", choices=["autograd", "manual", "compiled", "auto", "python"],
          text="the SAC update: autograd (the reference), manual, compiled (C, CPU only) or auto; same math")
    alias("--plateau-steps", dest="plateau_steps", type=int,
          text="T_p of the maturity schedule; Accelerated SAC's plateau follows, keeping its T_d / T_p")
    alias("--anneal-steps", dest="anneal_steps", type=int, text="T_d of the maturity schedule")
    alias("--out", dest="out", text="run folder (unset: runs/<algo>-<backend>-s<seed>-<time>)")
    alias("--no-progress", dest="progress", action="store_const", const=False, text="no progress bar")
    alias("--backend", dest="backend", choices=BACKENDS, text="the MuJoCo Go2 or the kinematic model")
    alias("--in-process", dest="in_process", action="store_const", const=True,
          text="no ROS: env and planner in this process")
    alias("--no-planner", dest="planner", action="store_const", const=False,
          text="do not use or start a planner (h = 0)")
    alias("--sim-namespaces", dest="sim_namespaces", nargs="+", metavar="NS",
          text="namespaces of the sim nodes to train on ('' is the root namespace)")
    alias("--discovery-timeout", dest="discovery_timeout", type=float,
          text="seconds to look for running sim/planner nodes before starting them")
    alias("--step-timeout", dest="step_timeout", type=float,
          text="seconds a sim may take to answer one step before training stops")
    alias("--plan-timeout", dest="plan_timeout", type=float,
          text="seconds to wait for the planner; later answers count as h = 0")
    alias("--pin-cpus", dest="pin_cpus", choices=PIN_MODES,
          text="pin the training thread to one CPU, the nodes train starts and its other threads to the others")
    alias("--executor", dest="executor", choices=EXECUTOR_KINDS,
          text="rclpy executor of the learner and of the sim and planner nodes it starts")
    alias("--record", dest="record", nargs="?", const="", metavar="DIR",
          text="record the graph's topics (public and privileged) to an MCAP bag in DIR (no DIR: <run>/bag)")
    return p


def make_arena_env(backend: str, num_envs: int, **kwargs: Any):
    """The arena's vector env by its Gymnasium id (registered by pripg_sim_node)."""
    import gymnasium

    from pripg_core.task import ENV_IDS

    return gymnasium.make_vec(f"pripg_sim_node:{ENV_IDS[backend]}", num_envs=num_envs, **kwargs)


def _in_process(configs: config_io.ConfigSet, flags: argparse.Namespace):
    from pripg_learner_node.runners.runner import Runner, reap_planner_fn
    from pripg_planner_node.planner_agent import PlannerAgent

    config, task, graph = configs.root, configs.sections["task"], configs.sections[GRAPH_SECTION]
    env = make_arena_env(graph.backend, config.num_envs, seed=config.seed, config=task)
    eval_env = make_arena_env(graph.backend, min(config.num_envs, config.eval_episodes), seed=config.seed + 1,
                              config=task)
    planner = PlannerAgent([env.arena], configs.sections["reap"]) if graph.planner else None  # the node's
    runner = Runner(config, env, None if planner is None else reap_planner_fn(planner), eval_env,
                    planner_reset=None if planner is None else planner.reset, sections=_sections(configs))
    runner.on_evaluation = trajectory_plots(eval_env, configs)
    return runner


def trajectory_plots(eval_env, configs: config_io.ConfigSet):
    """The Runner's on_evaluation hook: <run>/trajectories_<step>.png at every evaluation, with
    the planner's margins of this run's REAP configuration."""
    from pripg_learner_node.evaluate_node import planner_margins
    from pripg_learner_node.evaluation.plotting import trajectory_plotter

    config = configs.root
    return trajectory_plotter(eval_env.arena, config.run_dir,
                              *planner_margins(eval_env.arena, configs.sections["reap"]), title=config.algo)


def plot_training_curves(config: RunConfig) -> None:
    """<run>/training_curves.png (episodic reward and evaluation success against env steps)."""
    from pripg_learner_node.evaluation.plotting import plot_training_curves as plot

    try:
        plot({config.algo: [config.run_dir]}, Path(config.run_dir) / "training_curves.png")
    except Exception as exc:  # a picture must not turn a finished run into an error
        log.warning("training curves not drawn: %s", exc)


def _start_recording(node, executor, launcher, env, graph: GraphConfig, config: RunConfig) -> None:
    """A recorder child process for every graph topic of every sim namespace, plus metrics."""
    from pripg_bag.bag_io import record_command
    from pripg_core import topics
    from pripg_learner_node.ros.graph_launcher import wait_for_recorder
    from pripg_learner_node.ros.ros_vector_env import namespaced_topic

    names = [topics.OBSERVATION, topics.ACTION, topics.PRIVILEGED_STATE, topics.PRIVILEGED_ARENA]
    public = [namespaced_topic(ns, name) for ns in graph.sim_namespaces for name in names]
    # and the live markers (sim and planner), for Foxglove/RViz on the bag
    viz = [namespaced_topic(ns, name) for ns in graph.sim_namespaces for name in (topics.VIZ, topics.VIZ_PLAN)]
    recorded = public + ["/" + topics.METRICS] + viz
    bag = Path(graph.record or Path(config.run_dir) / "bag")
    if bag.exists():
        raise ValueError(f"--record {bag}: already exists (a bag is never overwritten)")
    argv = record_command(bag, recorded, stop_with_parent=True,
                          custom_data={"pripg.run_dir": str(config.run_dir), "pripg.algo": config.algo})
    launcher.start_argv("recorder", argv)
    for topic in public:  # every topic that has a publisher now (metrics and markers may have none)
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

    from pripg_core import topics
    from pripg_msgs.msg import TrainingMetrics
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


def config_dirs() -> list[Path]:
    """Where a protocol is looked up by name: the installed share folder
    (share/pripg_learner_node/config: colcon, or scripts/setup.sh on the pip route), then the
    repository checkout's config/."""
    dirs = []
    try:
        from ament_index_python.packages import get_package_share_directory

        dirs.append(Path(get_package_share_directory("pripg_learner_node")) / "config")
    except (LookupError, OSError):  # not in the ament index (AMENT_PREFIX_PATH unset)
        pass
    dirs.append(Path(sys.prefix) / "share" / "pripg_learner_node" / "config")
    dirs.append(Path(__file__).resolve().parents[2] / "config")
    return dirs


def find_protocol(name: str) -> Path:
    """A protocol file: a path, or a name in the config folder (smoke, cpu.yaml and
    config/paper.yaml work from any directory)."""
    path = Path(name).expanduser()
    if path.is_file():
        return path
    if path.parent in (Path("."), Path("config")):
        file = path.name if path.suffix else f"{path.name}.yaml"
        for folder in config_dirs():
            if (folder / file).is_file():
                return folder / file
    raise ValueError(f"--config {name}: no such file (nor a protocol of that name in "
                     f"{', '.join(str(d) for d in dict.fromkeys(config_dirs()))})")


def default_configs() -> config_io.ConfigSet:
    """RunConfig, ReapConfig, TaskConfig and GraphConfig with their defaults (the paper's values)."""
    from pripg_core.task import TaskConfig
    from pripg_planner_node.config import ReapConfig

    return config_io.ConfigSet(RunConfig(), {"reap": ReapConfig(), "task": TaskConfig(),
                                             GRAPH_SECTION: GraphConfig()})


def resolve_configs(flags: argparse.Namespace) -> config_io.ConfigSet:
    """The run's configuration: the protocol file (with --resume: the run's config.json), then
    the flags given, then every --set. Any mistake is a one-line ValueError naming the key."""
    if flags.resume:
        if flags.config or flags.paper or getattr(flags, "arena", None):
            raise ValueError("--resume continues with the run's own config.json: no --config, --paper or --arena")
        path = Path(flags.resume) / "config.json"
        if not path.is_file():
            raise ValueError(f"--resume {flags.resume}: no config.json there (not a run folder)")
        try:
            data = json.loads(path.read_text())
        except json.JSONDecodeError as err:
            raise ValueError(f"{path}: not JSON ({err})") from None
        source = str(path)
        given = {key: getattr(flags, dest) for dest, key in FLAG_KEYS.items() if dest in RESUME_FLAGS}
        given["run_dir"] = flags.resume
        fixed = sorted(f"--{d.replace('_', '-')}" for d in FLAG_KEYS if d not in RESUME_FLAGS and d != "out"
                       and getattr(flags, d) is not None)
        if fixed:
            raise ValueError(f"--resume continues with the run's own config.json: {', '.join(fixed)} cannot change")
    else:
        if flags.config and flags.paper:
            raise ValueError("--paper is --config paper: give one of them")
        path = find_protocol(flags.config or (PAPER_PROTOCOL if flags.paper else DEFAULT_PROTOCOL))
        data = config_io.load_yaml(path)
        data.pop(REPRODUCE_SECTION, None)
        source = str(path)
        given = {key: getattr(flags, dest) for dest, key in FLAG_KEYS.items()}
    try:
        configs = default_configs().merge(data)
    except config_io.ConfigError as err:
        raise ValueError(f"{source}: {err}") from None
    if getattr(flags, "arena", None):  # the protocol's task.arena < --arena < --set task.arena.*
        from pripg_core.arena import load_arena

        configs = configs.merge({"task": {"arena": config_io.to_dict(load_arena(flags.arena))}})
    accel = configs.root.accel.schedule
    if not flags.resume and flags.plateau_steps is not None and accel.plateau_steps > 0:
        # Accelerated SAC follows the plateau, keeping the protocol's T_d / T_p
        given["accel.schedule.plateau_steps"] = flags.plateau_steps
        given["accel.schedule.anneal_steps"] = round(accel.anneal_steps * flags.plateau_steps
                                                     / accel.plateau_steps)
    for key, value in given.items():
        if value is not None:
            configs = configs.override(key, value)
    keys = set()
    for text in flags.overrides:
        try:
            key, value = config_io.parse_override(text)
            configs = configs.override(key, value)
        except config_io.ConfigError as err:
            raise ValueError(f"--set {text}: {err}") from None
        keys.add(key)
    if not flags.resume and flags.out is None and "run_dir" not in data and "run_dir" not in keys:
        run = configs.root
        backend = configs.sections[GRAPH_SECTION].backend
        name = time.strftime(f"runs/{run.algo}-{backend}-s{run.seed}-%Y%m%d-%H%M%S")
        configs = configs.override("run_dir", name)
    return configs


def _sections(configs: config_io.ConfigSet) -> dict[str, Any]:
    """What config.json holds beside the RunConfig: the planner's and the task's configs."""
    return {name: config_io.to_dict(cfg) for name, cfg in configs.sections.items()}


def _node_params_args(configs: config_io.ConfigSet, folder: Path) -> tuple[list[str], list[str]]:
    """ROS arguments that give the sim and planner nodes train starts this run's TaskConfig and
    ReapConfig: a params file each (nav2 layout) in the run's nodes/ folder."""
    from pripg_ros import parameters

    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for name in ("task", "reap"):
        path = folder / f"{name}.params.yaml"
        write_text_atomically(path, parameters.params_file(parameters.parameter_values(configs.sections[name])))
        out.append(["--ros-args", "--params-file", str(path), "--"])
    return out[0], out[1]


class InProcessTraining:
    """--in-process: the same Runner with the env and the REAP planner as Python objects, no ROS."""

    def __init__(self, flags: argparse.Namespace) -> None:
        self.flags = flags
        self.configs = resolve_configs(flags)
        self.config = self.configs.root

    def train(self) -> dict:
        return _in_process(self.configs, self.flags).train(resume=bool(self.flags.resume))


class LearnerNode(Node):
    """The learner in the ROS graph: it drives the sim nodes over their public topics and asks
    their planners over the plan service (never a privileged topic), starting the nodes that
    are not running as child processes and stopping them at the end."""

    def __init__(self, flags: argparse.Namespace) -> None:
        super().__init__("pripg_learner")
        self.flags = flags
        self.configs = resolve_configs(flags)
        self.config = self.configs.root

    def train(self) -> dict:
        from pripg_learner_node.ros.graph_launcher import GraphLauncher, ensure_graph
        from pripg_learner_node.ros.ros_vector_env import RosPlanner, RosVectorEnv
        from pripg_learner_node.runners.runner import Runner

        config, flags, graph = self.config, self.flags, self.configs.sections[GRAPH_SECTION]
        executor = executors.make_executor(graph.executor)
        executor.add_node(self)
        pinning = cpu_pinning.cpu_plan(graph.pin_cpus, sims=len(graph.sim_namespaces))
        launcher = GraphLauncher(Path(config.run_dir) / "nodes", node_cpus=pinning.nodes if pinning else None)
        unpinned = None  # the thread's CPUs before pinning, restored at the end
        try:
            env = RosVectorEnv(self, executor, list(graph.sim_namespaces), timeout=graph.step_timeout)
            sim_params, reap_params = _node_params_args(self.configs, launcher.log_dir)
            own = ["--executor", graph.executor]
            sim_args = ["--backend", graph.backend, "--num-envs", str(config.num_envs), *own, *sim_params]
            reap_params = [*own, *reap_params]
            started = ensure_graph(launcher, env, list(graph.sim_namespaces), sim_args, reap_params,
                                   graph.discovery_timeout, start_timeout=120.0, need_planner=graph.planner)
            self.get_logger().info(f"graph ready (started: {', '.join(started) or 'nothing, all running'})")
            if pinning is not None:
                unpinned = cpu_pinning.pin_this_thread(pinning.learner)
                cpu_pinning.pin_other_threads(pinning.nodes)  # the DDS threads: beside the nodes
                self.get_logger().info(f"--pin-cpus {graph.pin_cpus}: {pinning.describe()}")
            if graph.record is not None:
                _start_recording(self, executor, launcher, env, graph, config)
            eval_env = make_arena_env(graph.backend, min(config.num_envs, config.eval_episodes),
                                      seed=config.seed + 1, config=self.configs.sections["task"])
            planner_fn = RosPlanner(env, timeout=graph.plan_timeout) if graph.planner else None
            if flags.resume:  # the batch sizes, the sims untouched: the checkpoint restores them
                env.connect()
            else:
                env.reset(seed=config.seed)  # learns the batch size of every sim
                if planner_fn is not None:  # the first steps planned, whatever the start-up's timing
                    waiting = planner_fn.wait_until_planning(env, PLANNER_READY_TIMEOUT)
                    if waiting:
                        self.get_logger().warning(
                            f"the planner of sim(s) {waiting} planned no env within {PLANNER_READY_TIMEOUT:.0f} s of "
                            "the reset: training starts, with h = 0 where it does not answer")
            config.num_envs = env.num_envs
            runner = Runner(config, env, planner_fn, eval_env, metrics_sinks=(_metrics_publisher(self, config),),
                            sections=_sections(self.configs))
            runner.on_evaluation = trajectory_plots(eval_env, self.configs)
            result = runner.train(resume=bool(flags.resume))
            if planner_fn is not None:
                result["planner_unanswered_steps"] = planner_fn.unanswered_steps
            return result
        finally:
            launcher.stop()
            executor.shutdown()
            if unpinned is not None:
                cpu_pinning.pin_this_thread(unpinned)
                cpu_pinning.pin_other_threads(unpinned)


class ConfigPrinter:
    """--print-config: the resolved configuration as YAML, the text --config reads back."""

    def __init__(self, flags: argparse.Namespace) -> None:
        self.configs = resolve_configs(flags)
        self.config = self.configs.root

    def train(self) -> None:
        print(config_io.dump_yaml(self.configs.to_dict()), end="")


def _runs_in_process(flags: argparse.Namespace) -> bool:
    """graph.in_process of the resolved configuration (the flag, --set or the protocol file); a
    configuration that does not resolve is reported by make_trainer, in a ROS-free mode."""
    try:
        return bool(resolve_configs(flags).sections[GRAPH_SECTION].in_process)
    except (ValueError, OSError):
        return True


def make_trainer(flags: argparse.Namespace) -> LearnerNode | InProcessTraining | ConfigPrinter:
    if flags.print_config:
        return ConfigPrinter(flags)
    return InProcessTraining(flags) if _runs_in_process(flags) else LearnerNode(flags)


def write_model_card(trainer: LearnerNode | InProcessTraining, result: dict, argv: Sequence[str],
                     commit: str) -> Path | None:
    """<run>/checkpoints/MODEL_CARD.md (runners/model_card.py) for the run's best policy file:
    `evaluate` runs on it with the command the card states (the run's episode length, the
    standard spawns of seed 0), and the card holds those numbers. None when the run has no best
    policy (eval_every = 0: no evaluations). commit: the code's, when the run started."""
    import contextlib
    import shlex

    from pripg_learner_node import evaluate_node
    from pripg_learner_node.runners import model_card

    config, flags = trainer.config, trainer.flags
    backend = trainer.configs.sections[GRAPH_SECTION].backend
    folder = Path(config.run_dir) / "checkpoints"
    policy = folder / "policy_best.pt"
    if not policy.is_file():
        return None
    episodes = config.eval_episodes
    args = ["--policy", policy.name, "--backend", backend, "--episodes", str(episodes), "--seed", "0",
            "--num-envs", str(min(config.num_envs, episodes)), "--t-max", str(trainer.configs.sections["task"].t_max)]
    eval_flags = evaluate_node.build_parser().parse_args(
        [*args, "--no-progress", "--out", str(Path(config.run_dir) / "model_card_eval")])
    eval_flags.policy = [str(policy)]
    with contextlib.redirect_stdout(sys.stderr):  # stdout ends with the run's JSON summary
        out = evaluate_node.run(eval_flags)
    evaluation = json.loads((out / "metrics.json").read_text())["methods"][0]["summary"]
    from pripg_learner_node.modules.policy_file import load_policy

    _, meta = load_policy(policy)
    net = config.network
    card = model_card.ModelCard(
        policy=policy.name, algo=config.algo, backend=backend,
        protocol=f"resumed run {flags.resume}" if flags.resume else str(flags.config or ("paper" if flags.paper else "cpu")),
        total_steps=config.total_steps, env_steps=int(meta.get("env_steps", 0)), seed=config.seed,
        num_envs=config.num_envs, commit=commit,
        evaluation={k: (float("nan") if v is None else v) for k, v in evaluation.items()},
        evaluation_episodes=episodes,
        evaluate_command="ros2 run pripg_learner_node evaluate " + shlex.join(args),
        train_command=("ros2 run pripg_learner_node train " + shlex.join(argv)).rstrip(),
        settings={"network": f"{list(net.hidden_sizes)} {net.activation}", "run folder": config.run_dir},
        training_eval=result.get("best_eval"), training_eval_episodes=episodes,
        wall_time_s=float(result.get("wall_time_s", float("nan"))),
        arena=model_card.arena_text(trainer.configs.sections["task"].arena))
    return model_card.write(folder, card)


def train(trainer: LearnerNode | InProcessTraining | ConfigPrinter, stop: list[str], argv: Sequence[str] = ()) -> int:
    """Train, then write the model card (a finished run) and print the run's summary as one
    JSON line; exit code 0 (3: the sim nodes stopped answering, a network partition: the
    checkpoint resumes the run). The Runner's own SIGINT handler takes SIGINT and SIGTERM while
    it trains (it stops after the step and saves the checkpoints: summary "interrupted");
    before that, either signal stops the start-up."""
    if isinstance(trainer, ConfigPrinter):
        trainer.train()
        return 0
    from pripg_learner_node.runners.model_card import git_commit

    commit = git_commit(Path(__file__))  # the code that trains, before anyone edits it
    result = trainer.train()
    plot_training_curves(trainer.config)
    if not result.get("interrupted") and trainer.config.model_card:
        card = write_model_card(trainer, result, argv, commit)
        if card is not None:
            log.info("model card: %s", card)
    summary = {k: v for k, v in result.items() if k != "recent"} | {"recent": result.get("recent", {})}
    print(json.dumps({"run_dir": trainer.config.run_dir, **summary}, default=float))
    if result.get("stopped"):  # the sims stopped answering: a checkpoint to resume from, exit 3
        print(f"train: error: {result['stopped']}: checkpoint at {result['env_steps']} env steps; "
              f"`train --resume {trainer.config.run_dir}` continues the run once they are back", file=sys.stderr)
        return 3
    return 0


def _log_to_stderr(flags: argparse.Namespace) -> None:
    logging.basicConfig(level=logging.INFO, format="[%(levelname)s] [%(name)s]: %(message)s")


def main(argv: Sequence[str] | None = None) -> int:
    command = list(sys.argv[1:] if argv is None else argv[1:])  # argv, as sys.argv, begins with the program
    return entry.run_node("train", make_trainer, build_parser(), argv, (ValueError, RuntimeError, FileNotFoundError),
                          loop=lambda trainer, stop: train(trainer, stop, command), before_init=_log_to_stderr,
                          uses_ros=lambda flags: not (flags.print_config or _runs_in_process(flags)),
                          interrupt=True)
