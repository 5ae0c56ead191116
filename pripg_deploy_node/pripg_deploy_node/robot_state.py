"""What the robot says back: its sport mode (unitree_go/SportModeState), its answers
(unitree_api/Response codes), and the stand-up sequence. ROS-free; go2_node.py feeds it.

The Go2's sport service executes Move only while it stands in sport mode: SportModeState.mode
1 (balanceStand) or 3 (locomotion). Every other mode (0 idle, 5 lieDown, 6 jointLock after
StandUp, 7 damping, 8 recoveryStand, ...) does not walk.

How a refusal is noticed: Move goes out with header.policy.noreply = true, as Unitree's
SportClient sends it (no answer wanted at 50 Hz), so the robot's refusal is read from its state:
a mode that does not walk while the node commands it. SportModeState comes at a few hundred Hz,
so one state message (a few ms) shows it; the run stops once the robot has refused for
refusal_timeout. A state older than state_timeout stops the commands until a fresh one comes
(as a stale pose does). Without a state topic the node sends
Move wanting an answer instead, and a non-zero answer code is the refusal. Requests that want
an answer (StandUp, BalanceStand, StopMove) count every code, whatever the state says.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field

from pripg_core import sport_api

MODE_NAMES = {0: "idle", 1: "balanceStand", 2: "pose", 3: "locomotion", 5: "lieDown", 6: "jointLock",
              7: "damping", 8: "recoveryStand", 10: "sit", 11: "frontFlip", 12: "frontJump", 13: "frontPounce"}
WALKING_MODES = frozenset({1, 3})
API_NAMES = {sport_api.DAMP: "Damp", sport_api.BALANCE_STAND: "BalanceStand", sport_api.STOP_MOVE: "StopMove",
             sport_api.STAND_UP: "StandUp", sport_api.STAND_DOWN: "StandDown",
             sport_api.RECOVERY_STAND: "RecoveryStand", sport_api.MOVE: "Move"}


def mode_name(mode: int | None) -> str:
    """'7 damping' for a mode number; 'unknown' before any state."""
    return "unknown" if mode is None else f"{mode} {MODE_NAMES.get(mode, 'other')}"


@dataclass
class RobotWatch:
    """The robot's last mode and its answers; whether it refuses (refusal(now))."""

    state_timeout: float = 0.2
    refusal_timeout: float = 0.2
    mode: int | None = None
    state_time: float = -math.inf
    states: int = 0
    codes: Counter = field(default_factory=Counter)  # answer code -> count
    answers: dict[int, int] = field(default_factory=dict)  # request id -> code (recent)
    refused_answer: tuple[int, int] | None = None  # (api id, code) of the last refused Move answer
    refused_answer_time: float = -math.inf
    refusing_since: float | None = None

    def on_state(self, mode: int, now: float) -> None:
        self.mode, self.state_time = int(mode), now
        self.states += 1

    def on_answer(self, request_id: int, api_id: int, code: int, now: float) -> None:
        self.codes[int(code)] += 1
        self.answers[int(request_id)] = int(code)
        if len(self.answers) > 256:
            self.answers.pop(next(iter(self.answers)))
        if api_id == sport_api.MOVE and code != 0:
            self.refused_answer, self.refused_answer_time = (api_id, int(code)), now
        elif api_id == sport_api.MOVE:
            self.refused_answer = None

    def state_age(self, now: float) -> float:
        return now - self.state_time

    def fresh(self, now: float) -> bool:
        return self.state_age(now) <= self.state_timeout

    def walks(self) -> bool:
        return self.mode in WALKING_MODES

    def why_not_walking(self, now: float, use_state: bool) -> str | None:
        """Why a Move would be refused now (None: it would walk, as far as the node can tell). A
        state that is only late is no refusal: the node stops and waits for a fresh one."""
        if use_state:
            if self.mode is None:
                return "no robot state yet"
            if not self.walks():
                return f"mode {mode_name(self.mode)} does not walk"
        if self.refused_answer is not None:
            return f"Move answered with code {self.refused_answer[1]}"
        return None

    def refusal(self, now: float, use_state: bool) -> str | None:
        """While commanding: the reason once the robot has refused for refusal_timeout, else None
        (refused() is True from the first refusing check on)."""
        why = self.why_not_walking(now, use_state)
        if why is None:
            self.refusing_since = None
            return None
        if self.refusing_since is None:
            self.refusing_since = now
        return why if now - self.refusing_since >= self.refusal_timeout else None

    def refused(self) -> bool:
        return self.refusing_since is not None

    def reset(self) -> None:
        """A new run (activation): earlier refusals are forgotten."""
        self.refusing_since = None
        self.refused_answer = None


STAND_UP_STEPS = (sport_api.STAND_UP, sport_api.BALANCE_STAND)


@dataclass
class StandUp:
    """StandUp then BalanceStand, each answered with code 0, then a walking mode; step(now,
    answer_code, walks) says what to do next."""

    timeout: float = 5.0
    index: int = 0
    sent_at: float | None = None
    request_id: int | None = None
    done: bool = False

    def next_request(self) -> int | None:
        """The api id to send now, or None (waiting, or done)."""
        if self.done or self.sent_at is not None or self.index >= len(STAND_UP_STEPS):
            return None
        return STAND_UP_STEPS[self.index]

    def sent(self, request_id: int, now: float) -> None:
        self.request_id, self.sent_at = request_id, now

    def step(self, now: float, code: int | None, walks: bool) -> str | None:
        """After a request went out: code is its answer (None: not yet). Returns an error line
        when the sequence fails, else None (done once `done`)."""
        if self.done:
            return None
        if self.index >= len(STAND_UP_STEPS):  # both answered: wait for a standing mode
            if walks:
                self.done = True
                return None
            if now - self.sent_at > self.timeout:
                return f"the robot answered StandUp and BalanceStand but shows no walking mode within {self.timeout:g} s"
            return None
        if self.sent_at is None:
            return None
        api = API_NAMES[STAND_UP_STEPS[self.index]]
        if code is None:
            if now - self.sent_at > self.timeout:
                return f"no answer to {api} within {self.timeout:g} s"
            return None
        if code != 0:
            return f"the robot refused {api} (code {code})"
        self.index += 1
        if self.index < len(STAND_UP_STEPS):
            self.sent_at = None
        else:
            self.sent_at = now  # the wait for a walking mode starts now
        return None
