"""Kinematic backend: a vectorized numpy stand-in for the MuJoCo Go2 with the same interface.

Model per env, one control step dt = 0.02 s (50 Hz):
    v_{t+1}   = v_t + a (u_t - v_t),  a = 1 - exp(-dt / tau)          (first-order velocity lag)
    psi_{t+1} = psi_t + dt (wz_hold(psi_t) + w_bias + sigma_w xi_t)     (heading drift, yaw hold)
    p_{t+1}   = p_t + dt R(psi_t) v_{t+1}                               (body -> world, frames.py)
with u_t the body-frame (v_x, v_y) command, wz_hold the heading hold of TaskConfig.yaw_hold
(gain 1.5 towards the spawn yaw, like the MuJoCo backend), w_bias a per-episode constant yaw-rate
bias ~ N(0, yaw_bias_std^2) and xi_t ~ N(0, 1) white noise. Collision uses Arena.in_collision
(the disc of robot_radius against cylinders and walls); the kinematic robot never falls.

Fitted to the MuJoCo backend (go2_mujoco.py, dt 0.005, position actuators, velocity trim and
yaw hold): see KinematicFit below for the numbers and how they were obtained.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pripg_core.arena import Arena
from pripg_core.task import TaskConfig


@dataclass(frozen=True)
class KinematicFit:
    """Parameters of the kinematic model, fitted to go2_mujoco.Go2Sim (benchmarks/bench_sim.py
    --fit reproduces the numbers with Go2Config() defaults).

    tau: time constant of the first-order lag from the commanded to the measured body
        velocity (s). Fit: after 0.5 s standing, step the command 0 -> 0.3 and 0 -> 0.5 m/s in
        vx and in vy (yaw hold on), record the trunk's heading-frame velocity for 3 s, smooth it
        with a 5-tick moving average, and pick tau on a 5 ms grid minimising the squared error
        to 1 - exp(-t / tau) (fit_first_order_tau). Results 0.16 / 0.195 (vx 0.3 / 0.5),
        0.255 / 0.205 (vy 0.3 / 0.5); the mean 0.20 s is used. The Go2 driver's command slew
        limit and the velocity trim (with its anti-windup, Go2Config.trim_window) are inside
        this lag. Cross-check: over random piecewise-constant commands the 0.3 s (REAP horizon)
        position prediction error of this model, started from the measured velocity, is mean
        0.023 m / p95 0.059 m at tau 0.20 (0.022 / 0.048 at 0.27, 0.023 / 0.048 at 0.35: flat
        in tau), against 0.062 / 0.161 m for a pure single integrator.
    speed_gain: steady-state ratio measured/commanded speed: the velocity trim makes it 1
        (bench_sim tracking errors <= 0.02 m/s for 0.1-0.5 m/s).
    yaw_bias_std: std of the per-episode yaw-rate bias (rad/s) left under the yaw hold: the
        measured mean yaw error over 115 s of random commands was -0.0003 rad, i.e. a bias of
        1.5 * 0.0003 = 0.0004 rad/s; 0.005 rad/s is kept as a small episode-to-episode spread.
    yaw_noise_std: std of the white yaw-rate noise per step (rad/s). Under the hold the yaw
        error is an Ornstein-Uhlenbeck process with std sigma_w sqrt(dt / (2 k)), k = 1.5; the
        measured error std 0.015 rad (0.86 deg) gives sigma_w = 0.015 sqrt(2 k / dt) = 0.18.
    """

    tau: float = 0.2
    speed_gain: float = 1.0
    yaw_bias_std: float = 0.005
    yaw_noise_std: float = 0.18


KINEMATIC_FIT = KinematicFit()


def fit_first_order_tau(
    t: np.ndarray, response: np.ndarray, taus: np.ndarray | None = None, smooth: int = 5
) -> float:
    """Least-squares time constant of 1 - exp(-t / tau) to a normalized step response.

    response is measured / commanded velocity at times t (s) after the step; a `smooth`-tick
    moving average removes the gait oscillation first (the `smooth` ends are left out).
    """
    t = np.asarray(t, dtype=np.float64)
    v = np.asarray(response, dtype=np.float64)
    if t.shape != v.shape or t.ndim != 1 or len(t) <= 2 * smooth:
        raise ValueError("t and response must be 1-D of equal length > 2 * smooth")
    taus = np.linspace(0.02, 1.0, 197) if taus is None else np.asarray(taus, dtype=np.float64)
    vs = np.convolve(v, np.ones(smooth) / smooth, mode="same")[smooth:-smooth]
    ts = t[smooth:-smooth]
    sse = ((vs[None, :] - (1.0 - np.exp(-ts[None, :] / taus[:, None]))) ** 2).sum(axis=1)
    return float(taus[int(np.argmin(sse))])


class KinematicBackend:
    """B kinematic robots stepped together (all arrays have leading dimension B)."""

    full_state_dim = 2  # [vx_body, vy_body]

    def __init__(
        self, num_envs: int, config: TaskConfig | None = None, fit: KinematicFit = KINEMATIC_FIT
    ) -> None:
        if int(num_envs) < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        if fit.tau <= 0:
            raise ValueError(f"KinematicFit.tau must be > 0, got {fit.tau}")
        self.num_envs = int(num_envs)
        self.config = config or TaskConfig()
        self.fit = fit
        self._alpha = 1.0 - np.exp(-self.config.control_dt / fit.tau)
        b = self.num_envs
        self._p = np.zeros((b, 2))
        self._psi = np.zeros(b)
        self._psi_ref = np.zeros(b)
        self._v = np.zeros((b, 2))
        self._w_bias = np.zeros(b)
        self._rng = np.random.default_rng(0)
        # Obstacles per env, used only when arenas differ between envs (randomization).
        self._centers: np.ndarray | None = None
        self._arena = self.config.arena

    # ---------------------------------------------------------------------------- reset
    def reset_envs(
        self,
        index: np.ndarray,
        positions: np.ndarray,
        yaws: np.ndarray,
        rng: np.random.Generator,
        arenas: list[Arena] | None = None,
    ) -> None:
        """Place the robots of envs `index` (int array) at rest at positions (M, 2), yaws (M,).

        rng draws the per-episode heading bias; arenas (one per index) switch to per-env
        obstacle geometry (obstacle randomization).
        """
        index = np.asarray(index, dtype=np.int64)
        self._rng = rng
        self._p[index] = positions
        self._psi[index] = yaws
        self._psi_ref[index] = yaws
        self._v[index] = 0.0
        self._w_bias[index] = rng.normal(0.0, self.fit.yaw_bias_std, size=len(index))
        if arenas is not None:
            if self._centers is None:
                c = self._arena.obstacle_centers()
                self._centers = np.repeat(c[None], self.num_envs, axis=0)
            for i, a in zip(index.tolist(), arenas):
                self._centers[i] = a.obstacle_centers()

    # ----------------------------------------------------------------------------- step
    def step(self, u_body: np.ndarray) -> None:
        """Advance one control step under body-frame commands u_body (B, 2)."""
        cfg = self.config
        dt = cfg.control_dt
        self._v += self._alpha * (self.fit.speed_gain * u_body - self._v)
        wz = cfg.yaw_hold(self._psi, self._psi_ref) + self._w_bias
        if self.fit.yaw_noise_std > 0:
            wz = wz + self.fit.yaw_noise_std * self._rng.standard_normal(self.num_envs)
        c, s = np.cos(self._psi), np.sin(self._psi)
        vx, vy = self._v[:, 0], self._v[:, 1]
        self._p[:, 0] += dt * (c * vx - s * vy)
        self._p[:, 1] += dt * (s * vx + c * vy)
        self._psi += dt * wz

    # ------------------------------------------------------------------------- readings
    def position(self) -> np.ndarray:
        return self._p.copy()

    def yaw(self) -> np.ndarray:
        return self._psi.copy()

    def full_state(self) -> np.ndarray:
        return self._v.copy()

    def collided(self) -> np.ndarray:
        """Arena.in_collision of each robot disc, against its own env's obstacles."""
        if self._centers is None:
            return self._arena.in_collision(self._p)
        a = self._arena
        r = a.robot_radius
        d = np.linalg.norm(self._p[:, None, :] - self._centers, axis=-1) - a.obstacle_radii()
        return (d <= r).any(axis=-1) | (a.wall_distances(self._p) <= r).any(axis=-1)

    def fallen(self) -> np.ndarray:
        return np.zeros(self.num_envs, dtype=bool)

    def readings(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """position(), collided() and fallen() together (the env's step)."""
        return self.position(), self.collided(), self.fallen()

    def snapshot(self) -> dict:
        """The robots as copies: position, heading and its reference, velocity, yaw bias, and
        the per-env obstacles (None: the arena's)."""
        return {"p": self._p.copy(), "psi": self._psi.copy(), "psi_ref": self._psi_ref.copy(),
                "v": self._v.copy(), "w_bias": self._w_bias.copy(),
                "centers": None if self._centers is None else self._centers.copy()}

    def restore(self, snap: dict, rng: np.random.Generator) -> None:
        """Put a snapshot() back; rng: the env's generator (it draws the heading noise)."""
        b = self.num_envs
        values = {k: np.array(snap[k], dtype=np.float64) for k in ("p", "psi", "psi_ref", "v", "w_bias")}
        for k, shape in (("p", (b, 2)), ("psi", (b,)), ("psi_ref", (b,)), ("v", (b, 2)), ("w_bias", (b,))):
            if values[k].shape != shape:
                raise ValueError(f"kinematic state {k} has shape {values[k].shape}, need {shape}")
        self._p, self._psi, self._psi_ref = values["p"], values["psi"], values["psi_ref"]
        self._v, self._w_bias = values["v"], values["w_bias"]
        self._centers = None if snap["centers"] is None else np.array(snap["centers"], dtype=np.float64)
        self._rng = rng

    def close(self) -> None:
        pass
