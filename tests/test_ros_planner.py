"""RosPlanner, the learner's planner_fn over the plan service, in the pipelined training step:
the request for s_{t+1} goes out before the update, its answer is collected at the next step.
A fake plan service stands in for the planner node (graph tests: test_train_graph.py), and a
real rclpy service checks that every call leaves the client's pending requests once it is
collected, without the executor task that rclpy's own done callback costs."""

from __future__ import annotations

import types

import numpy as np
import pytest

from pripg_learner_node.ros.ros_vector_env import RosPlanner
from pripg_ros import codecs

B = 3


class _Future:
    def __init__(self) -> None:
        self.response, self.cancelled = None, False
        self.callbacks: list = []

    def add_done_callback(self, callback) -> None:
        self.callbacks.append(callback)

    def remove_done_callback(self, callback) -> bool:
        self.callbacks.remove(callback)
        return True

    def done(self) -> bool:
        return self.response is not None or self.cancelled

    def result(self):
        return self.response

    def cancel(self) -> None:
        self.cancelled = True


class _PlanService:
    """The planner node as RosPlanner sees it: the answer of a step whose state has arrived is
    that step's plan (u = step, valid); a request that waited longer than the node's
    state_timeout for its state gets h = 0 ("late"). `late` decides which early requests the
    node lets time out (a sim slower than the timeout)."""

    def __init__(self) -> None:
        self.states: set[int] = set()
        self.asked: list[int] = []
        self.open: list[tuple[int, _Future]] = []
        self.late: set[int] = set()
        self.pending: list[_Future] = []  # rclpy Client._pending_requests
        self.calls: list[_Future] = []  # every call made
        self.unready = 0  # this many more answers h = 0 (no arena yet), whatever the state

    def service_is_ready(self) -> bool:
        return True

    def call_async(self, request) -> _Future:
        future = _Future()
        self.asked.append(int(request.step))
        self.open.append((int(request.step), future))
        self.pending.append(future)
        self.calls.append(future)
        future.add_done_callback(self.remove_pending_request)  # as rclpy's call_async
        return future

    def remove_pending_request(self, future: _Future) -> None:
        if future in self.pending:
            self.pending.remove(future)

    def serve(self) -> None:
        from pripg_msgs.srv import Plan

        still = []
        for step, future in self.open:
            if future.cancelled:
                continue
            late = (step in self.late and step not in self.states) or self.unready > 0
            self.unready = max(0, self.unready - 1)
            if step not in self.states and not late:
                still.append((step, future))
                continue
            res = Plan.Response(step=step, num_envs=B, action_dim=2)
            res.u_dagger = codecs.f32(np.full(2 * B, 0.0 if late else float(step)))
            res.valid = [not late] * B
            future.response = res
            if late:
                self.late.discard(step)  # it timed out once; the state comes after all
        self.open = still


class _Env:
    """RosVectorEnv's surface that RosPlanner uses: sims (step, num_envs, client), _spin_until."""

    def __init__(self, service: _PlanService) -> None:
        self.service = service
        self.sims = [types.SimpleNamespace(namespace="/", step=0, num_envs=B, client=service)]

    def _spin_until(self, done, what, timeout) -> bool:
        self.service.serve()
        return done()

    def sim_publishes(self, step: int) -> None:  # the sim's privileged state of `step`
        self.service.states.add(step)

    def step_wait(self) -> None:  # the observation of the step: the state came before it
        self.sims[0].step += 1
        self.sim_publishes(self.sims[0].step)


def test_early_request_is_collected_at_the_next_step_without_another_call() -> None:
    service = _PlanService()
    env, planner = _Env(service), RosPlanner(None, timeout=0.5)
    env.sim_publishes(0)
    u, h = planner(env)  # the first step: nothing asked early, asked now
    assert h.all() and (u == 0.0).all() and service.asked == [0]
    for t in range(1, 6):
        planner.request(env)  # right after step_async: the plan of s_t
        assert service.asked[-1] == t
        env.step_wait()  # meanwhile the learner updates; the sim steps, the planner plans
        u, h = planner(env)
        assert h.all() and (u == float(t)).all()  # the plan of the state it is the step of
        assert service.pending == []  # collected: the client keeps no request of it
    assert service.asked == [0, 1, 2, 3, 4, 5]  # one request per step: no round trip after it
    assert all(not f.callbacks for f in service.calls)  # no done callback left to schedule


def test_an_early_answer_that_timed_out_is_asked_again() -> None:
    """A sim slower than the node's state_timeout: the early request is answered h = 0 before
    the state arrives; once the observation is in, the state is there, and one more request
    gets the real plan (as without pipelining)."""
    service = _PlanService()
    env, planner = _Env(service), RosPlanner(None, timeout=0.5)
    env.sim_publishes(0)
    planner(env)
    service.late.add(1)
    planner.request(env)
    service.serve()  # the node times the request out while the sim is still stepping
    env.step_wait()
    u, h = planner(env)
    assert h.all() and (u == 1.0).all()
    assert service.asked == [0, 1, 1] and planner.unanswered_steps == 0


