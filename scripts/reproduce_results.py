#!/usr/bin/env python3
"""Regenerate the paper's Table I and training-curve figure, on this machine or a Ray cluster.

Trains every (algorithm, seed) of the protocol with `ros2 run pripg_learner_node train
--in-process` (the same learner as the graph, without ROS, so several runs share the cores),
then evaluates each run's best policy and REAP alone on the same spawns of the MuJoCo Go2 arena,
and writes into --out: table1.csv and table1.md (mean +- std over seeds, the env steps each row
trained, each seed's best-checkpoint step, the success at reproduce.report_steps and of the last
policy), training_curves.png (drawn from eval_curves/ and train_curves/ alone, the per-run
curves kept outside the run folders), runs/ (a rerun skips what is done), planner/ (the planner
benchmark) and protocol.json (one record per invocation: command, commit, host, seeds, rows,
the resolved settings, wall times, the scheduler; paths relative to the repository).

The protocols are config/<protocol>.yaml, the files `train --config` reads: every run trains with
that file alone (the same runs as `train --config <protocol>`); its `reproduce` section gives the
seeds, the episodes per Table I policy and the steps whose periodic evaluation the table reports.
A finished run shorter than the protocol's total_steps is continued from its last checkpoint. The
best checkpoint is the one `evaluation.better` ranks first (BEST_RULE, printed with the table).

    .venv/bin/python scripts/reproduce_results.py --protocol cpu150k  # this 2-core CPU, 150k steps
    .venv/bin/python scripts/reproduce_results.py --protocol paper    # 5M steps, 5 seeds
    .venv/bin/python scripts/reproduce_results.py --protocol cpu150k --table-only   # seconds
    .venv/bin/python scripts/reproduce_results.py --protocol smoke    # minutes: checks the pipeline

Every training run and evaluation is a Ray task: embedded in this process by default, or on an
existing cluster with --address (the epilog of --help). A task whose worker dies starts again
(--max-retries) and resumes its run from the last checkpoint.
"""

from __future__ import annotations

import argparse
import csv
import ctypes
import json
import logging
import os
import platform
import re
import shlex
import shutil
import signal
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config"
RAY_VERSION = "2.61.0"  # requirements.txt's pin, whose nodes authenticate with a token (token auth)
PROTOCOLS = ("smoke", "cpu150k", "cpu", "paper")  # config/<name>.yaml, each with a `reproduce` section
ALGOS = ["p2p_sac", "accel_sac", "accel_sac_sub", "sac", "ppo"]  # the rows of Table I, in order
# a row that trains another algorithm with overrides of its own: Accelerated SAC as this
# project ran it before it followed the paper's text (the planner's action executed during
# the plateau, one of P2P-SAC's mechanisms), kept as a labelled row beside the paper's baseline
VARIANTS = {"accel_sac_sub": ("accel_sac", {"accel.substitute_during_plateau": True})}
METRICS = ["success_rate", "crash_rate", "path_optimality", "runtime_s", "average_velocity"]
# REAP alone, as the protocol configures it, and at the input bound of the authors' code
# (`planner_max_vel` 0.25 m/s per axis in their training script; the paper's text says 0.5):
# the rows whose runtime and velocity compare like with like with the paper's REAP
PLANNER_ROWS = {"reap": {}, "reap_u025": {"u_max": 0.25}}
LABELS = {"p2p_sac": "P2P-SAC", "accel_sac": "Accelerated SAC", "accel_sac_sub": "Accelerated SAC + substitution",
          "sac": "SAC", "ppo": "PPO", "reap": "REAP", "reap_u025": "REAP, u_max = 0.25 m/s (the authors' code)"}
# the paper's Table I (best checkpoints, 5 seeds): success % / crash % / path / runtime s / velocity m/s
PAPER = {"p2p_sac": "100 / 0 / 1.060 / 9.7 / 0.352", "accel_sac": "35 / 65 / 1.100 / 9.0 / 0.477",
         "reap": "100 / 0 / 1.10 / 12.26 / 0.353", "reap_u025": "100 / 0 / 1.10 / 12.26 / 0.353",
         "sac": "0 / - / - / - / -", "ppo": "0 / - / - / - / -"}


def load_protocol(name: str) -> dict:
    """The `reproduce` section of config/<name>.yaml: seeds, table_episodes and report_steps (the
    steps whose periodic evaluation Table I reports, e.g. the paper's 1M point). It says which
    runs and evaluations make the table, never how a run trains: a protocol name means the same
    runs to `train --config NAME` and here ("set" holds only this invocation's --set)."""
    from pripg_core import config_io

    path = CONFIG / f"{name}.yaml"
    section = config_io.load_yaml(path).get("reproduce")
    if not isinstance(section, dict) or not {"seeds", "table_episodes"} <= set(section):
        raise SystemExit(f"reproduce_results: error: {path} has no reproduce section with seeds and table_episodes")
    if section.get("set"):
        raise SystemExit(f"reproduce_results: error: {path}: reproduce.set would train other runs than "
                         f"`train --config {name}`; put those settings in a protocol file of their own")
    return {"file": str(path), "seeds": list(section["seeds"]), "episodes": int(section["table_episodes"]),
            "report_steps": [int(x) for x in section.get("report_steps") or []],
            "set": {}}


def relative(path: str | Path) -> str:
    """`path` relative to the repository where it lies inside it (protocol.json's paths)."""
    path = Path(path).resolve()
    try:
        return str(path.relative_to(ROOT))
    except ValueError:
        return str(path)


