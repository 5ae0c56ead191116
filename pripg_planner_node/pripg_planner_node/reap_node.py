"""`ros2 run pripg_planner_node reap`: the REAP planner agent as a ROS 2 plan service.

Sees privileged topics only: the state batch z_t (and yaw) and the latched arena geometry.
Each state batch is planned as soon as it arrives (so planning overlaps the learner's own
work), and the plan service answers the batch of the requested step from that result. A
request may come before its state: the pipelined learner asks for step t + 1 right after it
sends step t's actions, and the answer goes out as soon as that state is planned, while the
learner still updates. A state that comes before any arena (the two topics race at start-up)
is kept and planned when the arena comes. When the requested step is not planned within
`state_timeout` seconds of the request (no state, or no arena yet), the answer is valid = false
(h_t = 0) with a zero action for every env, so the learner goes on without the planner (the
learner asks once more after the step's observation, when it was early: ros_vector_env).
A state whose step is not past the last one planned (the sim was reset or restored) drops the
plans of that step and later: they belong to the sim's old history.

The service pripg/planner_state (pripg_msgs/PlannerState) saves and restores the warm starts:
GET gives those a planned step was planned from (kept with each of the last KEEP_STEPS plans),
SET puts them back for a step, and that step's state, which the sim publishes again after its
own restore as an episode start, is planned from them instead. The learner's checkpoint holds
them (ros/planner_states.py), so a resumed run plans exactly as the run it continues.
The node holds no algorithm: REAP is planner_agent.PlannerAgent (reap.ReapPlanner), the same
object `train --in-process` plans with.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from collections import OrderedDict
from collections.abc import Sequence

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from pripg_core import topics
from pripg_ros import codecs, entry, executors, markers, parameters, qos
from pripg_ros.live_viz import LiveMarkers

from . import planner_agent
from .config import ReapConfig
from .planner_agent import PlannerAgent, PlannerStateError
from .reap import PlanResult

# The node's own flags, ROS parameters of the same names (config/reap.yaml).
PARAMETERS = ["state_timeout", "stats_period", "viz_rate", "executor"]
RANGES = {"state_timeout": (0.0, None), "stats_period": (0.0, None), "viz_rate": (0.0, None)}
# Flags that set a ReapConfig field (flag -> field). Every one of the ReapConfig fields is a ROS
# parameter of its own name (max_iterations for --iterations).
CONFIG_FLAGS = {"iterations": "max_iterations", "t_cpu": "t_cpu", "u_max": "u_max",
                "obstacle_margin": "obstacle_margin", "recovery": "recovery", "recovery_gain": "recovery_gain"}
# Bounds of ReapConfig's own checks (ReapConfig.__post_init__ has the strict ones).
CONFIG_RANGES = {
    "dt": (0.0, None), "horizon": (1, None), "q_weight": (0.0, None), "r_weight": (0.0, None),
    "u_max": (0.0, None), "obstacle_margin": (0.0, None), "obstacle_inflation": (0.0, None),
    "wall_margin": (0.0, None), "tie_break_cone": (0.0, 3.141592653589793),
    "tie_break_blocked_cone": (0.0, 3.141592653589793), "beta": (0.0, None), "omega": (0.0, None),
    "zeta": (0.0, None), "zeta_dual": (0.0, None), "dual_growth_max": (1.0, None),
    "lambda_init": (0.0, None), "lambda_min": (0.0, None), "lambda_max": (0.0, None),
    "fraction_to_boundary": (0.0, 1.0), "armijo": (0.0, 1.0), "backtrack": (0.0, 1.0),
    "max_backtracks": (0, None), "max_iterations": (0, None), "t_cpu": (0.0, None), "tol": (0.0, None),
    "recovery_slack": (0.0, None), "recovery_gain": (0.0, None), "lag_lookahead": (0.0, None),
    "lag_smoothing": (0.0, 1.0), "lag_jump": (0.0, None),
}
CONFIG_CHOICES = {"terminal_weight": ("dare", "q"), "recovery": ("relax_push", "push_out", "relax", "none"),
                  "unsafe_action": ("push_out", "zero")}
# The anytime budget may change while the node runs (`ros2 param set /pripg_reap max_iterations 5`);
# every other ReapConfig field is read-only (the planners are built with it).
DYNAMIC = ("max_iterations", "t_cpu")
# Planned steps kept for late requests. The state subscription queues as many: a burst of
# states (a replayed bag, a sim that outpaces a loaded planner) must not drop a step that a
# learner will still ask for.
KEEP_STEPS = 64
STATE_QOS = QoSProfile(depth=KEEP_STEPS, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)


class ReapNode(Node):
    def __init__(self, flags: argparse.Namespace) -> None:
        super().__init__("pripg_reap")
        from pripg_msgs.msg import ArenaGeometry, PrivilegedStateBatch
        from pripg_msgs.srv import Plan, PlannerState

        parameters.declare_flags(self, flags, build_parser(), PARAMETERS, ranges=RANGES, dynamic=["state_timeout"])
        self.flags = flags
        self.executor_kind = flags.executor  # entry.spin_until_stopped spins on it
        self.config = parameters.declare_config(self, config_from_flags(flags), ranges=CONFIG_RANGES,
                                                choices=CONFIG_CHOICES, dynamic=DYNAMIC)
        parameters.warn_unused_overrides(self)
        self.add_on_set_parameters_callback(self.on_set_parameters)
        self.agent: PlannerAgent | None = None  # REAP for the sim's envs, once an arena came
        self.arena_version = -1
        # step -> (plan, B, the warm starts it was planned from: PlannerAgent.snapshot(), a GET's answer)
        self.plans: OrderedDict[int, tuple[PlanResult, int, dict]] = OrderedDict()
        # SET: (step, packed warm starts) that the state of that step is planned from
        self.restored: tuple[int, bytes] | None = None
        # States that came before any arena (at start-up the two topics race): planned when it comes.
        self.early_states: OrderedDict[int, object] = OrderedDict()
        # Requests that came before their state: step -> [(_Waiting, the request's header)].
        self.waiting: dict[int, list[tuple[_Waiting, object]]] = {}
        self.stats = {"calls": 0, "invalid": 0, "late": 0, "time": 0.0, "iterations": 0.0}
        self.create_subscription(ArenaGeometry, topics.PRIVILEGED_ARENA, self.on_arena, qos.LATCHED_QOS)
        self.create_subscription(PrivilegedStateBatch, topics.PRIVILEGED_STATE, self.on_state, STATE_QOS)
        self.plan_service = self.create_service(Plan, topics.PLAN, self.on_plan)
        self._state_ops = PlannerState.Request
        self.create_service(PlannerState, topics.PLANNER_STATE, self.on_planner_state)
        # A request that waits for its state is answered later, from on_state or the deadline
        # timer: both executors (SingleThreaded and Events) send what the callback returns
        # through service.send_response, which holds a waiting request's header instead.
        self._send_response = self.plan_service.send_response
        self.plan_service.send_response = self._respond
        # runs only while a request waits
        self.deadline_timer = self.create_timer(_tick(flags.state_timeout), self._expire_waiting, autostart=False)
        if flags.stats_period > 0:
            self.create_timer(float(flags.stats_period), self.log_stats)
        self.last_plan: tuple[np.ndarray, PlanResult] | None = None  # live markers (viz_rate)
        self.viz = LiveMarkers(self, topics.VIZ_PLAN, float(flags.viz_rate), self._markers)
        self.get_logger().info(
            f"REAP: N={self.config.horizon}, beta={self.config.beta}, budget {self.config.max_iterations} "
            f"iterations / t_cpu {self.config.t_cpu}; serving {self.resolve_service_name(topics.PLAN)}"
        )

    # ------------------------------------------------------------------- privileged input
    def on_arena(self, msg) -> None:
        try:
            arenas = codecs.arenas_from_msg(msg)
        except ValueError as err:
            self.get_logger().error(f"bad arena geometry ignored: {err}")
            return
        self.agent = PlannerAgent(arenas, self.config)
        self.arena_version = int(msg.version)
        self.get_logger().info(f"arena version {msg.version}: {len(arenas[0].obstacles)} cylinders")
        early, self.early_states = list(self.early_states.values()), OrderedDict()
        for state in early:  # in step order; their waiting requests are answered now
            self.on_state(state)

    @property
    def planners(self) -> list:
        """The ReapPlanner(s): one for a shared arena, else one per env (none before an arena)."""
        return [] if self.agent is None else self.agent.planners

    def on_state(self, msg) -> None:
        if self.agent is None:
            self.get_logger().warning("state received before any arena geometry: planned when the arena comes",
                                      throttle_duration_sec=5.0)
            self.early_states[int(msg.step)] = msg
            while len(self.early_states) > KEEP_STEPS:
                self.early_states.popitem(last=False)
            return
        b = int(msg.num_envs)
        try:
            position = codecs.read_f32(msg.position, (b, 2)).astype(np.float64)
            yaw = codecs.read_f32(msg.yaw, (b,)).astype(np.float64)
            if not (np.isfinite(position).all() and np.isfinite(yaw).all()):
                raise ValueError("position or yaw contains NaN or inf")
            if len(self.planners) > 1 and len(self.planners) != b:
                raise ValueError(f"{b} envs but {len(self.planners)} arenas")
        except ValueError as err:
            self.get_logger().error(f"bad privileged state ignored: {err}")
            return
        step = int(msg.step)
        if self.plans and step <= next(reversed(self.plans)):  # the sim went back: reset or restored
            for old in [s for s in self.plans if s >= step]:
                del self.plans[old]
        start = np.asarray(msg.episode_start, dtype=bool)
        start = start if start.shape == (b,) else np.ones(b, bool)
        if self.restored is not None:
            restored_step, warm = self.restored
            self.restored = None
            if restored_step == step:  # the restored step, published again by the sim: not an episode start
                try:
                    self.agent.set_state(warm)
                    start = np.zeros(b, bool)
                except PlannerStateError as err:
                    self.get_logger().error(f"restored warm starts not used for step {step}: {err}")
            else:
                self.get_logger().warning(f"warm starts restored for step {restored_step}, but the sim "
                                          f"published step {step}: planned as the sim says")
        self.agent.reset(start)  # new episodes drop their warm starts
        planned_from = self.agent.snapshot()
        result = self.agent.plan(position, yaw, budget=self.config.max_iterations, t_cpu=self.config.t_cpu)
        self.plans[step] = (result, b, planned_from)
        self.last_plan = (position, result)
        while len(self.plans) > KEEP_STEPS:
            self.plans.popitem(last=False)
        for waiting, header in self.waiting.pop(int(msg.step), []):
            self._send_response(self._answer(waiting.request, waiting.response), header)

    def _markers(self) -> list:
        """Live markers: the last plan's predicted horizon per env and the inflated cylinders."""
        out = []
        if len(self.planners) == 1:
            problem = self.planners[0].problem
            out += markers.margin_markers(problem.centers, problem.inflation)
        if self.last_plan is not None:
            position, result = self.last_plan
            horizons = markers.predicted_positions(position, result.u_sequence, self.config.dt)
            out += markers.horizon_markers(horizons, result.valid)
        return out

    # ------------------------------------------------------------------------ service
    def on_plan(self, request, response):
        """The plan of the requested step; a request before its state (or before any arena)
        waits (_Waiting) until on_state plans it or state_timeout passes."""
        if int(request.step) not in self.plans:
            return _Waiting(time.monotonic() + float(self.flags.state_timeout), request, response)
        return self._answer(request, response)

    def _respond(self, result, header) -> None:
        """service.send_response: a waiting request is held with its header, an answer sent."""
        if isinstance(result, _Waiting):
            self.waiting.setdefault(int(result.request.step), []).append((result, header))
            if self.deadline_timer.is_canceled():
                self.deadline_timer.reset()
            return
        self._send_response(result, header)

    def _expire_waiting(self) -> None:
        """The deadline timer: requests whose state did not come within state_timeout get h = 0."""
        now = time.monotonic()
        for step in list(self.waiting):
            expired = [w for w in self.waiting[step] if w[0].deadline <= now]
            if expired:
                self.waiting[step] = [w for w in self.waiting[step] if w[0].deadline > now]
                for waiting, header in expired:
                    self._send_response(self._answer(waiting.request, waiting.response), header)
            if not self.waiting[step]:
                del self.waiting[step]
        if not self.waiting:
            self.deadline_timer.cancel()

    def _answer(self, request, response):
        step, b = int(request.step), int(request.num_envs)
        response.step = step
        response.num_envs = b
        response.action_dim = 2
        self.stats["calls"] += 1
        entry = self.plans.get(step)
        if entry is None or entry[1] != b:
            why = (f"no privileged state for step {step} within {self.flags.state_timeout:.3f} s"
                   if entry is None else f"{b} envs requested, the state has {entry[1]}")
            if not self.planners:
                why = "no arena geometry received yet"
            self.stats["late"] += 1
            self.get_logger().warning(f"plan for step {step}: h = 0 ({why})", throttle_duration_sec=5.0)
            response.u_dagger = codecs.f32(np.zeros(2 * b))
            response.valid = [False] * b
            response.iterations = codecs.u32(np.zeros(b))
            response.message = why
            return response
        result = entry[0]
        response.u_dagger = codecs.f32(self.agent.u_dagger(result))
        response.valid = [bool(v) for v in result.valid]
        response.iterations = codecs.u32(result.iterations)
        response.compute_time_s = float(result.compute_time_s)
        invalid = int((~result.valid).sum())
        if invalid:
            response.message = f"{invalid} env(s) unsafe or without a feasible start"
        self.stats["invalid"] += invalid
        self.stats["time"] += result.compute_time_s
        self.stats["iterations"] += float(np.mean(result.iterations)) if len(result.iterations) else 0.0
        return response

    # ------------------------------------------------------------------ planner state
    def on_planner_state(self, request, response):
        """pripg/planner_state (pripg_msgs/PlannerState): GET the warm starts a planned step was
        planned from (-1: those the next plan starts from), or SET those a step is planned from
        when its state comes again."""
        try:
            if request.op == self._state_ops.GET:
                step, b, snapshot = self._warm_starts_of(int(request.step))
                response.state = planner_agent.pack(snapshot)
            elif request.op == self._state_ops.SET:
                if request.step < 0:
                    raise PlannerStateError(f"SET needs the state's step, got {request.step}")
                data, step = bytes(request.state), int(request.step)
                b = self._batch_of(planner_agent.unpack(data)) if self.agent is None else self._check(data)
                self.restored = (step, data)
                self.plans.clear()  # planned from other warm starts
                self.early_states.clear()
                self.get_logger().info(f"warm starts restored for step {step}")
            else:
                raise PlannerStateError(f"unknown op {request.op} (GET {self._state_ops.GET}, "
                                        f"SET {self._state_ops.SET})")
        except PlannerStateError as err:
            self.get_logger().error(f"planner state request refused: {err}")
            response.ok, response.message, response.step = False, str(err), int(request.step)
            return response
        response.ok, response.step, response.num_envs = True, step, b
        return response

    def _warm_starts_of(self, step: int) -> tuple[int, int, dict]:
        """(step, B, PlannerAgent.snapshot()) that `step` was (or, -1, the next plan is) planned from."""
        if step in self.plans:
            _, b, snapshot = self.plans[step]
            return step, b, snapshot
        if self.restored is not None and step in (-1, self.restored[0]):
            snapshot = planner_agent.unpack(self.restored[1])
            return self.restored[0], self._batch_of(snapshot), snapshot
        if step == -1 and self.agent is not None:
            snapshot = self.agent.snapshot()
            return (next(reversed(self.plans)) + 1 if self.plans else 0), self._batch_of(snapshot), snapshot
        held = f"steps {min(self.plans)}..{max(self.plans)}" if self.plans else "no step"
        raise PlannerStateError(f"no warm starts for step {step}: not planned (yet) here; this node holds {held}")

    def _check(self, data: bytes) -> int:
        """Whether `data` fits these planners (PlannerStateError if not); its batch size."""
        backup = self.agent.state()
        self.agent.set_state(data)
        snapshot = self.agent.snapshot()
        self.agent.set_state(backup)
        return self._batch_of(snapshot)

    @staticmethod
    def _batch_of(snapshot: dict) -> int:
        """B of a PlannerAgent.snapshot(): its warm starts' rows (one planner per env: their count)."""
        try:
            planners = snapshot["planners"]
            if len(planners) > 1:
                return len(planners)
            warm = planners[0]["warm"]
            return 0 if warm is None else len(warm["has_warm"])
        except (KeyError, IndexError, TypeError) as exc:
            raise PlannerStateError(f"not a planner state: {type(exc).__name__} {exc}") from None

    def on_set_parameters(self, params: list) -> SetParametersResult:
        """`ros2 param set` of the budget (DYNAMIC) or state_timeout, checked like at start-up."""
        changes = {p.name: p.value for p in params if p.name in DYNAMIC}
        try:
            config = parameters.apply(self.config, changes)
        except ValueError as err:
            return SetParametersResult(successful=False, reason=str(err))
        self.config = config
        for p in params:
            if p.name == "state_timeout":
                self.flags.state_timeout = float(p.value)
                self.deadline_timer.timer_period_ns = round(1e9 * _tick(self.flags.state_timeout))
        return SetParametersResult(successful=True)

    def log_stats(self) -> None:
        s = self.stats
        if s["calls"]:
            answered = max(s["calls"] - s["late"], 1)
            self.get_logger().info(
                f"{s['calls']} plans: {1e3 * s['time'] / answered:.2f} ms and "
                f"{s['iterations'] / answered:.1f} iterations per batch, {s['late']} late (h = 0), "
                f"{s['invalid']} env-steps invalid"
            )
        self.stats = dict.fromkeys(s, 0)
        self.stats["time"] = 0.0


