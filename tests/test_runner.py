"""Runner: run folder, planner-guided loop, exact resume, Ctrl-C, PPO, the project's own env."""

import csv
import json
import os
import signal
import types

import numpy as np
import pytest
import torch

from pripg_learner_node.config import RunConfig
from pripg_learner_node.modules.policy_file import load_policy
from pripg_learner_node.runners.metrics import MetricsWriter
from pripg_learner_node.runners.runner import Runner, make_gym_vector_env

torch.set_num_threads(1)  # small networks: threads only add overhead


class StatefulPendulum:
    """Gymnasium's Pendulum-v1 vector env (same-step autoreset) with a privileged() view for a
    synthetic planner and get_state/set_state for exact resume."""

    def __init__(self, num_envs=2):
        self.env = make_gym_vector_env("Pendulum-v1", num_envs)

    def __getattr__(self, name):
        return getattr(self.env, name)

    def reset(self, seed=None, options=None):
        return self.env.reset(seed=seed, options=options)

    def step(self, actions):
        return self.env.step(actions)

    def privileged(self):
        theta = np.array([e.unwrapped.state[0] for e in self.env.envs])
        theta_dot = np.array([e.unwrapped.state[1] for e in self.env.envs])
        return types.SimpleNamespace(position=np.stack([np.cos(theta), np.sin(theta)], 1),
                                     yaw=theta_dot, full_state=np.zeros((len(theta), 0)))

    def get_state(self):
        out = []
        for e in self.env.envs:
            bg = e.unwrapped.np_random.bit_generator.state
            out.append({"state": torch.tensor(e.unwrapped.state, dtype=torch.float64),
                        "rng": json.dumps(bg), "elapsed": int(e._elapsed_steps)})
        return {"envs": out}

    def set_state(self, state):
        self.env.reset()  # gymnasium refuses step() before a reset; then overwrite the state
        for e, s in zip(self.env.envs, state["envs"]):
            e.unwrapped.state = s["state"].numpy().copy()
            e.unwrapped.np_random.bit_generator.state = json.loads(s["rng"])
            e._elapsed_steps = s["elapsed"]


def synthetic_planner(env):
    """A damping 'planner': u = -2 theta_dot, unavailable (h = 0) in about a third of the steps.
    Like every planner_fn it reads what it needs from the env (here its privileged() view)."""
    privileged = env.privileged()
    u = np.clip(-2.0 * privileged.yaw, -2.0, 2.0).astype(np.float32)[:, None]
    return u, np.floor(np.abs(privileged.yaw) * 1e4) % 3 != 0


def tiny_config(tmp_path, algo="p2p_sac", total=400, **kw):
    cfg = RunConfig(algo=algo, total_steps=total, num_envs=2, eval_every=200, eval_episodes=2,
                    checkpoint_every=200, log_every=100, run_dir=str(tmp_path / algo),
                    progress=False, tensorboard=False, seed=7)
    cfg.network.hidden_sizes = (32, 32)
    cfg.sac.batch_size = 32
    cfg.sac.learning_starts = 50  # updates by the first log row (100)
    cfg.sac.buffer_capacity = 2000
    cfg.p2p.planner_capacity = 1000
    cfg.p2p.schedule.plateau_steps = 150
    cfg.accel.schedule.plateau_steps = 150
    cfg.accel.schedule.anneal_steps = 100
    cfg.ppo.rollout_steps = 50
    cfg.ppo.minibatch_size = 50
    cfg.ppo.epochs = 2
    for k, v in kw.items():
        setattr(cfg, k, v)
    return cfg


