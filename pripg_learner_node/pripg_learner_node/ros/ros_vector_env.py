"""The sim nodes of the graph as one Gymnasium vector env, and the plan service as planner_fn.

RosVectorEnv speaks only the public topics of one or more sim nodes (each in its own
namespace): it publishes action batches and waits for the observation batches they answer.
It never subscribes to a privileged topic, so the learner cannot see z_t or the arena; the
planner's answers come from the plan service (RosPlanner), keyed by the sim step.

Several sim nodes are concatenated in the order given: envs 0..B1-1 are the first sim's, and
so on. A sim that does not answer a step within `timeout` seconds while others do is dropped
(logged; the step's info["kept_envs"] marks the envs that remain, and the Runner drops the lost
transitions); when none answers, step_wait raises TimeoutError naming them (the Runner then
stops with a checkpoint). A plan service that does not answer in time gives h = 0 for that
sim's envs. get_state / set_state save and restore the sims' envs over their pripg/sim_state
services (sim_states.py), so a resumed run continues where it stopped.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv

from pripg_core import topics
from pripg_core.task import ACTION_LIMIT
from pripg_learner_node.ros import planner_states, sim_states
from pripg_ros import codecs, qos

log = logging.getLogger(__name__)


def namespaced_topic(namespace: str, name: str) -> str:
    namespace = "/" + namespace.strip("/") if namespace.strip("/") else ""
    return f"{namespace}/{name}"


@dataclass
class _Sim:
    namespace: str
    publisher: Any
    client: Any
    inbox: list = field(default_factory=list)
    num_envs: int = 0
    step: int = 0
    state_client: Any = None  # pripg_msgs/SimState client of the sim's pripg/sim_state
    planner_state_client: Any = None  # pripg_msgs/PlannerState client of its planner (RosPlanner's)


class RosVectorEnv(VectorEnv):
    """Lock-step vector env over sim nodes (same-step autoreset, like make_vector_env)."""

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(self, node: Any, executor: Any, namespaces: list[str], timeout: float = 30.0,
                 action_limit: float = ACTION_LIMIT) -> None:
        from pripg_msgs.msg import ActionBatch, ObservationBatch
        from pripg_msgs.srv import Plan, SimState

        self.node, self.executor, self.timeout = node, executor, float(timeout)
        self._action_cls = ActionBatch
        self.sims: list[_Sim] = []
        for ns in namespaces or [""]:
            sim = _Sim(ns or "/", node.create_publisher(ActionBatch, namespaced_topic(ns, topics.ACTION), qos.BATCH_QOS),
                       node.create_client(Plan, namespaced_topic(ns, topics.PLAN)))
            node.create_subscription(ObservationBatch, namespaced_topic(ns, topics.OBSERVATION),
                                     sim.inbox.append, qos.BATCH_QOS)
            sim.state_client = node.create_client(SimState, namespaced_topic(ns, topics.SIM_STATE))
            self.sims.append(sim)
        self.silent: set[str] = set()  # sims that did not answer the last step (none answered)
        self.single_observation_space = gym.spaces.Box(-np.inf, np.inf, (4,), np.float32)
        self.single_action_space = gym.spaces.Box(-action_limit, action_limit, (2,), np.float32)
        self.num_envs = 0
        self.plan_timeouts = 0
        self._stepping = False  # between step_async and step_wait

    # ---------------------------------------------------------------------------- spin
    def _spin_until(self, done, what: str, timeout: float | None = None) -> bool:
        deadline = time.monotonic() + (self.timeout if timeout is None else timeout)
        while not done():
            if time.monotonic() > deadline:
                return False
            self.executor.spin_once(timeout_sec=0.01)
        return True

    def _answer(self, sim: _Sim, step: int) -> Any | None:
        while sim.inbox:
            msg = sim.inbox.pop(0)
            if msg.step == step:
                return msg
        return None

    def wait_for_sims(self, timeout: float) -> list[str]:
        """Namespaces whose sim node is not (yet) subscribed to our action topic."""
        self._spin_until(lambda: all(s.publisher.get_subscription_count() > 0 for s in self.sims),
                         "sim nodes", timeout)
        return [s.namespace for s in self.sims if s.publisher.get_subscription_count() == 0]

    # ----------------------------------------------------------------------------- API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        self._stepping = False
        got: dict[int, Any] = {}
        for _attempt in range(max(1, int(self.timeout / 0.5))):
            for k, sim in enumerate(self.sims):
                if k in got:
                    continue
                sim.inbox.clear()
                msg = self._action_cls(step=0, num_envs=0, action_dim=2, reset=True,
                                       seed=-1 if seed is None else int(seed) + 100_003 * k)
                sim.publisher.publish(msg)
            # a freshly matched subscription can miss the first answer: resend until it comes
            self._spin_until(lambda: all(k in got or self._peek(s, 0, got, k) for k, s in enumerate(self.sims)),
                             "reset", 0.5)
            if len(got) == len(self.sims):
                break
        missing = [s.namespace for k, s in enumerate(self.sims) if k not in got]
        if missing:
            raise RuntimeError(f"sim node(s) {missing} did not answer a reset within {self.timeout:.0f} s")
        for k, sim in enumerate(self.sims):
            sim.num_envs, sim.step = int(got[k].num_envs), 0
        self._set_num_envs(sum(s.num_envs for s in self.sims))
        obs = np.concatenate([codecs.read_f32(got[k].observation, (s.num_envs, 4)) for k, s in enumerate(self.sims)])
        return obs.copy(), {}

    def _peek(self, sim: _Sim, step: int, got: dict, k: int) -> bool:
        msg = self._answer(sim, step)
        if msg is not None:
            got[k] = msg
        return msg is not None

    def _set_num_envs(self, b: int) -> None:
        if b != self.num_envs:
            self.num_envs = b
            self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, b)
            self.action_space = gym.vector.utils.batch_space(self.single_action_space, b)

    def step(self, actions: np.ndarray):
        self.step_async(actions)
        return self.step_wait()

    def step_async(self, actions: np.ndarray) -> None:
        """Publish the action batches; step_wait() collects the answers. In between the caller
        may compute (the Runner runs an off-policy update while the sims step)."""
        actions = np.asarray(actions, np.float32)
        if actions.shape != (self.num_envs, 2):
            raise ValueError(f"actions must have shape ({self.num_envs}, 2), got {actions.shape}")
        if self._stepping:
            raise RuntimeError("step_async() twice without step_wait()")
        start = 0
        for sim in self.sims:
            msg = self._action_cls(step=sim.step, num_envs=sim.num_envs, action_dim=2)
            codecs.stamp(self.node, msg.header)
            msg.action = codecs.f32(actions[start:start + sim.num_envs])
            sim.publisher.publish(msg)
            start += sim.num_envs
        self._stepping = True

    def step_wait(self):
        """The answers to the last step_async(): (obs, reward, terminated, truncated, info)."""
        if not self._stepping:
            raise RuntimeError("step_wait() without step_async()")
        self._stepping = False
        got: dict[int, Any] = {}
        ok = self._spin_until(
            lambda: all(k in got or self._peek(s, s.step + 1, got, k) for k, s in enumerate(self.sims)), "step")
        kept = None
        if not ok:
            missing = [s.namespace for k, s in enumerate(self.sims) if k not in got]
            what = f"sim node(s) {missing} stopped answering (no observation within {self.timeout:.0f} s)"
            if not got:  # nothing happened in this step that we know of: the caller stops
                self.silent = set(missing)
                raise TimeoutError(what)
            kept = np.concatenate([np.full(s.num_envs, k in got) for k, s in enumerate(self.sims)])
            self.sims = [s for k, s in enumerate(self.sims) if k in got]
            got = dict(enumerate(got[k] for k in sorted(got)))
            self._set_num_envs(sum(s.num_envs for s in self.sims))
            log.warning("%s: training goes on without them, on %s (%d envs)", what,
                        [s.namespace for s in self.sims], self.num_envs)
        self.silent = set()
        for sim in self.sims:
            sim.step += 1
        step = self._merge([got[k] for k in range(len(self.sims))])
        if kept is not None:
            step[4]["kept_envs"] = kept
        return step

    # ------------------------------------------------------------------ save / restore
    def get_state(self) -> dict:
        """Every sim's state for the checkpoint (sim_states.save)."""
        return sim_states.save(self)

    def set_state(self, state: dict) -> bool:
        """Restore the sims from a checkpoint's state (sim_states.restore); False where one
        cannot give it back (the Runner then resets the env)."""
        return sim_states.restore(self, state)

    def connect(self) -> None:
        """Learn every sim's batch size and step without resetting it (a resumed run)."""
        sim_states.connect(self)

    def _merge(self, msgs: list[Any]):
        cat = lambda name, shape: np.concatenate(  # noqa: E731
            [codecs.read_f32(getattr(m, name), (m.num_envs, *shape)) for m in msgs])
        obs = cat("observation", (4,)).copy()
        final_obs = cat("final_observation", (4,)).copy()
        reward = cat("reward", ())
        terminated = np.concatenate([np.asarray(m.terminated, bool) for m in msgs])
        truncated = np.concatenate([np.asarray(m.truncated, bool) for m in msgs])
        outcome = np.concatenate([np.frombuffer(bytes(m.outcome), np.uint8) for m in msgs]).astype(np.int8)
        ended = terminated | truncated
        info: dict[str, Any] = {"final_obs": final_obs, "outcome": outcome, "ended": ended}
        if ended.any():
            nan = lambda a: np.where(ended, a, np.nan)  # noqa: E731
            info["episode_return"] = nan(cat("episode_return", ()))
            info["episode_length"] = np.where(ended, np.concatenate(
                [np.asarray(m.episode_length, np.int64) for m in msgs]), 0)
            info["path_length"] = nan(cat("path_length", ()))
            info["spawn_distance"] = nan(cat("spawn_distance", ()))
        return obs, reward.copy(), terminated, truncated, info

    def close(self, **kwargs: Any) -> None:
        pass


