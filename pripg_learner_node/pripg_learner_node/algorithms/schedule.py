"""Deterministic three-phase maturity schedule, Definition (Schedule) of Section V-B.

    plateau   0 <= t <= T_p:          M_t = 0, beta_t = beta_0
    annealing T_p < t <= T_p + T_d:   M_t = 0, beta_t = beta_0 - (t - T_p) / T_d (beta_0 - beta_f)
    maturity  t > T_p + T_d:          M_t = 1, beta_t = beta_f   (absorbing)

t counts environment steps summed over all environments (config.py). T_d = 0 collapses the
annealing phase: maturity starts right after T_p. Maturity is absorbing: once M_t = 1 has been
reached the schedule never returns to M_t = 0 (t only grows, and the latch `_mature` makes this
explicit also if a caller asks for an earlier t).

The same object serves Accelerated SAC's plateau-then-decay schedule with beta_f = 0 (there
the "mature" phase simply means beta_t = 0).
"""

from __future__ import annotations

from pripg_learner_node.config import ScheduleConfig, validate_schedule

PLATEAU, ANNEALING, MATURITY = "plateau", "annealing", "maturity"


class MaturitySchedule:
    """beta_t and M_t as functions of the env-step count t."""

    def __init__(self, config: ScheduleConfig | None = None) -> None:
        self.config = config or ScheduleConfig()
        validate_schedule(self.config)
        self.t = 0
        self._mature = False

    def phase(self, t: int | None = None) -> str:
        t = self.t if t is None else int(t)
        c = self.config
        if self._mature or t > c.plateau_steps + c.anneal_steps:
            return MATURITY
        if t <= c.plateau_steps:
            return PLATEAU
        return ANNEALING

    def maturity(self, t: int | None = None) -> int:
        """M_t in {0, 1}."""
        return int(self.phase(t) == MATURITY)

    def beta(self, t: int | None = None) -> float:
        """beta_t in [beta_f, beta_0]."""
        t = self.t if t is None else int(t)
        c = self.config
        phase = self.phase(t)
        if phase == PLATEAU:
            return float(c.beta_0)
        if phase == MATURITY:
            return float(c.beta_f)
        frac = (t - c.plateau_steps) / c.anneal_steps
        return float(c.beta_0 - frac * (c.beta_0 - c.beta_f))

    def advance(self, steps: int) -> None:
        """Move t forward by `steps` env steps (one vector step: steps = B)."""
        if steps < 0:
            raise ValueError(f"schedule time only moves forward, got steps={steps}")
        self.t += int(steps)
        if self.phase() == MATURITY:
            self._mature = True

    def state_dict(self) -> dict:
        return {"t": self.t, "mature": self._mature}

    def load_state_dict(self, state: dict) -> None:
        self.t = int(state["t"])
        self._mature = bool(state["mature"])
