"""Simulator benchmark: MuJoCo Go2 rates, kinematic rate, walking tracking, falls; kinematic fit.

    python benchmarks/bench_sim.py [--long] [--fit] [--out DIR] [--rates-only]

Prints one JSON object. Definitions:
  - env step = one 50 Hz control tick of one env (pi_ll inference + 4 physics steps at dt 0.005 s);
    env_steps_per_s counts N x calls; physics_steps_per_s = env_steps_per_s x substeps.
  - raw_mj_step_per_s: mj_step alone on one MjData of the same model (arena included), on a
    recorded walking trajectory, interleaved with the env timing in 150-call chunks (RawPhysics).
  - ratio_to_physics_limit = physics_steps_per_s / raw_mj_step_per_s, per round, median
    (goal >= 0.7).
  - backend tick = the MuJoCo backend's part of an env step (Go2MujocoBackend.step: command,
    pi_ll, joint targets, physics, contacts; .readings(): positions and termination flags),
    timed inside the same env loop; backend_ratio_to_physics_limit is its ratio to the same raw
    rate. The rest of an env step is the task layer (reward, outcome, info arrays, resets).
  - tracking: |mean measured - commanded| body velocity over 3 s after 5 s of settling, yaw hold on.
  - --long: falls in 300 s of random commands (a new uniform command in [-0.5, 0.5]^2 every 2 s).
  - --fit: the kinematic model's fit (tau of the velocity step response; heading drift) and
    the 0.3 s position prediction error of the kinematic model in use against MuJoCo.
  - tick: "mujoco", tracking and falls use the compiled tick (go2_tick.py, an error if it is
    not built); "mujoco_python_tick" and the "_python_tick" entries are the Python tick
    (Go2Config(tick="python")), measured in the same run.
  All MuJoCo numbers use Go2Config() defaults (dt 0.005, position actuators, velocity trim
  with anti-windup, yaw hold gain 1.5).
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

import mujoco  # noqa: E402

from pripg_core.task import TaskConfig  # noqa: E402
from pripg_sim_node import go2_tick  # noqa: E402
from pripg_sim_node.go2_assets import find_go2_assets  # noqa: E402
from pripg_sim_node.go2_mujoco import Go2Config, Go2Sim  # noqa: E402
from pripg_sim_node.kinematic import KINEMATIC_FIT, fit_first_order_tau  # noqa: E402
from pripg_sim_node.vector_env import make_vector_env  # noqa: E402


class RawPhysics:
    """mj_step alone on one MjData of the model, on a recorded walking trajectory.

    A Go2Sim walks under random commands recording its actuator targets each tick, with a
    snapshot of its MjData every `segment` ticks; replay(n) runs the next n ticks of that ctrl
    sequence with mj_step only, from the snapshot where they start (MuJoCo is deterministic, so
    the replay visits the walking states and contacts), and returns the seconds it took
    (snapshot restores are not timed).
    """

    def __init__(self, model: mujoco.MjModel, ticks: int = 1500, segment: int = 50) -> None:
        sim = Go2Sim(config=Go2Config(), model=model, policy=None)
        rng = np.random.default_rng(0)
        sim.reset(-1.0, -1.0, np.pi / 2)
        self.model, self.sub, self.segment = model, sim.config.substeps, segment
        self.ctrls, self.snapshots = [], []
        cmd = np.zeros(3)
        for k in range(ticks):
            if k % segment == 0:
                self.snapshots.append(copy.copy(sim.data))
            if k % 100 == 0:
                cmd = np.array([*rng.uniform(-0.3, 0.3, 2), 0.0])
            sim.tick(cmd)
            self.ctrls.append(sim.data.ctrl.copy())
        self.data = mujoco.MjData(model)
        self._k = 0

    def replay(self, n: int) -> float:
        m, d, sub, elapsed = self.model, self.data, self.sub, 0.0
        while n > 0:
            k = self._k % len(self.ctrls)
            if k % self.segment == 0:
                mujoco.mj_copyData(d, m, self.snapshots[k // self.segment])
            run = min(n, self.segment - k % self.segment)
            t0 = time.perf_counter()
            for c in self.ctrls[k:k + run]:
                d.ctrl[:] = c
                for _ in range(sub):
                    mujoco.mj_step(m, d)
            elapsed += time.perf_counter() - t0
            self._k += run
            n -= run
        return elapsed


def _time_backend_ticks(backend) -> list[float]:
    """Wrap the backend's tick (step: pi_ll, joint targets, physics, contacts; readings:
    positions and termination flags) so that the env loop also measures the seconds spent in it;
    returns the accumulator [seconds]. The env's own bookkeeping (reward, outcome, info, resets)
    is what remains of env.step."""
    spent = [0.0]
    step, readings, clock = backend.step, backend.readings, time.perf_counter

    def timed_step(u):
        t = clock()
        step(u)
        spent[0] += clock() - t

    def timed_readings():
        t = clock()
        out = readings()
        spent[0] += clock() - t
        return out

    backend.step, backend.readings = timed_step, timed_readings
    return spent


def mujoco_env_rate(num_envs: int, rounds: int = 5, chunks: int = 10,
                    chunk_calls: int = 150, tick: str = "compiled") -> dict:
    """Env steps/s of make_vector_env("mujoco") against the raw mj_step rate (RawPhysics). The
    machine is shared and noisy, so the two are interleaved: each round alternates, `chunks`
    times, chunk_calls env.step calls with the same number of robot ticks of raw physics; a
    round's ratio is its env physics rate over its raw rate. Medians over rounds are reported,
    the ratio as the median of the per-round ratios. tick: Go2Config.tick."""
    env = make_vector_env("mujoco", num_envs=num_envs, seed=0, go2=Go2Config(tick=tick))
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    act = rng.uniform(-0.3, 0.3, (num_envs, 2)).astype(np.float32)
    for _ in range(20):
        env.step(act)
    sub = env.backend.go2.substeps
    raw = RawPhysics(env.backend.model)
    backend_time = _time_backend_ticks(env.backend)
    env_rates, raw_rates, tick_rates = [], [], []
    for _ in range(rounds):
        env_time = raw_time = 0.0
        backend_time[0] = 0.0
        for _ in range(chunks):
            act = rng.uniform(-0.3, 0.3, (num_envs, 2)).astype(np.float32)
            t0 = time.perf_counter()
            for _ in range(chunk_calls):
                env.step(act)
            env_time += time.perf_counter() - t0
            raw_time += raw.replay(chunk_calls * num_envs)
        env_rates.append(chunks * chunk_calls * num_envs / env_time)
        tick_rates.append(chunks * chunk_calls * num_envs / backend_time[0])
        raw_rates.append(chunks * chunk_calls * num_envs * sub / raw_time)
    ratios = [e * sub / r for e, r in zip(env_rates, raw_rates)]
    tick_ratios = [t * sub / r for t, r in zip(tick_rates, raw_rates)]
    steps, raw_med = float(np.median(env_rates)), float(np.median(raw_rates))
    return {"num_envs": num_envs, "tick": tick,
            "backend_ticks_per_s": round(float(np.median(tick_rates)), 1),
            "backend_ratio_to_physics_limit": round(float(np.median(tick_ratios)), 3),
            "backend_goal_0.7_met": float(np.median(tick_ratios)) >= 0.7,
            "rounds_backend_ratio": [round(r, 3) for r in tick_ratios],
            "env_steps_per_s": round(steps, 1),
            "physics_steps_per_s": round(steps * sub, 1), "substeps": sub,
            "raw_mj_step_per_s": round(raw_med, 1),
            "ratio_to_physics_limit": round(float(np.median(ratios)), 3),
            "goal_0.7_met": float(np.median(ratios)) >= 0.7,
            "rounds_ratio": [round(r, 3) for r in ratios],
            "rounds_env_steps_per_s": [round(r, 1) for r in env_rates],
            "rounds_raw_mj_step_per_s": [round(r, 1) for r in raw_rates]}


def kinematic_rate(num_envs: int = 1024, seconds: float = 2.0) -> dict:
    env = make_vector_env("kinematic", num_envs=num_envs, seed=0)
    env.reset(seed=0)
    act = np.random.default_rng(0).uniform(-0.7, 0.7, (num_envs, 2)).astype(np.float32)
    for _ in range(50):
        env.step(act)
    calls, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for _ in range(100):
            env.step(act)
        calls += 100
    return {"num_envs": num_envs,
            "env_steps_per_s": round(calls * num_envs / (time.perf_counter() - t0), 1)}


def _hold(sim: Go2Sim, vx: float, vy: float) -> np.ndarray:
    """(vx, vy, wz) with wz from the heading hold, for Go2Sim.tick (the Python tick)."""
    wz = TaskConfig().yaw_hold(sim.yaw(), sim.yaw_ref)
    return np.array([vx, vy, float(wz)])


def _walker(tick: str):
    """(a Go2Sim on a bare floor, step(vx, vy): one tick of the body-frame command under the
    heading hold), by the Python tick (Go2Sim.tick) or the compiled one (go2_tick)."""
    sim = Go2Sim(None, Go2Config())
    task = TaskConfig()
    if tick == "python":
        return sim, lambda vx, vy: sim.tick(_hold(sim, vx, vy))
    lib = go2_tick.load()
    if lib is None:
        raise SystemExit(f"error: the compiled Go2 tick: {go2_tick.load_error()}")
    compiled = go2_tick.CompiledTick(lib, sim.model, [sim], find_go2_assets().policy, task)
    return sim, lambda vx, vy: compiled.step(np.array([[vx, vy]]))


def tracking(speeds=(0.1, 0.2, 0.3, 0.4, 0.5, 0.7), tick: str = "compiled") -> list[dict]:
    sim, step = _walker(tick)
    out = []
    for s in speeds:
        for name, d in (("vx", (1, 0)), ("-vx", (-1, 0)), ("vy", (0, 1)), ("-vy", (0, -1)),
                        ("diag", (0.7071, 0.7071))):
            cmd = np.array(d) * s
            sim.reset(0.0, 0.0, np.pi / 2)
            vs = []
            for k in range(400):
                step(*cmd)
                if k >= 250:
                    vs.append(sim.body_velocity()[:2])
            err = float(np.linalg.norm(np.mean(vs, 0) - cmd))
            out.append({"speed": s, "direction": name, "error_m_s": round(err, 4),
                        "fell": sim.fallen()})
    return out


def falls_random(seconds: float = 300.0, seed: int = 0, tick: str = "compiled") -> dict:
    sim, step = _walker(tick)
    rng = np.random.default_rng(seed)
    sim.reset(0.0, 0.0, np.pi / 2)
    falls, ticks = 0, int(seconds / 0.02)
    yaw_err = []
    cmd = np.zeros(2)
    for k in range(ticks):
        if k % 100 == 0:
            cmd = rng.uniform(-0.5, 0.5, 2)
        step(*cmd)
        yaw_err.append(sim.yaw() - sim.yaw_ref)
        if sim.fallen():
            falls += 1
            sim.reset(0.0, 0.0, np.pi / 2)
    return {"tick": tick, "seconds": seconds, "falls": falls,
            "max_abs_yaw_error_deg": round(float(np.degrees(np.max(np.abs(yaw_err)))), 2)}


def kinematic_fit() -> dict:
    """tau of the first-order lag (least squares over a grid) from MuJoCo step responses, and
    the heading drift statistics under the yaw hold."""
    sim = Go2Sim(None, Go2Config())
    dt = 0.02
    t = dt * np.arange(1, 151)
    taus = np.linspace(0.05, 1.0, 191)
    fits = {}
    for name, cmd in (("vx0.3", (0.3, 0)), ("vx0.5", (0.5, 0)), ("vy0.3", (0, 0.3)),
                      ("vy0.5", (0, 0.5))):
        sim.reset(0.0, 0.0, np.pi / 2)
        for _ in range(25):  # stand first
            sim.tick(_hold(sim, 0.0, 0.0))
        c = np.array(cmd)
        axis = int(np.argmax(np.abs(c)))
        v = []
        for _ in range(len(t)):
            sim.tick(_hold(sim, *c))
            v.append(sim.body_velocity()[axis])
        fits[name] = fit_first_order_tau(t, np.array(v) / c[axis], taus)
    # heading: 120 s of random commands, yaw error under the hold
    rng = np.random.default_rng(1)
    sim.reset(0.0, 0.0, np.pi / 2)
    err = []
    cmd = np.zeros(2)
    for k in range(6000):
        if k % 100 == 0:
            cmd = rng.uniform(-0.5, 0.5, 2)
        sim.tick(_hold(sim, *cmd))
        err.append(sim.yaw() - sim.yaw_ref)
    err = np.array(err[250:])
    k_hold = TaskConfig().yaw_hold_gain
    pred = prediction_error(KINEMATIC_FIT.tau)
    return {"tau_per_response": fits, "tau": round(float(np.mean(list(fits.values()))), 3),
            "kinematic_fit_in_use": {"tau": KINEMATIC_FIT.tau,
                                     "yaw_noise_std": KINEMATIC_FIT.yaw_noise_std,
                                     "yaw_bias_std": KINEMATIC_FIT.yaw_bias_std},
            "yaw_error_mean_rad": round(float(err.mean()), 4),
            "yaw_error_std_rad": round(float(err.std()), 4),
            # OU process: std = sigma_w sqrt(dt / (2 k)); bias = k * mean error
            "yaw_noise_std": round(float(err.std() * np.sqrt(2 * k_hold / dt)), 4),
            "yaw_bias": round(float(k_hold * err.mean()), 4),
            "prediction_error_0.3s": pred}


def prediction_error(tau: float, seeds: int = 4, horizon: int = 15) -> dict:
    """Position error of the kinematic lag model (and of a single integrator) over the REAP
    horizon (15 steps = 0.3 s), started from the measured MuJoCo velocity, under random
    piecewise-constant commands in [-0.5, 0.5]^2 held 5-40 ticks."""
    sim = Go2Sim(None, Go2Config())
    a = 1.0 - np.exp(-0.02 / tau)
    lag, si = [], []
    for seed in range(seeds):
        rng = np.random.default_rng(seed)
        seq: list = []
        for _ in range(25):
            seq += [rng.uniform(-0.5, 0.5, 2)] * int(rng.integers(5, 40))
        sim.reset(0.0, 0.0, np.pi / 2)
        P, V = [], []
        for c in seq:
            d = sim.position()
            P.append(np.array([d[1], -d[0]]))  # body frame at yaw +90 deg
            V.append(sim.body_velocity()[:2])
            sim.tick(_hold(sim, *c))
        P, V, C = np.array(P), np.array(V), np.array(seq)
        for t in range(50, len(C) - horizon):
            v, p = V[t].copy(), np.zeros(2)
            for k in range(horizon):
                v += a * (C[t + k] - v)
                p += 0.02 * v
            lag.append(np.linalg.norm(P[t + horizon] - P[t] - p))
            si.append(np.linalg.norm(P[t + horizon] - P[t] - 0.02 * C[t:t + horizon].sum(0)))
    return {"tau": tau, "lag_model_mean_m": round(float(np.mean(lag)), 4),
            "lag_model_p95_m": round(float(np.percentile(lag, 95)), 4),
            "single_integrator_mean_m": round(float(np.mean(si)), 4),
            "single_integrator_p95_m": round(float(np.percentile(si, 95)), 4)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--long", action="store_true", help="300 s random-command fall check")
    ap.add_argument("--fit", action="store_true", help="fit the kinematic model")
    ap.add_argument("--out", default=None, help="optional folder for the JSON")
    ap.add_argument("--rates-only", action="store_true",
                    help="only the MuJoCo and kinematic rates (no tracking)")
    args = ap.parse_args()
    res: dict = {}
    res["mujoco"] = [mujoco_env_rate(1), mujoco_env_rate(8)]
    # the Python tick (Go2Config(tick="python")) in the same run, for the ratio between them
    res["mujoco_python_tick"] = [mujoco_env_rate(1, tick="python"),
                                 mujoco_env_rate(8, tick="python")]
    res["kinematic"] = kinematic_rate(1024)
    res["kinematic"]["goal_1e6_met"] = res["kinematic"]["env_steps_per_s"] >= 1e6
    if args.rates_only:
        print(json.dumps(res, indent=1))
        return
    for tick in ("compiled", "python"):
        tr = tracking(tick=tick)
        key = "" if tick == "compiled" else "_python_tick"
        res["tracking" + key] = tr
        res["tracking_max_error_up_to_0.5" + key] = max(r["error_m_s"] for r in tr
                                                        if r["speed"] <= 0.5)
        if args.long:
            res["falls_300s" + key] = falls_random(300.0, tick=tick)
    if args.fit:
        res["kinematic_fit"] = kinematic_fit()
    text = json.dumps(res, indent=1)
    print(text)
    if args.out:
        os.makedirs(args.out, exist_ok=True)
        with open(os.path.join(args.out, "bench_sim.json"), "w") as f:
            f.write(text)


if __name__ == "__main__":
    main()
