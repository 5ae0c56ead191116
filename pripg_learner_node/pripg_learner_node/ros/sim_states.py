"""The sim nodes' states in the learner's checkpoint, over each sim's pripg/sim_state service
(pripg_msgs/SimState): what RosVectorEnv.get_state / set_state / connect do.

save(env) -> {"format": FORMAT, "sims": [{"namespace", "step", "num_envs", "state"}]}: "state" is
the sim's packed envs (opaque bytes: the sim node's env_state format) at the learner's step of
that sim. A sim that did not answer the step the learner stopped at (a network partition) is
saved with state None: its node still holds that step's state (it keeps the one before its last
step too, in case it stepped but its answer was lost), and restore() asks it for it then.

restore(env, saved): SET every sim's state (after a GET first where it is None); False, with a
warning, when a sim cannot give or take it (restarted since, or a different sim): the Runner
then resets the env. A checkpoint of other sim namespaces than the run's is a ValueError (one
line), since its observations and episode counters are of those sims' envs.

connect(env): every sim's batch size and step from its current state, without resetting it
(a resumed run; `train` calls it instead of reset).
"""

from __future__ import annotations

import logging
import time
from typing import Any

log = logging.getLogger(__name__)

FORMAT = "pripg-graph-sims-v1"
ATTEMPT_S = 2.0  # a service answer can be lost while a new client's reader is matched: ask again


def call(env: Any, client: Any, request: Any, timeout: float) -> Any | None:
    """The answer of the service `client` (a sim's SimState, a planner's PlannerState), or None
    within `timeout` s (the request resent every ATTEMPT_S s)."""
    deadline = time.monotonic() + timeout
    if not env._spin_until(client.service_is_ready, "state service", timeout):
        return None
    while (left := deadline - time.monotonic()) > 0:
        future = client.call_async(request)
        if env._spin_until(future.done, "state service", min(ATTEMPT_S, left)):
            return future.result()
        client.remove_pending_request(future)
    return None


def _request(op: int, step: int, state: bytes = b"") -> Any:
    from pripg_msgs.srv import SimState

    return SimState.Request(op=op, step=int(step), state=state)


def _get(env: Any, sim: Any, step: int, timeout: float) -> tuple[Any | None, str]:
    from pripg_msgs.srv import SimState

    answer = call(env, sim.state_client, _request(SimState.Request.GET, step), timeout)
    if answer is None:
        return None, f"no answer within {timeout:.0f} s"
    if not answer.ok:
        return None, answer.message
    return answer, ""


def save(env: Any) -> dict:
    """The sims' states at the learner's steps (state None: held by a silent sim)."""
    sims = []
    for sim in env.sims:
        state = None
        if sim.namespace not in env.silent:
            answer, why = _get(env, sim, sim.step, env.timeout)
            if answer is None:
                log.warning("sim %s did not give its state at step %d (%s): the checkpoint leaves it to "
                            "the sim node", sim.namespace, sim.step, why)
            else:
                state = bytes(answer.state)
        sims.append({"namespace": sim.namespace, "step": int(sim.step), "num_envs": int(sim.num_envs),
                     "state": state})
    return {"format": FORMAT, "sims": sims}


def restore(env: Any, saved: dict) -> bool:
    """SET every sim's saved state; False (logged) if one cannot be restored."""
    from pripg_msgs.srv import SimState

    if not isinstance(saved, dict) or saved.get("format") != FORMAT:
        log.warning("the checkpoint's env state is not a %s state", FORMAT)
        return False
    names = [s["namespace"] for s in saved["sims"]]
    if names != [sim.namespace for sim in env.sims]:
        raise ValueError(f"the checkpoint holds the sims {names}, this run has {[s.namespace for s in env.sims]}: "
                         f"resume with --sim-namespaces {' '.join(names)}")
    for sim, entry in zip(env.sims, saved["sims"]):
        state = entry["state"]
        if state is None:  # left to the sim node at the partition
            answer, why = _get(env, sim, entry["step"], env.timeout)
            if answer is None:
                log.warning("sim %s cannot give back its state at step %d (%s)", sim.namespace, entry["step"], why)
                return False
            state = bytes(answer.state)
        answer = call(env, sim.state_client, _request(SimState.Request.SET, entry["step"], state), env.timeout)
        if answer is None or not answer.ok:
            log.warning("sim %s did not restore its state at step %d (%s)", sim.namespace, entry["step"],
                        "no answer" if answer is None else answer.message)
            return False
        sim.num_envs, sim.step = int(answer.num_envs), int(answer.step)
        sim.inbox.clear()
        log.info("sim %s restored at step %d (%d envs)", sim.namespace, sim.step, sim.num_envs)
    env._set_num_envs(sum(s.num_envs for s in env.sims))
    env.silent = set()
    return True


def connect(env: Any) -> None:
    """Every sim's batch size and step, from its current state; RuntimeError naming a sim
    that does not answer."""
    for sim in env.sims:
        answer, why = _get(env, sim, -1, env.timeout)
        if answer is None:
            raise RuntimeError(f"sim node {sim.namespace} did not give its state ({why})")
        sim.num_envs, sim.step = int(answer.num_envs), int(answer.step)
        sim.inbox.clear()
    env._set_num_envs(sum(s.num_envs for s in env.sims))
