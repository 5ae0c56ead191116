"""Delay compensation for REAP: plan from where the lagging robot will be, not where it is.

REAP's model is the single integrator z+ = z + dt u of eq. (LinearModel): a commanded velocity
acts at once. The Go2 follows a velocity command with a first-order lag of ~0.2 s
(KINEMATIC_FIT.tau of pripg_sim_node, fitted to the MuJoCo Go2), so a plan computed at z_t
takes effect only once the robot has travelled about tau v_t further; near a cylinder that
overshoot (~10 cm at 0.5 m/s) carries it deep into the tightened margin. The standard remedy
for an actuation delay in MPC is to start the prediction from the state at the time the input
takes effect. Here

    z_pred = z_t + lookahead * v_hat_t,

with v_hat_t the robot's velocity estimated from the positions REAP already receives (finite
differences, exponentially smoothed): no velocity topic and no knowledge of which action was
executed (during P2P-SAC the learner's action often is). A position jump larger than
`jump` per step (an episode reset, a teleport) restarts the estimate at zero for that env.
lookahead = 0 gives the paper's planner (plan from z_t).

docs/results.md gives the measurements behind the default lookahead of 0.2 s.
"""

from __future__ import annotations

import numpy as np


class LagCompensator:
    """Per-env velocity estimate from successive positions and the predicted plan start."""

    def __init__(self, lookahead: float, smoothing: float, jump: float, dt: float,
                 max_speed: float) -> None:
        if lookahead < 0 or not 0.0 < smoothing <= 1.0 or jump <= 0 or dt <= 0 or max_speed <= 0:
            raise ValueError("LagCompensator: need lookahead >= 0, 0 < smoothing <= 1, "
                             "jump > 0, dt > 0, max_speed > 0")
        self.lookahead, self.smoothing, self.jump = float(lookahead), float(smoothing), float(jump)
        self.dt, self.max_speed = float(dt), float(max_speed)
        self._z: np.ndarray | None = None  # (B, 2) last position
        self._v: np.ndarray | None = None  # (B, 2) smoothed velocity

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Forget the history (all envs, or those where mask is True)."""
        if mask is None or self._z is None:
            self._z = self._v = None
            return
        mask = np.asarray(mask, dtype=bool)
        self._z[mask] = np.nan  # the next position starts a fresh estimate
        self._v[mask] = 0.0

    def keep(self, mask: np.ndarray) -> None:
        """Keep the history of the envs where mask is True (the batch shrinks)."""
        if self._z is not None:
            mask = np.asarray(mask, dtype=bool)
            self._z, self._v = self._z[mask], self._v[mask]

    def state(self) -> dict[str, np.ndarray | None]:
        """The history (copies): last positions z and smoothed velocities v, None before any."""
        return {"z": None if self._z is None else self._z.copy(),
                "v": None if self._v is None else self._v.copy()}

    def set_state(self, state: dict[str, np.ndarray | None]) -> None:
        """Put a state() back; ValueError if it is not one."""
        z, v = state.get("z"), state.get("v")
        if z is None or v is None:
            if z is not None or v is not None:
                raise ValueError("lag compensator state: z and v must both be given or both be None")
            self._z = self._v = None
            return
        z, v = np.array(z, dtype=np.float64), np.array(v, dtype=np.float64)
        if z.ndim != 2 or z.shape[1] != 2 or v.shape != z.shape:
            raise ValueError(f"lag compensator state: z {z.shape} and v {v.shape} must both be (B, 2)")
        self._z, self._v = z, v

    def velocity(self) -> np.ndarray | None:
        return None if self._v is None else self._v.copy()

    def update(self, z: np.ndarray) -> np.ndarray:
        """Feed this step's positions (B, 2); returns the smoothed velocity estimate (B, 2)."""
        if self._z is None or self._z.shape != z.shape:
            self._z, self._v = z.copy(), np.zeros_like(z)
            return self._v.copy()
        step = z - self._z
        fresh = ~np.isfinite(step).all(axis=1) | (np.abs(step).max(axis=1) > self.jump)
        raw = np.where(fresh[:, None], 0.0, step / self.dt)
        v = self._v + self.smoothing * (raw - self._v)
        v[fresh] = 0.0
        speed = np.linalg.norm(v, axis=1, keepdims=True)
        v *= np.minimum(1.0, self.max_speed / np.maximum(speed, 1e-12))
        self._z, self._v = z.copy(), v
        return v.copy()

    def predict(self, z: np.ndarray) -> np.ndarray:
        """update(z), then z + lookahead * v_hat: where the plan's first input takes effect."""
        v = self.update(z)
        return z + self.lookahead * v