def read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_run_folder_and_metrics(tmp_path):
    cfg = tiny_config(tmp_path, "p2p_sac", tensorboard=True)
    env = StatefulPendulum()
    result = Runner(cfg, env, planner_fn=synthetic_planner,
                    eval_env=make_gym_vector_env("Pendulum-v1", 2)).train()
    run = tmp_path / "p2p_sac"
    assert result["env_steps"] == 400 and not result["interrupted"]
    assert RunConfig.from_dict(json.loads((run / "config.json").read_text())) == cfg
    train = read_csv(run / "train.csv")
    assert [int(r["env_steps"]) for r in train] == [100, 200, 300, 400]
    for key in ("schedule/beta", "schedule/maturity", "gate/mean", "loss/critic", "loss/actor",
                "loss/anchor", "alpha", "rate/env_steps_per_s", "rate/updates_per_s",
                "episode/return"):
        assert key in train[0], key
    assert [float(r["schedule/maturity"]) for r in train] == [0.0, 1.0, 1.0, 1.0]
    assert float(train[0]["gate/mean"]) == 1.0 and float(train[-1]["gate/mean"]) < 1.0
    evals = read_csv(run / "eval.csv")
    assert [int(r["env_steps"]) for r in evals] == [200, 400]
    assert (run / "tensorboard").is_dir() and any((run / "tensorboard").iterdir())
    for name in ("last.pt", "policy_last.pt", "policy_best.pt"):
        torch.load(run / "checkpoints" / name, weights_only=True)
    actor, meta = load_policy(run / "checkpoints" / "policy_best.pt")
    assert meta["algo"] == "p2p_sac" and meta["action_low"] == [-2.0]
    out = actor.act_deterministic(torch.zeros(3, 3))
    assert out.shape == (3, 1) and torch.all(out.abs() <= 2.0)


@pytest.mark.parametrize("flush", [True, False])
def test_the_runner_flushes_subnormals_on_its_thread_by_default(tmp_path, flush):
    """RunConfig.flush_denormals (default on): float32 subnormals compute as 0 on the thread
    that runs the updates (Adam's decaying moments otherwise slow the update down)."""
    tiny = torch.tensor([1e-39])  # a subnormal float32
    assert float(tiny * 1.0) != 0.0  # IEEE, as every test starts (conftest.py)
    cfg = tiny_config(tmp_path, "sac", flush_denormals=flush)
    assert RunConfig().flush_denormals
    Runner(cfg, StatefulPendulum())
    assert (float(tiny * 1.0) == 0.0) == flush


def test_behavior_substitution_and_buffer_routing_in_the_loop(tmp_path):
    cfg = tiny_config(tmp_path, "p2p_sac", total=300, eval_every=0)
    runner = Runner(cfg, StatefulPendulum(), planner_fn=synthetic_planner)
    runner.train()
    dp, do = runner.agent.buffer.planner_buffer, runner.agent.buffer.online_buffer
    assert len(dp) == 152 and len(do) == 148  # t <= T_p = 150: D_P (vector steps of 2)
    h = dp.data["planner_valid"][: len(dp)] > 0
    assert 0 < h.sum() < len(dp)
    np.testing.assert_array_equal(dp.data["action"][: len(dp)][h],
                                  dp.data["planner_action"][: len(dp)][h])
    h_o = do.data["planner_valid"][: len(do)] > 0
    assert h_o.any()
    online_actions = do.data["action"][: len(do)][h_o]
    assert not np.any(online_actions == do.data["planner_action"][: len(do)][h_o])