def test_a_reset_drops_the_early_request() -> None:
    service = _PlanService()
    env, planner = _Env(service), RosPlanner(None, timeout=0.5)
    env.sim_publishes(0)
    planner(env)
    planner.request(env)  # for step 1 ...
    early = service.open[-1][1]
    env.sims[0].step = 0  # ... but the env was reset: the sims start again at step 0
    u, h = planner(env)
    assert early.cancelled and service.asked == [0, 1, 0] and h.all()
    assert service.pending == []


def test_no_answer_in_time_is_h_zero() -> None:
    service = _PlanService()
    env, planner = _Env(service), RosPlanner(None, timeout=0.01)
    planner.request(env)  # step 1's state never comes, and the node never answers
    env.sims[0].step = 1
    u, h = planner(env)
    assert not h.any() and (u == 0.0).all() and planner.unanswered_steps == 1
    assert service.asked == [1]  # no answer at all: nothing to ask again
    assert service.pending == []  # the unanswered call is cancelled and forgotten


def test_the_start_waits_until_the_planner_plans() -> None:
    """A planner node without its arena for the first requests answers h = 0: the learner asks
    again until it plans (the first step then has its plan, whatever the start-up's timing),
    and gives up after the timeout, naming the sim."""
    service = _PlanService()
    env, planner = _Env(service), RosPlanner(None, timeout=0.5)
    env.sim_publishes(0)
    service.unready = 3
    assert planner.wait_until_planning(env, timeout=5.0) == []
    assert service.asked == [0, 0, 0, 0] and service.pending == []
    u, h = planner(env)  # the first step finds the plan
    assert h.all() and planner.unanswered_steps == 0

    service = _PlanService()
    env, planner = _Env(service), RosPlanner(None, timeout=0.5)
    service.unready = 10**6  # never an arena
    assert planner.wait_until_planning(env, timeout=0.2) == ["/"]
    assert len(service.asked) >= 2 and service.pending == []


def test_the_planners_own_compute_time_is_the_slowest_answers() -> None:
    """last_compute_s (train.csv's time/planner_ms) is what the planner nodes report they
    computed, the slowest sim's, not the learner's wait for the answers; 0 without an answer."""
    service = _PlanService()
    serve = service.serve

    def serve_timed() -> None:  # each answer reports 1 ms more than the one before
        serve()
        for k, future in enumerate(f for f in service.calls if f.response is not None):
            future.response.compute_time_s = 1e-3 * (k + 1)
    service.serve = serve_timed
    env, planner = _Env(service), RosPlanner(None, timeout=0.5)
    env.sims.append(types.SimpleNamespace(namespace="/b", step=0, num_envs=B, client=service))
    env.sim_publishes(0)
    u, h = planner(env)
    assert h.all() and planner.last_compute_s == pytest.approx(2e-3)  # two sims: 1 and 2 ms
    env.sims[0].step = env.sims[1].step = 7  # step 7's state never comes: no answer
    planner.timeout = 0.01
    u, h = planner(env)
    assert not h.any() and planner.last_compute_s == 0.0


@pytest.mark.parametrize("kind", ["events", "single"])
def test_real_plan_calls_leave_no_pending_request_and_no_task(kind) -> None:
    """Over a real rclpy service: each answer is the plan of its step, the client holds no
    request once the answer is collected, and the executor has nothing left to run for it (on
    the EventsExecutor, rclpy's own call_async leaves Client.remove_pending_request to run as
    a task first, one more spin of the learner's loop per answer)."""
    import rclpy
    from rclpy.node import Node

    from pripg_msgs.srv import Plan
    from pripg_ros.executors import make_executor

    context = rclpy.Context()
    rclpy.init(context=context, args=[])
    try:
        node = Node("pripg_plan_call_probe", context=context, start_parameter_services=False)

        def answer(request, response):
            response.step, response.num_envs, response.action_dim = request.step, B, 2
            response.u_dagger = codecs.f32(np.full(2 * B, float(request.step)))
            response.valid = [True] * B
            return response

        node.create_service(Plan, "probe_plan", answer)
        client = node.create_client(Plan, "probe_plan")
        executor = make_executor(kind, context)
        executor.add_node(node)
        spins = []

        def spin_until(done, what, timeout) -> bool:
            for _ in range(int(timeout / 0.01)):
                if done():
                    return True
                spins.append(what)
                executor.spin_once(timeout_sec=0.01)
            return done()

        env = types.SimpleNamespace(sims=[types.SimpleNamespace(step=0, num_envs=B, client=client)],
                                    _spin_until=spin_until)
        assert spin_until(client.service_is_ready, "service", 5.0)
        planner = RosPlanner(None, timeout=2.0)
        for t in range(1, 8):
            planner.request(env)
            env.sims[0].step = t
            u, h = planner(env)
            assert h.all() and (u == float(t)).all()
            assert client._pending_requests == {}
        ran = []  # nothing is left for the executor: no task per answer
        executor.create_task(lambda: ran.append(1))
        executor.spin_once(timeout_sec=0.5)
        assert ran == [1]
        executor.shutdown()
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