# ------------------------------------------------------------ the tasks (each in a Ray worker)
TRAIN_LOG = "train.log"  # a run's train stderr, every attempt appended (why a lost one stopped)
RESUMED = re.compile(r"resumed from \S+ at (\d+) env steps")  # the Runner's log line on resume


def _train_process(cmd: list[str], log: Path) -> tuple[int, str]:
    """Run `cmd` (train) in a process group of its own, stderr appended to `log`; returns its
    exit status and stdout. The process gets SIGKILL when the worker that started it dies, by
    any signal (Linux PR_SET_PDEATHSIG, kept across the exec of `ros2 run`), and its group gets
    SIGKILL when the task ends any other way (cancelled, failed): a run never outlives its
    task, so a retry never trains beside a lost attempt."""
    parent = os.getpid()
    prctl = ctypes.CDLL(None, use_errno=True).prctl if sys.platform == "linux" else None

    def die_with_parent() -> None:  # in the child, between fork and exec
        if prctl is not None:
            prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
        if os.getppid() != parent:  # the worker died before prctl took hold
            os._exit(1)

    with open(log, "a") as f:
        f.write(f"=== {time.strftime('%Y-%m-%dT%H:%M:%S')} on {platform.node()}: {shlex.join(cmd)}\n")
        f.flush()
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=f, text=True, start_new_session=True,
                                preexec_fn=die_with_parent)
        try:
            stdout, _ = proc.communicate()
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
    return proc.returncode, stdout


def code_commit() -> str | None:
    """The commit of the code that runs (git HEAD, "+dirty" when tracked files outside
    results/ differ from it), or None outside a git checkout: a protocol run in parts says
    which code trained each part."""
    try:
        head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short=12", "HEAD"], capture_output=True,
                              text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "--untracked-files=no", "--",
                                ".", ":(exclude)results"], capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None
    return head + ("+dirty" if dirty else "")


def _clear_run(run: Path) -> None:
    """Empty a run folder that has no resume checkpoint (an attempt lost before its first
    one), keeping train.log: the fresh start must not append to the lost attempt's metrics."""
    for child in run.iterdir():
        if child.name != TRAIN_LOG:
            shutil.rmtree(child) if child.is_dir() else child.unlink()


def _node_ip() -> str | None:
    """The address of the Ray node this task runs on (hosts may share a hostname), or None."""
    try:
        import ray

        return ray.util.get_node_ip_address()
    except Exception:  # noqa: BLE001  outside Ray, or Ray without a node: not recorded
        return None


def train_argv(algo: str, seed: int, proto: dict, run: Path, device: str | None) -> list[str]:
    """train's arguments for a fresh run of Table I's row `algo` (a learner or a VARIANTS
    row): the protocol file, its reproduce.set overrides, then the row's own."""
    learner, extra = VARIANTS.get(algo, (algo, {}))
    overrides = [arg for key, value in (proto["set"] | extra).items() for arg in ("--set", f"{key}={json.dumps(value)}")]
    return ["--config", proto["file"], "--algo", learner, "--seed", str(seed), *overrides, "--out", str(run),
            *(["--device", device] if device else [])]


def finished_runs(out: Path) -> dict[str, list[int]]:
    """The seeds of every finished run (a summary.json) under out/runs, per Table I row: the
    table covers them all, those of earlier invocations too (a protocol run in parts)."""
    found: dict[str, list[int]] = {}
    for summary in sorted((out / "runs").glob("*-s*/summary.json")):
        algo, _, seed = summary.parent.name.rpartition("-s")
        if algo in ALGOS and seed.isdigit():
            found.setdefault(algo, []).append(int(seed))
    return {algo: sorted(seeds) for algo, seeds in found.items()}


def train_run(algo: str, seed: int, proto: dict, out: Path, backend: str, device: str | None,
              threads: int) -> dict:
    """One training run of the protocol, out/runs/<algo>-s<seed>, with train --in-process; its
    summary (summary.json: train's, plus wall_s of this attempt, host, resumed_at_steps).
    A folder with a resume checkpoint (an attempt lost with its worker, an invocation stopped)
    continues exactly (train --resume); one without starts afresh; a finished one is skipped,
    unless it is shorter than the protocol's total_steps (proto["total_steps"]): then it
    continues to them (train --resume --steps), so a protocol is trained in parts.
    Raises ChildProcessError, which Ray retries, when train was killed or interrupted, and
    RuntimeError, which it does not, when train failed."""
    run = out / "runs" / f"{algo}-s{seed}"
    done = run / "summary.json"
    total = proto.get("total_steps")
    if done.exists():
        summary = json.loads(done.read_text())
        if total is None or summary.get("env_steps", 0) >= total or not (run / "checkpoints" / "last.pt").exists():
            return summary
        done.unlink()  # continued below: its summary is written again at the new end
    run.mkdir(parents=True, exist_ok=True)
    if (run / "checkpoints" / "last.pt").exists():
        argv = ["--resume", str(run), *(["--steps", str(total)] if total is not None else [])]
    else:
        _clear_run(run)
        argv = train_argv(algo, seed, proto, run, device)
    ros2 = Path(sys.prefix) / "bin" / "ros2"
    cmd = [str(ros2) if ros2.exists() else "ros2", "run", "pripg_learner_node", "train", "--in-process",
           "--no-progress", "--backend", backend, "--torch-threads", str(threads), *argv]
    t0, commit = time.time(), code_commit()  # the code this attempt loads
    status, stdout = _train_process(cmd, run / TRAIN_LOG)
    lines = [line for line in stdout.splitlines() if line.startswith("{")]
    summary = json.loads(lines[-1]) if lines else None
    if status < 0 or (status == 0 and summary is not None and summary.get("interrupted")):
        how = f"killed by {signal.Signals(-status).name}" if status < 0 else "interrupted"
        raise ChildProcessError(f"train was {how} (a new attempt resumes it from its last checkpoint)")
    if status != 0 or summary is None:
        log = (run / TRAIN_LOG).read_text().strip().splitlines()
        raise RuntimeError(f"train failed (exit status {status}): {log[-1] if log else ''} "
                           f"(see {run / TRAIN_LOG})")
    resumed = [int(step) for step in RESUMED.findall((run / TRAIN_LOG).read_text())]
    summary |= {"wall_s": round(time.time() - t0, 1), "host": platform.node(), "node_ip": _node_ip(), "commit": commit,
                "resumed_at_steps": resumed}
    done.write_text(json.dumps(summary, indent=2))
    return summary