@pytest.mark.parametrize("algo", ["p2p_sac", "accel_sac", "sac", "ppo"])
def test_exact_resume(tmp_path, algo):
    total = 400
    straight = Runner(tiny_config(tmp_path / "a", algo, total=total), StatefulPendulum(),
                      planner_fn=synthetic_planner)
    straight.train()
    half = Runner(tiny_config(tmp_path / "b", algo, total=total // 2), StatefulPendulum(),
                  planner_fn=synthetic_planner)
    half.train()
    resumed = Runner(tiny_config(tmp_path / "b", algo, total=total), StatefulPendulum(),
                     planner_fn=synthetic_planner)
    resumed.train(resume=True)
    assert resumed.env_steps == straight.env_steps == total
    a, b = straight.agent.state_dict(), resumed.agent.state_dict()
    for key in ("actor", "critic", "value"):
        if key in a:
            for k in a[key]:
                torch.testing.assert_close(a[key][k], b[key][k], rtol=0, atol=0)
    if "buffer" in a:
        torch.testing.assert_close(a["buffer"], b["buffer"], rtol=0, atol=0)
    np.testing.assert_array_equal(straight.obs, resumed.obs)
    assert straight.recent == resumed.recent
    # the CSV logs of the resumed run read like the straight run's: no row twice
    for group in ("train", "eval"):
        steps = [r["env_steps"] for r in MetricsWriter(tmp_path / "b", tensorboard=False).read(group)]
        expected = [r["env_steps"] for r in MetricsWriter(tmp_path / "a", tensorboard=False).read(group)]
        assert steps == expected, group


def test_resume_drops_the_rows_a_lost_attempt_logged_after_the_checkpoint(tmp_path):
    cfg = tiny_config(tmp_path, "sac", total=200)  # ends with last.pt at 200 env steps
    Runner(cfg, StatefulPendulum()).train()
    writer = MetricsWriter(cfg.run_dir, tensorboard=False)
    ckpt_steps = 200
    writer.write("train", ckpt_steps + 50, {"loss/critic": 1.0})  # logged by an attempt that died
    cfg.total_steps = 300
    Runner(cfg, StatefulPendulum()).train(resume=True)
    steps = [int(r["env_steps"]) for r in writer.read("train")]
    assert steps == sorted(set(steps)) and ckpt_steps + 50 not in steps


def test_resume_purges_the_lost_attempts_tensorboard_points(tmp_path):
    """The TensorBoard writer of a resumed run has purge_step = checkpoint step + 1: the points
    an attempt that died logged after the checkpoint are gone from the curves, so every step of
    every tag appears once."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    cfg = tiny_config(tmp_path, "sac", total=200, tensorboard=True)  # last.pt at 200 env steps
    Runner(cfg, StatefulPendulum()).train()
    lost = MetricsWriter(cfg.run_dir, tensorboard=True)  # an attempt that logged past 200, then died
    for step in (300, 400):
        lost.write("train", step, {"loss/critic": 123.0})
    lost.close()
    cfg.total_steps = 400
    Runner(cfg, StatefulPendulum()).train(resume=True)
    events = EventAccumulator(str(tmp_path / "sac" / "tensorboard"))
    events.Reload()
    tags = events.Tags()["scalars"]
    assert "train/loss/critic" in tags and "train/rate/env_steps_per_s" in tags
    for tag in tags:
        steps = [e.step for e in events.Scalars(tag)]
        assert len(steps) == len(set(steps)), (tag, steps)
    critic = events.Scalars("train/loss/critic")
    assert [e.step for e in critic] == [100, 200, 300, 400]
    assert all(e.value != 123.0 for e in critic)


def test_ctrl_c_saves_and_resume_finishes(tmp_path):
    cfg = tiny_config(tmp_path, "p2p_sac", total=300, eval_every=0, checkpoint_every=0)
    calls = {"n": 0}

    def interrupting_planner(env):
        calls["n"] += 1
        if calls["n"] == 60:
            os.kill(os.getpid(), signal.SIGINT)
        return synthetic_planner(env)

    result = Runner(cfg, StatefulPendulum(), planner_fn=interrupting_planner).train()
    assert result["interrupted"] and result["env_steps"] == 120
    ckpt = tmp_path / "p2p_sac" / "checkpoints" / "last.pt"
    assert ckpt.exists()
    resumed = Runner(cfg, StatefulPendulum(), planner_fn=synthetic_planner)
    result = resumed.train(resume=True)
    assert not result["interrupted"] and result["env_steps"] == 300


def test_bad_inputs(tmp_path):
    cfg = tiny_config(tmp_path, "p2p_sac")
    with pytest.raises(ValueError, match="same-step"):
        import gymnasium as gym
        Runner(cfg, gym.make_vec("Pendulum-v1", num_envs=2, vectorization_mode="sync"))
    with pytest.raises(AttributeError, match="privileged"):  # the planner_fn reads the env
        Runner(cfg, make_gym_vector_env("Pendulum-v1", 2), planner_fn=synthetic_planner).train()
    runner = Runner(cfg, StatefulPendulum(), planner_fn=lambda p: (np.zeros((3, 1)), np.ones(3)))
    with pytest.raises(ValueError, match="planner_fn must return"):
        runner.train()
    with pytest.raises(ValueError):
        RunConfig(algo="dqn")
    from pripg_learner_node.config import validate
    plain = RunConfig(algo="sac")
    plain.sac.buffer_capacity = 100
    validate(plain)  # C_P < C only constrains P2P-SAC
    p2p = RunConfig(algo="p2p_sac")
    p2p.sac.buffer_capacity = 100
    with pytest.raises(ValueError, match="C_P"):
        Runner(p2p, StatefulPendulum())


def test_project_env_and_reap_planner(tmp_path):
    vector_env = pytest.importorskip("pripg_sim_node.vector_env")
    from pripg_learner_node.runners.runner import reap_planner_fn
    env = vector_env.make_vector_env("kinematic", num_envs=4, seed=0)
    planner = pytest.importorskip("pripg_planner_node.planner_agent").PlannerAgent([env.arena])
    cfg = tiny_config(tmp_path, "p2p_sac", total=800, eval_every=400, eval_episodes=4)
    cfg.p2p.schedule.plateau_steps = 600
    runner = Runner(cfg, env, planner_fn=reap_planner_fn(planner),
                    eval_env=vector_env.make_vector_env("kinematic", num_envs=4, seed=1),
                    planner_reset=planner.reset)
    runner.train()
    dp = runner.agent.buffer.planner_buffer
    assert len(dp) == 604 and dp.data["planner_valid"][:604].mean() > 0.5
    assert np.all(np.abs(dp.data["action"][:604]) <= 0.7)
    ev = read_csv(tmp_path / "p2p_sac" / "eval.csv")[-1]
    for key in ("success_rate", "crash_rate", "path_optimality", "runtime_s", "average_velocity"):
        assert key in ev
    assert 0.0 <= float(ev["success_rate"]) + float(ev["crash_rate"]) <= 100.0


def _reap_runner(run_dir, total):
    """P2P-SAC on the kinematic arena with REAP in-process (PlannerAgent, the planner node's)."""
    vector_env = pytest.importorskip("pripg_sim_node.vector_env")
    from pripg_learner_node.runners.runner import reap_planner_fn
    from pripg_planner_node.planner_agent import PlannerAgent

    env = vector_env.make_vector_env("kinematic", num_envs=4, seed=0)
    planner = PlannerAgent([env.arena])
    cfg = tiny_config(run_dir, "p2p_sac", total=total, eval_every=0, checkpoint_every=0)
    cfg.p2p.schedule.plateau_steps = 1000  # u = u_dagger where h = 1: the planner drives
    return Runner(cfg, env, planner_fn=reap_planner_fn(planner), planner_reset=planner.reset)


def test_exact_resume_with_the_reap_planner(tmp_path):
    """REAP's warm starts (and lag history) are in the checkpoint: a run stopped at 400 env steps
    and resumed in a new Runner, env and planner ends as the same run without a break."""
    total = 1200
    straight = _reap_runner(tmp_path / "a", total)
    straight.train()
    _reap_runner(tmp_path / "b", 400).train()
    data = torch.load(tmp_path / "b/p2p_sac/checkpoints/last.pt", weights_only=True)
    assert isinstance(data["runner"]["planner_state"]["planner_state"], bytes)
    resumed = _reap_runner(tmp_path / "b", total)
    resumed.train(resume=True)
    a, b = straight.agent.state_dict(), resumed.agent.state_dict()
    h = a["buffer"]["planner"]["data"]["planner_valid"][:total]
    assert h.float().mean() > 0.5
    torch.testing.assert_close(a["buffer"], b["buffer"], rtol=0, atol=0)
    for k in a["actor"]:
        torch.testing.assert_close(a["actor"][k], b["actor"][k], rtol=0, atol=0)


class _Recorder:
    """StatefulPendulum logging its step calls (an in-process env)."""

    def __init__(self, log):
        self.env, self.log = StatefulPendulum(), log
        self._action = None

    def __getattr__(self, name):
        return getattr(self.env, name)

    def step(self, action):
        self.log.append("step")
        return self.env.step(action)


class _AsyncRecorder(_Recorder):
    """With RosVectorEnv's step_async / step_wait, logging the calls."""

    def step_async(self, action):
        self.log.append("step_async")
        self._action = action

    def step_wait(self):
        self.log.append("step_wait")
        return self.env.step(self._action)


def _one_step_each(log: list, first: str | None, last: str) -> list[list[str]]:
    """The log cut into vector steps, each from `first` (None: any event) to `last`."""
    steps, cur = [], []
    for event in log:
        cur.append(event)
        if event == last:
            steps.append(cur)
            cur = []
    assert not cur and all(first in (None, s[0]) for s in steps), (steps[:3], cur)
    return steps


def _in_step_order(step: list[str], threaded: bool, before: list[str], after: list[str],
                   env_work: str) -> bool:
    """step == before + [update, updated, env_work] + after, where with the update thread the
    middle three may interleave, with update before updated."""
    middle = step[len(before):len(step) - len(after)]
    if step[:len(before)] != before or step[len(step) - len(after):] != after:
        return False
    if not threaded:
        return middle == ["update", "updated", env_work]
    return sorted(middle) == sorted(["update", "updated", env_work]) and \
        middle.index("update") < middle.index("updated")


def _log_updates(agent, log) -> None:
    update = agent.update
    agent.update = lambda: (log.append("update"), update(), log.append("updated"))[1]


@pytest.mark.parametrize("env", ["async", "in_process-threaded", "in_process"])
@pytest.mark.parametrize("algo", ["p2p_sac", "ppo"])
def test_off_policy_update_runs_while_the_env_steps(tmp_path, algo, env):
    """SAC family: with step_async (RosVectorEnv): step_async, update (from the buffer before
    this step), step_wait, observe. In-process: the update and the env's step, at once with
    RunConfig.update_thread, else one after the other; then observe. PPO: step, observe,
    update (its rollout must hold the step first)."""
    log = []
    threaded = env == "in_process-threaded"
    runner = Runner(tiny_config(tmp_path, algo, total=200, update_thread=threaded),
                    (_AsyncRecorder if env == "async" else _Recorder)(log),
                    planner_fn=synthetic_planner)
    agent = runner.agent
    observe = agent.observe
    agent.observe = lambda batch: (log.append("observe"), observe(batch))[1]
    _log_updates(agent, log)
    runner.train()
    if algo == "p2p_sac" and env == "async":
        steps = _one_step_each(log, "step_async", "observe")
        assert all(_in_step_order(s, False, ["step_async"], ["observe"], "step_wait")
                   for s in steps), steps[:3]
    elif algo == "p2p_sac":
        steps = _one_step_each(log, None, "observe")
        assert all(_in_step_order(s, threaded, [], ["observe"], "step") for s in steps), steps[:3]
    else:
        steps = _one_step_each(log, "step", "updated")
        assert all(s == ["step", "observe", "update", "updated"] for s in steps), steps[:3]
    assert len(steps) == 100 and agent.num_updates > 0


def test_the_update_thread_overlaps_the_env_step(tmp_path):
    """RunConfig.update_thread, in-process: the update runs on another thread while this one
    is in the env's step (each waits for the other to have started: one after the other would
    deadlock), and a seeded run trains exactly as with the update on the main thread."""
    import threading

    class Meeting(_Recorder):
        def step(self, action):
            in_wait.set()
            met.append(in_update.wait(10))
            return super().step(action)

    in_wait, in_update, met, threads = threading.Event(), threading.Event(), [], set()
    runner = Runner(tiny_config(tmp_path / "a", "sac", total=200), Meeting([]),
                    planner_fn=synthetic_planner)
    update = runner.agent.update

    def meeting_update():
        threads.add(threading.current_thread().name)
        in_update.set()
        met.append(in_wait.wait(10))
        out = update()
        in_wait.clear()
        in_update.clear()
        return out
    runner.agent.update = meeting_update
    runner.train()
    assert met and all(met) and threads and threading.current_thread().name not in threads
    # the same training, update on the main thread
    plain = Runner(tiny_config(tmp_path / "b", "sac", total=200, update_thread=False),
                   StatefulPendulum(), planner_fn=synthetic_planner)
    plain.train()
    for p, q in zip(runner.agent.actor.parameters(), plain.agent.actor.parameters()):
        torch.testing.assert_close(p, q, rtol=0, atol=0)


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="one core: a BLAS team of one thread is the default")
def test_the_update_thread_computes_with_the_callers_threads_and_flushing():
    """The worker thread runs the BLAS and torch as the training thread does: one thread for
    the compiled update's sgemm calls (a new thread starts with one per core, and the extra
    BLAS thread spun on the core that the env step or the sim and planner nodes need), and
    FTZ/DAZ."""
    import threading

    from pripg_learner_node.algorithms.fast import kernel
    from pripg_learner_node.runners.update_thread import UpdateThread

    lib, address = kernel.load(), kernel.sgemm_address()
    assert lib is not None and address is not None, kernel.load_error()
    a, b, c = torch.randn(256, 256), torch.randn(256, 256), torch.empty(256, 256)

    def products() -> tuple[set[int], int, bool]:
        for _ in range(20):  # a size MKL would split across threads
            lib.sac_gemm_check(address, 256, 256, 256, a.data_ptr(), b.data_ptr(), c.data_ptr())
        return (set(map(int, os.listdir("/proc/self/task"))), threading.get_native_id(),
                float(torch.tensor([1e-39]) * 1.0) == 0.0)

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        threads, _, _ = products()  # this thread's own BLAS threads, if any, exist from here on
        with UpdateThread(flush_denormals=True) as thread:
            (in_worker, worker, flushed), _ = thread.run(products, lambda: None)
    finally:
        torch.set_num_threads(before)
    assert in_worker - threads == {worker}, "the update's BLAS started threads of its own"
    assert flushed


def test_train_csv_tells_where_a_vector_step_goes(tmp_path):
    """time/<part>_ms, ms per vector step over each row's steps: the env's step and the update
    as long as they take at least, and the planner's time as a planner_fn that computes
    elsewhere reports it (last_compute_s), not the wall time the loop waited for it."""
    import time

    class SlowEnv(StatefulPendulum):
        def step(self, actions):
            time.sleep(3e-3)
            return super().step(actions)

    class RemotePlanner:
        last_compute_s = 0.0

        def __call__(self, env):
            time.sleep(2e-3)  # the wait for the answer...
            self.last_compute_s = 1.5e-3  # ... of a plan computed in 1.5 ms
            return synthetic_planner(env)

    runner = Runner(tiny_config(tmp_path, "p2p_sac", total=200, update_thread=False), SlowEnv(),
                    planner_fn=RemotePlanner())
    update = runner.agent.update

    def slow_update():
        out = update()
        if out:  # past learning_starts: an update ran
            time.sleep(4e-3)
        return out
    runner.agent.update = slow_update
    runner.train()
    rows = read_csv(tmp_path / "p2p_sac" / "train.csv")
    assert [int(r["env_steps"]) for r in rows] == [100, 200]
    for row in rows:
        assert float(row["time/planner_ms"]) == pytest.approx(1.5)
        assert float(row["time/env_ms"]) >= 3.0
        assert float(row["time/act_ms"]) > 0.0
    # learning_starts 50 of the first row's 100 env steps: updates in about half its steps
    assert 1.5 <= float(rows[0]["time/update_ms"]) < float(rows[1]["time/update_ms"])
    assert float(rows[1]["time/update_ms"]) >= 4.0


class _PipelinedPlanner:
    """A planner_fn with request(env), like ros_vector_env.RosPlanner: the Runner asks for the
    next state's plan right after step_async and collects it at the start of the next step.
    Records what each call returned, to check the transitions against it."""

    def __init__(self, log):
        self.log, self.answers = log, []

    def request(self, env):
        self.log.append("request")

    def __call__(self, env):
        self.log.append("plan")
        u, h = synthetic_planner(env)  # the state the env is in now: s_t of this step
        self.answers.append((u.copy(), h.copy()))
        return u, h


def test_pipelined_plan_request_goes_out_before_the_update(tmp_path):
    """With step_async and a planner_fn.request, one vector step is: plan (collect s_t's),
    act, step_async, request (s_{t+1}'s, computed while we update), update, step_wait,
    observe; the stored transition keeps the u_dagger and h planned for its own s_t."""
    log = []
    planner = _PipelinedPlanner(log)
    runner = Runner(tiny_config(tmp_path, "p2p_sac", total=200), _AsyncRecorder(log),
                    planner_fn=planner)
    agent = runner.agent
    stored = []
    observe = agent.observe
    agent.observe = lambda batch: (log.append("observe"), stored.append(batch), observe(batch))[2]
    _log_updates(agent, log)
    runner.train()
    steps = _one_step_each(log, "plan", "observe")
    assert len(steps) == 100 and all(
        _in_step_order(s, False, ["plan", "step_async", "request"], ["observe"], "step_wait")
        for s in steps), steps[:3]
    assert len(stored) == len(planner.answers) == 100
    for batch, (u, h) in zip(stored, planner.answers):
        np.testing.assert_array_equal(batch.planner_valid, h)
        np.testing.assert_array_equal(batch.planner_action, np.where(h[:, None], u, 0.0))
    assert any(b.planner_valid.any() for b in stored) and not all(b.planner_valid.all() for b in stored)