class PlanCall:
    """One plan request in flight: rclpy's call_async without the done callback it adds.

    On the EventsExecutor that callback (Client.remove_pending_request) runs as an executor task
    once the answer is in, so every answer cost the learner's loop one more executor spin, on
    its critical path: `train` through the graph spun 3 times per vector step, now 2. forget()
    does the callback's work at once, when the caller is done with the call: answered,
    cancelled or abandoned."""

    __slots__ = ("client", "future")

    def __init__(self, client: Any, request: Any) -> None:
        self.client = client
        self.future = client.call_async(request)
        self.future.remove_done_callback(client.remove_pending_request)

    def done(self) -> bool:
        return self.future.done()

    def result(self) -> Any:
        return self.future.result()

    def forget(self) -> None:
        """Cancel the call if it is still open, and drop it from the client's pending requests
        (a late answer is then discarded by rclpy)."""
        if not self.future.done():
            self.future.cancel()
        self.client.remove_pending_request(self.future)


def forget_calls(calls: list[PlanCall | None]) -> None:
    for call in calls:
        if call is not None:
            call.forget()


def answers_of(calls: list[PlanCall | None]) -> list[Any]:
    """The answer of each call that has one, else None."""
    return [call.result() if call is not None and call.done() else None for call in calls]


class RosPlanner:
    """planner_fn over the plan services of the sims' planners: (u_dagger, h) per env.

    Asks every sim's planner for the current step at once; a planner that is gone, slow
    (no answer within `timeout`) or answers invalid gives h = 0 for those envs, and training
    goes on. The number of steps without any planner answer is counted for the log.

    Pipelined (the Runner calls request(env) right after env.step_async): the request for the
    step the sims are computing goes out before the learner's update; the planner node plans
    that step as soon as its state arrives and its answer waits for the next __call__, which
    then costs no round trip. An early answer with no valid env at all may have come before
    the state reached the planner (a sim slower than the node's state_timeout): that sim is
    asked once more, now that its observation, published after the state, is in.

    get_state / set_state save and restore the planners' warm starts over their
    pripg/planner_state services (planner_states.py), so a resumed run plans as it would have.
    """

    def __init__(self, env: RosVectorEnv, timeout: float = 0.5, budget_s: float = 0.0) -> None:
        self.env, self.timeout, self.budget_s = env, float(timeout), float(budget_s)
        if env is not None:  # the planner_state clients, discovered by the first checkpoint
            for sim in env.sims:
                planner_states.client(env, sim)
        self.unanswered_steps = 0
        self._warned = 0.0
        self._pending: tuple[list[int], list[PlanCall | None]] | None = None  # (steps, calls) asked early
        # seconds the planners computed the last call's plans (the slowest answer's; 0 without
        # one), as they report it: the Runner's time/planner_ms (step_times.py)
        self.last_compute_s = 0.0

    def _ask(self, env: RosVectorEnv, steps: list[int], which: list[int] | None = None) -> list[PlanCall | None]:
        """Plan requests for steps[k] of sim k (k in `which`, default all); None where the
        service is not ready (or k is not asked)."""
        from pripg_msgs.srv import Plan

        calls = []
        for k, (sim, step) in enumerate(zip(env.sims, steps)):
            if (which is None or k in which) and sim.client.service_is_ready():
                calls.append(PlanCall(sim.client, Plan.Request(step=step, num_envs=sim.num_envs,
                                                                 budget_s=self.budget_s)))
            else:
                calls.append(None)
        return calls

    def request(self, env: RosVectorEnv) -> None:
        """Ask now for the plans of the step the sims are computing (between env.step_async and
        env.step_wait); the next __call__ collects them."""
        self._cancel_pending()
        steps = [sim.step + 1 for sim in env.sims]
        self._pending = (steps, self._ask(env, steps))

    def get_state(self) -> dict:
        """Every sim's planner's warm starts for the checkpoint (planner_states.save)."""
        return planner_states.save(self.env)

    def set_state(self, state: dict) -> bool:
        """Restore the planners' warm starts from a checkpoint, before the sims (planner_states.
        restore); False where one cannot take them (it then plans that step cold)."""
        self._cancel_pending()
        return planner_states.restore(self.env, state)

    def _cancel_pending(self) -> None:
        if self._pending is not None:
            forget_calls(self._pending[1])
            self._pending = None

    def _wait(self, env: RosVectorEnv, calls: list[PlanCall | None]) -> None:
        env._spin_until(lambda: all(c is None or c.done() for c in calls), "plans", self.timeout)

    def wait_until_planning(self, env: RosVectorEnv, timeout: float) -> list[str]:
        """Before the first step of a run: ask for the plans of the sims' current step until
        every sim's planner answers it with some valid env, or `timeout` seconds pass; returns
        the namespaces still without one. A planner node that has no arena yet when the first
        requests come (the arena and the states are two topics, matched and delivered on their
        own) answers them h = 0 after its state_timeout, and those steps, the start-up's
        timing, would change the run. The plans are the same either way: the node plans each
        state once, when it comes, and answers every request for it from then on."""
        steps = [sim.step for sim in env.sims]
        deadline = time.monotonic() + timeout
        while True:
            calls = self._ask(env, steps)
            self._wait(env, calls)
            answers = answers_of(calls)
            forget_calls(calls)
            missing = [sim.namespace for sim, res in zip(env.sims, answers)
                       if res is None or res.step != sim.step or not any(res.valid)]
            if not missing or time.monotonic() > deadline:
                return missing
            env._spin_until(lambda: False, "planner", 0.05)  # let the arena come in

    def __call__(self, env: RosVectorEnv) -> tuple[np.ndarray, np.ndarray]:
        steps = [sim.step for sim in env.sims]
        early = self._pending is not None and self._pending[0] == steps
        if early:
            calls, self._pending = self._pending[1], None
        else:  # nothing asked early (the first step, a reset, no step_async): ask now
            self._cancel_pending()
            calls = self._ask(env, steps)
        self._wait(env, calls)
        answers = answers_of(calls)
        if early:
            again = [k for k, res in enumerate(answers) if res is not None and not any(res.valid)]
            if again:
                retry = self._ask(env, steps, again)
                self._wait(env, retry)
                retried = answers_of(retry)
                for k in again:
                    if retried[k] is not None:
                        answers[k] = retried[k]
                forget_calls(retry)
        forget_calls(calls)
        u, h = [], []
        self.last_compute_s = 0.0
        for sim, res in zip(env.sims, answers):
            if res is not None and res.num_envs == sim.num_envs and res.step == sim.step:
                u.append(codecs.read_f32(res.u_dagger, (sim.num_envs, 2)))
                h.append(np.asarray(res.valid, bool))
                self.last_compute_s = max(self.last_compute_s, float(res.compute_time_s))
            else:
                u.append(np.zeros((sim.num_envs, 2), np.float32))
                h.append(np.zeros(sim.num_envs, bool))
        h_all = np.concatenate(h)
        if not h_all.any():
            self.unanswered_steps += 1
            now = time.monotonic()
            if now - self._warned > 10.0:
                self._warned = now
                log.warning("planner unavailable or invalid at step %d: h = 0 for this step "
                            "(%d such steps so far); training goes on", env.sims[0].step, self.unanswered_steps)
        return np.concatenate(u).astype(np.float32), h_all
