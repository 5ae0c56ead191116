"""The planner nodes' warm starts in the learner's checkpoint, over each planner's
pripg/planner_state service (pripg_msgs/PlannerState): what RosPlanner.get_state / set_state do.

save(env) -> {"format": FORMAT, "planners": [{"namespace", "step", "num_envs", "state"}]}: "state"
is the warm starts (opaque bytes: planner_agent's packed PlannerAgent state) that the planner of
that sim planned the learner's current step from, which the resumed run's first step is planned
from too. The learner has that step's observation, so its privileged state was published
before; the planner may still be planning it, and a GET that comes first is asked again for up
to TIMEOUT s. A planner that does not give it (gone, partitioned away, never got the state) is
saved with state None; restore() then asks its node, which keeps the warm starts of its last
planned steps, and a planner that cannot give them plans that step as an episode start (cold).

restore(env, saved): SET every planner's warm starts for its step, before the sims are restored
(a sim's SET publishes that step's privileged state again, which the planner then plans from
them); False, with a warning, when one cannot (the run goes on, that sim's planner cold).
"""

from __future__ import annotations

import logging
import time
from typing import Any

from pripg_learner_node.ros.sim_states import call

log = logging.getLogger(__name__)

FORMAT = "pripg-graph-planners-v1"
TIMEOUT = 5.0  # s: how long a GET of a step the planner has not planned yet is asked again


def _request(op: int, step: int, state: bytes = b"") -> Any:
    from pripg_msgs.srv import PlannerState

    return PlannerState.Request(op=op, step=int(step), state=state)


def client(env: Any, sim: Any) -> tuple[Any, bool]:
    """(the PlannerState client of `sim`'s planner, whether it was made just now)."""
    from pripg_core import topics
    from pripg_learner_node.ros.ros_vector_env import namespaced_topic
    from pripg_msgs.srv import PlannerState

    if sim.planner_state_client is not None:
        return sim.planner_state_client, False
    sim.planner_state_client = env.node.create_client(PlannerState,
                                                      namespaced_topic(sim.namespace, topics.PLANNER_STATE))
    return sim.planner_state_client, True


def _get(env: Any, sim: Any, step: int, discover: bool) -> tuple[Any | None, str]:
    """The GET answer of `sim`'s planner for `step`, asked again while it is not planned yet;
    discover: wait up to TIMEOUT s for the service to appear (else, for a client made before:
    none now, None at once)."""
    from pripg_msgs.srv import PlannerState

    service, new = client(env, sim)
    if not (discover or new or service.service_is_ready()):
        return None, "no planner_state service"
    deadline = time.monotonic() + TIMEOUT
    while True:
        answer = call(env, service, _request(PlannerState.Request.GET, step), TIMEOUT)
        if answer is None:
            return None, f"no answer within {TIMEOUT:.0f} s"
        if answer.ok:
            return answer, ""
        if time.monotonic() > deadline:
            return None, answer.message
        env._spin_until(lambda: False, "planner state", 0.02)  # let its state come in


def save(env: Any) -> dict:
    """The planners' warm starts for the learner's steps (state None: left to the node)."""
    planners = []
    for sim in env.sims:
        state = None
        if sim.namespace not in env.silent:
            answer, why = _get(env, sim, sim.step, discover=False)
            if answer is None:
                log.warning("the planner of sim %s did not give its warm starts for step %d (%s): the "
                            "checkpoint leaves them to the planner node", sim.namespace, sim.step, why)
            else:
                state = bytes(answer.state)
        planners.append({"namespace": sim.namespace, "step": int(sim.step), "num_envs": int(sim.num_envs),
                         "state": state})
    return {"format": FORMAT, "planners": planners}


def restore(env: Any, saved: Any) -> bool:
    """SET every planner's saved warm starts for its step; False (logged) if one cannot."""
    from pripg_msgs.srv import PlannerState

    if not isinstance(saved, dict) or saved.get("format") != FORMAT:
        log.warning("the checkpoint's planner state is not a %s state: the planners start cold", FORMAT)
        return False
    names = [p["namespace"] for p in saved["planners"]]
    if names != [sim.namespace for sim in env.sims]:
        log.warning("the checkpoint holds the planners of sims %s, this run has %s: the planners start cold",
                    names, [s.namespace for s in env.sims])
        return False
    ok = True
    for sim, entry in zip(env.sims, saved["planners"]):
        state = entry["state"]
        if state is None:  # left to the planner node
            answer, why = _get(env, sim, entry["step"], discover=True)
            if answer is None:
                log.warning("the planner of sim %s cannot give back its warm starts for step %d (%s): it plans "
                            "that step cold", sim.namespace, entry["step"], why)
                ok = False
                continue
            state = bytes(answer.state)
        answer = call(env, client(env, sim)[0], _request(PlannerState.Request.SET, entry["step"], state), TIMEOUT)
        if answer is None or not answer.ok:
            log.warning("the planner of sim %s did not restore its warm starts for step %d (%s): it plans that "
                        "step cold", sim.namespace, entry["step"], "no answer" if answer is None else answer.message)
            ok = False
            continue
        log.info("the planner of sim %s restored its warm starts for step %d", sim.namespace, entry["step"])
    return ok