def protocol_configs(proto: dict) -> tuple:
    """(RunConfig, TaskConfig, ReapConfig) of the protocol's runs: its file with the
    reproduce.set overrides; the run's steps, and the arena and planner Table I evaluates on."""
    from pripg_core import config_io
    from pripg_learner_node.train_node import REPRODUCE_SECTION, default_configs

    data = config_io.load_yaml(proto["file"])
    data.pop(REPRODUCE_SECTION, None)
    configs = default_configs().merge(data)
    for key, value in proto["set"].items():
        configs = configs.override(key, value)
    return configs.root, configs.sections["task"], configs.sections["reap"]


def evaluate_policy(path: Path, episodes: int, seed: int, backend: str, task) -> dict:
    import torch

    from pripg_learner_node.evaluation.evaluation import evaluate
    from pripg_learner_node.modules.policy_file import load_policy
    from pripg_sim_node.vector_env import make_vector_env

    actor, _ = load_policy(path)
    env = make_vector_env(backend, 8, seed=seed, config=task)

    def act(obs):
        with torch.no_grad():
            return actor.act_deterministic(torch.as_tensor(obs, dtype=torch.float32)).numpy()
    return evaluate(act, env, episodes, seed=seed).summary()


def evaluate_reap(episodes: int, seed: int, backend: str, task, reap) -> dict:
    from pripg_learner_node.evaluation.evaluation import evaluate_planner
    from pripg_planner_node.reap import ReapPlanner
    from pripg_sim_node.vector_env import make_vector_env

    env = make_vector_env(backend, 8, seed=seed, config=task)
    return evaluate_planner(ReapPlanner(env.arena, reap), env, episodes, seed=seed).summary()


def planner_config(row: str, reap):
    """The ReapConfig of a PLANNER_ROWS row: the protocol's with the row's own fields."""
    import dataclasses

    return dataclasses.replace(reap, **PLANNER_ROWS[row])


DIGITS = {"success_rate": 1, "crash_rate": 1, "path_optimality": 3, "runtime_s": 2, "average_velocity": 3,
          "final_eval_success": 1, "report": 1}


def planner_benchmark(out: Path, quick: bool) -> float | None:
    """benchmarks/bench_planner.py --out OUT (the anytime curve), unless OUT has its result;
    returns its wall time in seconds, or None when skipped."""
    if (out / "result.json").exists() and (out / "gap_curves.png").exists():
        return None
    t0 = time.time()
    cmd = [sys.executable, str(ROOT / "benchmarks" / "bench_planner.py"), "--out", str(out)]
    subprocess.run(cmd + (["--quick"] if quick else []), check=True, stdout=subprocess.DEVNULL)
    return round(time.time() - t0, 1)


def cached(path: Path, key: dict, compute) -> dict:
    """compute() once per key: a rerun reuses an evaluation whose inputs did not change."""
    if path.exists():
        stored = json.loads(path.read_text())
        if stored.get("key") == key:
            return stored["result"]
    result = compute()
    path.write_text(json.dumps({"key": key, "result": result}, indent=2))
    return result


def read_curve(path: Path) -> list[dict[str, float]]:
    """A run's periodic evaluations (eval.csv or its copy in eval_curves/), oldest first."""
    with open(path, newline="") as f:
        return [{k: float(v) if v not in ("", None) else float("nan") for k, v in row.items()}
                for row in csv.DictReader(f)]


def curve_facts(curve: list[dict[str, float]], report_steps: list[int]) -> dict:
    """What Table I reads from a run's periodic evaluations: the best one by evaluation.better
    (its step, whether it is the first evaluation, and its row), the last one (the env steps
    trained, its success %), and the success % at each of report_steps (NaN where the run did
    not evaluate there)."""
    from pripg_learner_node.evaluation.evaluation import better

    if not curve:
        raise ValueError("no periodic evaluation")
    best = None
    for row in curve:
        if better(best, row):
            best = row
    at = {int(r["env_steps"]): r["success_rate"] for r in curve}
    return {"best_step": int(best["env_steps"]), "best_is_first": best is curve[0], "best": best,
            "trained_steps": int(curve[-1]["env_steps"]), "final_eval_success": curve[-1]["success_rate"],
            "report": {step: at.get(step, float("nan")) for step in report_steps}}