@dataclasses.dataclass
class _Waiting:
    """on_plan's result for a request whose state has not arrived (answered by _respond)."""

    deadline: float  # time.monotonic() when it gets h = 0
    request: object
    response: object


def _tick(state_timeout: float) -> float:
    """Period of the deadline timer: a request's h = 0 goes out at most this late."""
    return max(1e-4, min(0.005, float(state_timeout) / 4))


def config_from_flags(flags: argparse.Namespace) -> ReapConfig:
    """ReapConfig's defaults with what the flags set (the ROS parameters then override both)."""
    values = {field: getattr(flags, flag) for flag, field in CONFIG_FLAGS.items()}
    values["t_cpu"] = values["t_cpu"] if values["t_cpu"] > 0 else None  # --t-cpu 0: iterations only
    return dataclasses.replace(ReapConfig(), **values)


def build_parser() -> argparse.ArgumentParser:
    defaults = ReapConfig()
    parser = argparse.ArgumentParser(
        prog="ros2 run pripg_planner_node reap",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
        description="REAP planner agent (anytime-feasible MPC, paper Section III) serving "
        f"{topics.PLAN} from {topics.PRIVILEGED_PREFIX}* topics. ROS parameters of the same "
        "names override the flags, and every ReapConfig field is a parameter too (`ros2 param "
        "describe`; all of them: config/reap.yaml, `--ros-args --params-file config/reap.yaml`; "
        "--iterations is max_iterations).",
    )
    parser.add_argument("--iterations", type=int, default=defaults.max_iterations,
                        help="primal-dual iterations per plan (budget)")
    parser.add_argument("--t-cpu", dest="t_cpu", type=float, default=0.0,
                        help="wall-clock budget per batch in seconds (0: iterations only)")
    parser.add_argument("--state-timeout", dest="state_timeout", type=float, default=0.05,
                        help="how long a request waits for its step's state before h = 0 (s)")
    parser.add_argument("--u-max", dest="u_max", type=float, default=defaults.u_max,
                        help="input box limit per world axis (m/s)")
    parser.add_argument("--obstacle-margin", dest="obstacle_margin", type=float, default=defaults.obstacle_margin,
                        help="inflation beyond obstacle radius + robot radius (m)")
    parser.add_argument("--recovery", default=defaults.recovery,
                        choices=["relax_push", "push_out", "relax", "none"],
                        help="answer for a clear robot inside a tightened margin (ReapConfig)")
    parser.add_argument("--recovery-gain", dest="recovery_gain", type=float,
                        default=defaults.recovery_gain,
                        help="relax_push: outward speed per metre of margin depth (1/s)")
    parser.add_argument("--stats-period", dest="stats_period", type=float, default=10.0,
                        help="seconds between compute-time log lines (0: off)")
    parser.add_argument("--viz-rate", dest="viz_rate", type=float, default=5.0,
                        help=f"Hz of the live markers on {topics.VIZ_PLAN} (each env's predicted horizon, "
                        "the inflated cylinders; published only while someone subscribes), 0: off "
                        "(default: %(default)s)")
    executors.add_executor_flag(parser)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    return entry.run_node("reap", ReapNode, build_parser(), argv, user_errors=(ValueError,))