def run_best_step(run: Path) -> int | None:
    """The step of the run's policy_best.pt (summary.json's best_eval), None if not recorded."""
    path = run / "summary.json"
    best = json.loads(path.read_text()).get("best_eval") if path.exists() else None
    return int(best["env_steps"]) if best and "env_steps" in best else None


def evaluate_run(algo: str, seed: int, proto: dict, out: Path, backend: str, task, configs_key: dict) -> dict:
    """Table I's row of one trained run (a task): its best policy (else its last) on the
    protocol's table_episodes fresh spawns, cached in the run's table1_eval.json; best_step is
    the step of the policy evaluated."""
    run = out / "runs" / f"{algo}-s{seed}"
    policy = run / "checkpoints" / "policy_best.pt"
    step = run_best_step(run)
    if not policy.exists():
        policy = policy.with_name("policy_last.pt")
        with open(run / "eval.csv") as f:
            steps = [int(r["env_steps"]) for r in csv.DictReader(f)]
        step = steps[-1] if steps else None
    key = {"policy": str(policy), "mtime": policy.stat().st_mtime, "episodes": proto["episodes"],
           "seed": 50_000 + seed, "backend": backend, **configs_key}
    result = cached(run / "table1_eval.json", key,
                    lambda: evaluate_policy(policy, proto["episodes"], 50_000 + seed, backend, task))
    return result | {"seed": seed, "episodes": proto["episodes"], "best_step": step}


def evaluate_planner_run(row: str, seed: int, proto: dict, out: Path, backend: str, task, reap,
                         configs_key: dict) -> dict:
    """Table I's row `row` of PLANNER_ROWS for one seed (a task): the planner alone on that
    seed's spawns, cached in runs/<row>_eval_s<seed>.json."""
    key = {"episodes": proto["episodes"], "seed": 50_000 + seed, "backend": backend, **configs_key,
           **({"planner": PLANNER_ROWS[row]} if PLANNER_ROWS[row] else {})}
    result = cached(out / "runs" / f"{row}_eval_s{seed}.json", key,
                    lambda: evaluate_reap(proto["episodes"], 50_000 + seed, backend, task, planner_config(row, reap)))
    return result | {"seed": seed, "episodes": proto["episodes"]}


def mean_std(values: list[float], digits: int) -> str:
    vals = [v for v in values if v == v]  # NaN where no episode succeeded
    if not vals:
        return "-"
    m = statistics.fmean(vals)
    if len(vals) == 1:  # one seed: no spread to show
        return f"{m:.{digits}f}"
    return f"{m:.{digits}f} ± {statistics.stdev(vals):.{digits}f}"


def steps_label(steps: int) -> str:
    """25000 -> 25k, 1000000 -> 1M, 1050000 -> 1.05M."""
    if steps >= 1_000_000:
        return f"{steps / 1e6:g}M"
    return f"{steps / 1e3:g}k" if steps >= 1000 else str(steps)


PERIODIC = "periodic"  # a row's source: its best step's periodic evaluation (no fresh-spawn one)
FRESH = "fresh"        # its best policy file on table_episodes fresh spawns
CSV_FIELDS = ["method", "seed", *METRICS, "episodes", "source", "best_step", "best_is_first", "trained_steps",
              "final_eval_success"]


def read_table_csv(path: Path) -> dict[tuple[str, int], dict]:
    """The per-seed rows of an earlier table1.csv, keyed by (method, seed); {} if none."""
    if not path.exists():
        return {}
    rows = {}
    with open(path, newline="") as f:
        for r in csv.DictReader(f):
            rows[(r["method"], int(r["seed"]))] = {
                "seed": int(r["seed"]), **{m: float(r[m]) if r.get(m) else float("nan") for m in METRICS},
                "episodes": int(r["episodes"]) if r.get("episodes") else None,
                "source": r.get("source") or FRESH,
                "best_step": int(r["best_step"]) if r.get("best_step") else None}
    return rows


def table_rows(evaluated: dict[tuple[str, int], dict], table: dict[str, list[int]], curves: Path,
               report_steps: list[int]) -> dict[str, list[dict]]:
    """Table I's per-seed rows: {method: [row per seed]}. A learner's row is its fresh-spawn
    evaluation (`evaluated`) when that evaluated the policy of its curve's best step (by
    evaluation.better), else the periodic evaluation of that step (source PERIODIC); with the
    best step, whether it is the first evaluation, the steps trained, the last evaluation's
    and report_steps' success % from curves/<method>-s<seed>.csv. Planner rows as evaluated."""
    out: dict[str, list[dict]] = {}
    for method, seeds in table.items():
        out[method] = []
        for seed in seeds:
            row = evaluated.get((method, seed))
            if method in PLANNER_ROWS:
                if row is None:
                    raise SystemExit(f"reproduce_results: error: no evaluation of {LABELS[method]} seed {seed}")
                out[method].append(dict(row, source=FRESH, best_step=None))
                continue
            path = curves / f"{method}-s{seed}.csv"
            if not path.exists():
                raise SystemExit(f"reproduce_results: error: {relative(path)} is missing (the run's eval curve)")
            facts = curve_facts(read_curve(path), report_steps)
            if row is None or row.get("best_step") != facts["best_step"]:
                best = facts["best"]
                row = {"seed": seed, **{m: best[m] for m in METRICS}, "episodes": int(best["episodes"]),
                       "source": PERIODIC}
            else:  # a fresh evaluation, or the periodic row of an earlier table1.csv
                row = dict(row, source=row.get("source") or FRESH)
            out[method].append(row | {"best_step": facts["best_step"], "best_is_first": facts["best_is_first"],
                                      "trained_steps": facts["trained_steps"],
                                      "final_eval_success": facts["final_eval_success"],
                                      **{f"success_at_{k}": v for k, v in facts["report"].items()}})
    return out


def write_table(rows: dict[str, list[dict]], out: Path, protocol: str, report_steps: list[int]) -> None:
    """table1.csv (every seed) and table1.md (mean ± std over seeds), titled with the protocol,
    the steps trained and the best-checkpoint rule; the markers explained under the table."""
    from pripg_learner_node.evaluation.evaluation import BEST_RULE

    report = [f"success_at_{k}" for k in report_steps]
    with open(out / "table1.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=CSV_FIELDS + report, extrasaction="ignore", restval="")
        w.writeheader()
        for method, results in rows.items():
            for r in results:
                w.writerow({"method": method, **{k: v for k, v in r.items() if v is not None}})
    trained = sorted({r["trained_steps"] for results in rows.values() for r in results if r.get("trained_steps")})
    lines = [f"Table I, {protocol} protocol: {', '.join(steps_label(t) for t in trained) or '-'} env steps per "
             f"run (each row's in its second column). Best checkpoint: {BEST_RULE}.", "",
             "| method | trained (env steps) | episodes per seed | success % | crash % | path optimality | runtime (s) "
             "| avg. velocity (m/s) | best checkpoint (env steps, per seed) | "
             + "".join(f"success % at {steps_label(k)} | " for k in report_steps)
             + "success % of the last policy | paper (success / crash / path / runtime / velocity) |",
             "|" + "---|" * (11 + len(report_steps))]
    marks = set()
    for method, results in rows.items():
        planner = method in PLANNER_ROWS
        steps = sorted({r["trained_steps"] for r in results}) if not planner else []
        episodes = sorted({r["episodes"] for r in results if r.get("episodes")})
        periodic = any(r["source"] == PERIODIC for r in results)
        marks |= {"†"} if periodic else set()
        best = "-" if planner else ", ".join(
            steps_label(r["best_step"]) + ("*" if r["best_is_first"] else "") for r in results)
        marks |= {"*"} if "*" in best else set()
        first = any(r.get("best_is_first") for r in results)
        cells = [LABELS[method] + (" *" if first else ""),
                 ", ".join(steps_label(t) for t in steps) or "-",
                 ", ".join(map(str, episodes)) + (" †" if periodic else "") if episodes else "-",
                 *[mean_std([r[m] for r in results], DIGITS[m]) for m in METRICS], best,
                 *["-" if planner else mean_std([r[k] for r in results], DIGITS["report"]) for k in report],
                 "-" if planner else mean_std([r["final_eval_success"] for r in results], DIGITS["final_eval_success"])]
        lines.append("| " + " | ".join(cells) + f" | {PAPER.get(method, '-')} |")
    if "*" in marks:
        lines += ["", "\\* the seed's best checkpoint is its first periodic evaluation (a row marked * has one)."]
    if "†" in marks:
        lines += ["", "† the best checkpoint's policy file was not evaluated on fresh spawns (its run folder is gone, or "
                  "the run kept another rule's best): the row's values are its periodic evaluation at that step, on "
                  "the episodes given."]
    (out / "table1.md").write_text("\n".join(lines) + "\n")


def copy_curves(out: Path, table: dict[str, list[int]]) -> None:
    """out/eval_curves/<run>.csv (each run's eval.csv) and out/train_curves/<run>.csv (the
    env_steps and episode/return columns of its train.csv), small enough to commit where the
    run folders (checkpoints, TensorBoard) are not. Runs whose folder is gone, or not finished,
    keep those already there."""
    for folder in ("eval_curves", "train_curves"):
        (out / folder).mkdir(exist_ok=True)
    for algo, seeds in table.items():
        for seed in seeds:
            run = out / "runs" / f"{algo}-s{seed}"
            if not (run / "summary.json").exists():  # gone, or unfinished: the curve kept stands
                continue
            shutil.copyfile(run / "eval.csv", out / "eval_curves" / f"{algo}-s{seed}.csv")
            if (run / "train.csv").exists():
                with open(run / "train.csv", newline="") as f, \
                        open(out / "train_curves" / f"{algo}-s{seed}.csv", "w", newline="") as g:
                    w = csv.writer(g)
                    w.writerow(["env_steps", "episode/return"])
                    for r in csv.DictReader(f):
                        if r.get("episode/return") not in (None, "", "nan"):
                            w.writerow([r["env_steps"], r["episode/return"]])


def plot_curves(out: Path, table: dict[str, list[int]]) -> None:
    """training_curves.png from eval_curves/ and train_curves/ alone (the figure regenerates
    from the committed files)."""
    from pripg_learner_node.evaluation.plotting import RunCurves, plot_training_curves

    def files(a: str, s: int) -> RunCurves:
        train = out / "train_curves" / f"{a}-s{s}.csv"
        return RunCurves(train=train if train.exists() else None, eval=out / "eval_curves" / f"{a}-s{s}.csv")
    plot_training_curves({LABELS[a]: [files(a, s) for s in seeds] for a, seeds in table.items()},
                         out / "training_curves.png")


# ------------------------------------------------------------------- scheduling (Ray)
def start_ray(args: argparse.Namespace):
    """The ray module, connected to the cluster at --address or to a Ray started embedded on
    this machine with --jobs CPUs. Imported here: its ~1.5 s are not paid by --help."""
    import ray

    try:
        if args.address:
            ray.init(address=args.address, logging_level=logging.WARNING)
        else:
            os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # a local run reports nowhere
            ray.init(num_cpus=args.jobs, include_dashboard=False, logging_level=logging.WARNING,
                     _temp_dir=str(Path(args.ray_temp_dir).resolve()) if args.ray_temp_dir else None)
    except (ConnectionError, OSError, RuntimeError, ValueError) as err:
        where = args.address or "embedded on this machine"
        raise SystemExit(f"reproduce_results: error: cannot start Ray ({where}): {' '.join(str(err).split())}") \
            from None
    if args.device == "cuda" and ray.cluster_resources().get("GPU", 0) < 1:
        ray.shutdown()
        raise SystemExit("reproduce_results: error: --device cuda, but the Ray cluster has no GPU")
    return ray


def _task_error(err: Exception) -> str:
    """One line for a task that failed: its own exception (RayTaskError.cause), or the
    scheduler's (a worker lost more than --max-retries times)."""
    cause = getattr(err, "cause", None) or err
    text = str(cause).strip().splitlines()
    return text[0] if text else type(cause).__name__


def run_protocol(ray, args: argparse.Namespace, proto: dict, out: Path, seeds: list[int],
                 table: dict[str, list[int]], task, reap, configs_key: dict,
                 kept: frozenset[tuple[str, int]] = frozenset()) -> dict:
    """Every training run (args.algos x seeds), then its evaluation, the evaluation of every
    other finished run of `table` (Table I's {row: seeds}; cached: seconds; rows whose run
    folder is gone are not evaluated), and each PLANNER_ROWS row's on every seed of
    table["reap"] (except the (row, seed) of `kept`: rows of an earlier table1.csv without an
    evaluation cached in runs/), as Ray tasks collected as they finish (ray.wait): one line
    per finished task above a total bar.
    Returns {"summaries", "rows"} keyed by (algo, seed), "failures" (one line each), and
    "train_s" / "eval_s": until the last run finished, and from then until the last evaluation."""
    from tqdm import tqdm

    train = ray.remote(train_run).options(
        num_cpus=args.cpus_per_run, num_gpus=1 if args.device == "cuda" else 0,
        max_retries=args.max_retries, retry_exceptions=[ChildProcessError])  # killed or interrupted
    evaluation = ray.remote(evaluate_run).options(num_cpus=1, max_retries=args.max_retries)
    planner_evaluation = ray.remote(evaluate_planner_run).options(num_cpus=1, max_retries=args.max_retries)
    t0 = time.time()
    pending = {train.remote(a, s, proto, out, args.backend, args.device, args.cpus_per_run): ("train", a, s)
               for a in args.algos for s in seeds}  # submitted first: the long tasks start first
    # the other finished runs of the table (a trained run's evaluation follows its training)
    pending |= {evaluation.remote(a, s, proto, out, args.backend, task, configs_key): ("eval", a, s)
                for a, row in table.items() if a not in PLANNER_ROWS for s in row
                if not (a in args.algos and s in seeds) and (out / "runs" / f"{a}-s{s}" / "summary.json").exists()}
    pending |= {planner_evaluation.remote(r, s, proto, out, args.backend, task, reap, configs_key): ("eval", r, s)
                for r in PLANNER_ROWS for s in table["reap"]
                if (r, s) not in kept or (out / "runs" / f"{r}_eval_s{s}.json").exists()}
    result = {"summaries": {}, "rows": {}, "failures": [], "train_s": 0.0}
    bar = tqdm(total=len(pending) + len(args.algos) * len(seeds), desc=f"{args.protocol} protocol",
               unit="task", file=sys.stderr, dynamic_ncols=True)
    say = lambda line: bar.write(line, file=sys.stderr)  # above the bar, beside it on stderr
    try:
        while pending:
            [ref], _ = ray.wait(list(pending), num_returns=1)
            kind, algo, seed = pending.pop(ref)
            bar.update(1)
            try:
                value = ray.get(ref)
            except ray.exceptions.RayError as err:
                result["failures"].append(f"{kind} {algo} seed {seed}: {_task_error(err)}")
                say(f"FAILED {kind} {LABELS[algo]} seed {seed}: {_task_error(err)}")
                bar.update(1 if kind == "train" else 0)  # its evaluation never runs
                continue
            if kind == "train":
                result["summaries"][(algo, seed)] = value
                result["train_s"] = time.time() - t0
                resumed = value.get("resumed_at_steps") or []
                say(f"trained {LABELS[algo]} seed {seed}: {value['env_steps']} steps, best eval "
                    f"{(value.get('best_eval') or {}).get('success_rate')} % success, "
                    f"{value.get('wall_s', float('nan')):.0f} s"
                    + (f" (resumed at step {', '.join(map(str, resumed))})" if resumed else ""))
                pending[evaluation.remote(algo, seed, proto, out, args.backend, task, configs_key)] = \
                    ("eval", algo, seed)
            else:
                result["rows"][(algo, seed)] = value
                say(f"evaluated {LABELS[algo]} seed {seed}: {value['success_rate']:.1f} % success")
    finally:
        bar.close()
    result["eval_s"] = time.time() - t0 - result["train_s"]
    return result


def ray_record(ray, args: argparse.Namespace) -> dict:
    """Where the tasks ran, for protocol.json: Ray's version, the cluster and its resources."""
    resources = ray.cluster_resources()
    return {"ray": ray.__version__, "address": args.address or "embedded",
            "nodes": sorted(n["NodeManagerHostname"] for n in ray.nodes() if n.get("Alive")),
            "node_addresses": sorted(n["NodeManagerAddress"] for n in ray.nodes() if n.get("Alive")),
            "cpus": resources.get("CPU", 0), "gpus": resources.get("GPU", 0),
            "cpus_per_run": args.cpus_per_run, "device": args.device, "max_retries": args.max_retries}


class _HelpFormatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """Each flag's default, and the epilog's lines as written."""


# the cluster line of the README and docs/results.md; benchmarks/bench_ray_cluster.py runs it
# (with the smoke protocol) on a head and worker nodes in network namespaces
CLUSTER_COMMAND = ".venv/bin/python scripts/reproduce_results.py --protocol {protocol} --address {head}:6379 --out {out}"
CLUSTER_HELP = f"""\
On a Ray cluster: every node has this repository at the same path, set up with
`bash scripts/setup.sh`, and --out is a folder every node shares at the same path (NFS or the
like: the runs write their folders there, this process reads them back). Ray {{version}} needs
one token on every node: `.venv/bin/ray get-auth-token --generate` on the head, then copy its
~/.ray/auth_token to the others (or point RAY_AUTH_TOKEN_PATH at a copy). Start the cluster with
`.venv/bin/ray start --head --node-ip-address HEAD` on one node and `.venv/bin/ray start
--address HEAD:6379` on the others, then run the driver on the head node (Ray's
recommendation for long jobs, rather than Ray Client's ray://):
  {CLUSTER_COMMAND.format(protocol="paper", head="HEAD", out="/shared/results/paper")}
(Ray Jobs, `ray job submit`, needs ray[default]'s dashboard, which requirements.txt does not
install.)"""


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0], epilog=CLUSTER_HELP.format(version=RAY_VERSION),
                                formatter_class=_HelpFormatter)
    p.add_argument("--protocol", choices=PROTOCOLS, default="cpu150k", help="config/<protocol>.yaml")
    p.add_argument("--algos", nargs="*", choices=ALGOS, default=ALGOS,
                   help="Table I rows to train and evaluate (none: evaluate REAP alone); accel_sac_sub is "
                   "Accelerated SAC with behaviour substitution during its plateau. The table also covers every "
                   "run finished earlier in --out (delete a run folder to drop it)")
    p.add_argument("--seeds", nargs="+", type=int, default=None,
                   help="seeds to run (None: the protocol's reproduce.seeds)")
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1,
                   help="CPUs of the embedded Ray: tasks in parallel, at --cpus-per-run per training run "
                   "(the default is this machine's core count; with --address the cluster's CPUs count)")
    p.add_argument("--backend", choices=["mujoco", "kinematic"], default="mujoco", help="the simulator of every run")
    p.add_argument("--out", default=None,
                   help="results folder (None: results/<protocol>); on a cluster, one that every node shares")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a field of every run after the protocol's reproduce.set, as train --set "
                   "(e.g. total_steps=20000); a run that resumes keeps its own config.json; repeatable")
    p.add_argument("--address", default=None,
                   help="an existing Ray cluster: HEAD:6379 (this process is its driver; run it on the head node) "
                   "or auto (from a node of the cluster); ray://HOST:10001 is Ray Client, which Ray advises against "
                   "for long jobs; None: Ray embedded on this machine (see below)")
    p.add_argument("--cpus-per-run", type=int, default=1, help="CPUs each training task declares (its torch threads)")
    p.add_argument("--device", choices=["cpu", "cuda", "auto"], default=None,
                   help="the learner's device (None: the protocol's); cuda: each training task also declares a GPU")
    p.add_argument("--max-retries", type=int, default=3,
                   help="times a task whose worker died (a lost machine, a killed process) starts again; "
                   "a training run then resumes from its last checkpoint")
    p.add_argument("--ray-temp-dir", default=None,
                   help="the embedded Ray's session folder (None: Ray's default, /tmp/ray; its socket paths "
                   "must stay under 107 bytes)")
    p.add_argument("--no-planner-benchmark", action="store_true",
                   help="skip benchmarks/bench_planner.py (the planner/ folder)")
    p.add_argument("--table-only", action="store_true",
                   help="no training and no evaluation: write table1.csv/.md and training_curves.png again from "
                   "--out's table1.csv, eval_curves/ and train_curves/ (e.g. after a change of the table or of the "
                   "best-checkpoint rule), and record the invocation")
    args = p.parse_args()
    if args.cpus_per_run < 1 or args.jobs < 1 or args.max_retries < 0:
        p.error("--cpus-per-run and --jobs must be at least 1, --max-retries at least 0")
    proto = load_protocol(args.protocol)
    from pripg_core import config_io

    for text in args.overrides:
        try:
            key, value = config_io.parse_override(text)
        except config_io.ConfigError as err:
            p.error(f"--set {text}: {err}")
        proto["set"][key] = value
    try:
        root, task, reap = protocol_configs(proto)
    except config_io.ConfigError as err:
        p.error(f"--set: {err}")
    proto["total_steps"] = root.total_steps  # a finished run shorter than this is continued
    # evaluations are cached per key; a protocol that changes the task or planner adds them
    from pripg_core.task import TaskConfig
    from pripg_planner_node.config import ReapConfig

    configs_key = {} if (task, reap) == (TaskConfig(), ReapConfig()) else \
        {"task": config_io.to_dict(task), "reap": config_io.to_dict(reap)}
    seeds = args.seeds if args.seeds is not None else proto["seeds"]
    if args.table_only:
        seeds, args.algos = [], []
    out = Path(args.out or ROOT / "results" / args.protocol).resolve()  # absolute: the workers' paths too
    kept = read_table_csv(out / "table1.csv")
    if args.table_only and not kept:
        p.error(f"--table-only: no {relative(out / 'table1.csv')} to write the table from")
    (out / "runs").mkdir(parents=True, exist_ok=True)
    # Table I's {row: seeds}: this invocation's runs, every finished one already in --out, and
    # every row of an earlier table1.csv (a run folder gone: its eval curve stands for it)
    earlier = finished_runs(out)
    table = {a: sorted(set(earlier.get(a, [])) | set(seeds if a in args.algos else [])
                       | {s for (m, s) in kept if m == a}) for a in ALGOS}
    table = {a: row for a, row in table.items() if row}
    reap_seeds = sorted(set(seeds).union(*table.values(), {s for (m, s) in kept if m in PLANNER_ROWS}))
    t0, commit = time.time(), code_commit()  # the code this invocation started with
    if args.table_only:
        done = {"summaries": {}, "rows": {}, "train_s": 0.0, "eval_s": 0.0}
        scheduler = None
        evaluated = kept
        table |= {r: sorted(s for (m, s) in kept if m == r) for r in PLANNER_ROWS}
        table = {a: row for a, row in table.items() if row}
    else:
        table |= {r: reap_seeds for r in PLANNER_ROWS}
        ray = start_ray(args)
        try:
            done = run_protocol(ray, args, proto, out, seeds, table, task, reap, configs_key, frozenset(kept))
            scheduler = ray_record(ray, args)
        except KeyboardInterrupt:
            print("reproduce_results: interrupted; the same command resumes every unfinished run from its "
                  "last checkpoint", file=sys.stderr)
            return 130
        finally:
            ray.shutdown()
        if done["failures"]:
            for line in done["failures"]:
                print(f"reproduce_results: error: {line}", file=sys.stderr)
            return 1
        # a kept row is replaced by this invocation's evaluation of the same run or planner row
        evaluated = kept | done["rows"]
    train_s, eval_s = done["train_s"], done["eval_s"]
    # each run's own training time (cached runs: as trained), and the runs that were resumed
    run_wall = {f"{a}-s{s}": summary.get("wall_s") for (a, s), summary in sorted(done["summaries"].items())}
    run_commit = {f"{a}-s{s}": summary.get("commit") for (a, s), summary in sorted(done["summaries"].items())}
    resumed = {f"{a}-s{s}": summary["resumed_at_steps"] for (a, s), summary in sorted(done["summaries"].items())
               if summary.get("resumed_at_steps")}
    learners = {a: row for a, row in table.items() if a not in PLANNER_ROWS}
    copy_curves(out, learners)
    write_table(table_rows(evaluated, table, out / "eval_curves", proto["report_steps"]), out, args.protocol,
                proto["report_steps"])
    if learners:
        plot_curves(out, learners)
    planner_s = None if args.no_planner_benchmark or args.table_only else \
        planner_benchmark(out / "planner", quick=args.protocol == "smoke")
    settings = {k: v for k, v in config_io.to_dict(root).items() if k not in ("algo", "seed", "run_dir")}
    record = {"started": time.strftime("%Y-%m-%dT%H:%M:%S", time.localtime(t0)), "commit": commit,
              "command": shlex.join(["python", relative(sys.argv[0]), *sys.argv[1:]]), "host": platform.node(),
              "out": relative(out), "seeds": seeds, "algos": args.algos, "table_only": args.table_only,
              "backend": args.backend, "jobs": args.jobs,
              # the protocol as every run of this invocation resolved it
              "resolved": {"file": relative(proto["file"]), "set": proto["set"], "table_episodes": proto["episodes"],
                           "report_steps": proto["report_steps"], "run": settings,
                           "reap": config_io.to_dict(reap), "task": config_io.to_dict(task)},
              # training until the last run finished; evaluations from then on (they overlap it)
              "train_wall_s": round(train_s, 1), "eval_wall_s": round(eval_s, 1),
              "planner_benchmark_wall_s": planner_s, "total_wall_s": round(time.time() - t0, 1),
              "run_wall_s": run_wall,
              "run_commit": run_commit,  # the code each run trained with (None: not recorded then)
              "resumed_at_steps": resumed, "scheduler": scheduler}
    path = out / "protocol.json"
    previous = json.loads(path.read_text()).get("invocations", []) if path.exists() else []
    path.write_text(json.dumps({
        "protocol": args.protocol, "file": relative(proto["file"]),
        "table": table,  # the seeds of each row of table1, all invocations together
        # every invocation, oldest first: one from scratch trains everything; a rerun that
        # skips finished runs and evaluations takes seconds
        "invocations": [*previous, record],
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform(), "python": platform.python_version()},
    }, indent=2) + "\n")
    print((out / "table1.md").read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
