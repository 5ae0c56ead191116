#!/usr/bin/env python3
"""Regenerate the paper's Table I and training-curve figure, on this machine or a Ray cluster.

Trains every (algorithm, seed) of the protocol with `ros2 run pripg_learner_node train
--in-process` (the same learner as the graph, without ROS, so several runs share the cores),
then evaluates each run's best policy and REAP alone on the same spawns of the MuJoCo Go2 arena,
and writes into --out:

    table1.csv, table1.md        mean +- std over seeds: success %, crash %, path optimality,
                                 runtime (s), average velocity (m/s) of each run's best policy
                                 on fresh spawns, and the success % of the run's last
                                 periodic evaluation (the policy at the end of training);
                                 every finished run under runs/ is a seed of its row, those of
                                 earlier invocations too (a protocol run in parts, seeds or
                                 rows added later)
    training_curves.png          episodic reward and success rate vs env steps (mean +- std)
    eval_curves/<algo>-s<seed>.csv
                                 each run's periodic evaluations (its eval.csv), the curves
                                 and the last-policy column outside the run folders
    runs/<algo>-s<seed>/         the run folders (a rerun skips finished runs, and evaluations
                                 whose policy did not change: table1_eval.json)
    planner/gap_curves.png       the planner's anytime curve (gap to OSQP vs budget and t_cpu)
    planner/result.json          and the rest of benchmarks/bench_planner.py (feasibility,
                                 throughput against OSQP, single-integrator closed loop; REAP
                                 on the MuJoCo Go2 is the REAP row of the table); skipped on a
                                 rerun once written
    protocol.json                what was run, on which machine, and how long each invocation
                                 took (earlier invocations are kept: a rerun takes seconds)

The protocols are config/<protocol>.yaml, the files `train --config` reads: every run trains
with that file plus the overrides of its `reproduce.set` section, which also gives the seeds and
the evaluation episodes of each Table I policy (`reproduce.table_episodes`).

    .venv/bin/python scripts/reproduce_results.py --protocol cpu      # this 2-core CPU
    .venv/bin/python scripts/reproduce_results.py --protocol paper    # 1M steps, 5 seeds
    .venv/bin/python scripts/reproduce_results.py --protocol smoke    # minutes: checks the pipeline

Every training run and every evaluation is a Ray task, collected as it finishes. By default Ray
runs embedded in this process on this machine (nothing to set up); --address runs the same
protocol on an existing cluster. A training task runs train as a child process that dies with
its worker; Ray starts a task whose worker died again (--max-retries), and the new attempt
resumes the run from its last checkpoint (train --resume), so a lost machine costs at most one
checkpoint interval (`checkpoint_every`) of that run.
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
PROTOCOLS = ("smoke", "cpu", "paper")  # config/<name>.yaml, each with a `reproduce` section
ALGOS = ["p2p_sac", "accel_sac", "accel_sac_sub", "sac", "ppo"]  # the rows of Table I, in order
# a row that trains another algorithm with overrides of its own: Accelerated SAC as this
# project ran it before it followed the paper's text (the planner's action executed during
# the plateau, one of P2P-SAC's mechanisms), kept as a labelled row beside the paper's baseline
VARIANTS = {"accel_sac_sub": ("accel_sac", {"accel.substitute_during_plateau": True})}
METRICS = ["success_rate", "crash_rate", "path_optimality", "runtime_s", "average_velocity"]
LABELS = {"p2p_sac": "P2P-SAC", "accel_sac": "Accelerated SAC", "accel_sac_sub": "Accelerated SAC + substitution",
          "sac": "SAC", "ppo": "PPO", "reap": "REAP"}
# the paper's Table I (best checkpoints, 5 seeds): success % / crash % / path / runtime s / velocity m/s
PAPER = {"p2p_sac": "100 / 0 / 1.060 / 9.7 / 0.352", "accel_sac": "35 / 65 / 1.100 / 9.0 / 0.477",
         "reap": "100 / 0 / 1.10 / 12.26 / 0.353", "sac": "0 / - / - / - / -", "ppo": "0 / - / - / - / -"}


def load_protocol(name: str) -> dict:
    """The `reproduce` section of config/<name>.yaml: seeds, table_episodes and the `set`
    overrides (dotted keys, as train's --set) of every Table I run."""
    from pripg_core import config_io

    path = CONFIG / f"{name}.yaml"
    section = config_io.load_yaml(path).get("reproduce")
    if not isinstance(section, dict) or not {"seeds", "table_episodes"} <= set(section):
        raise SystemExit(f"reproduce_results: error: {path} has no reproduce section with seeds and table_episodes")
    return {"file": str(path), "seeds": list(section["seeds"]), "episodes": int(section["table_episodes"]),
            "set": dict(section.get("set") or {})}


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
    continues exactly (train --resume); one without starts afresh; a finished one is skipped.
    Raises ChildProcessError, which Ray retries, when train was killed or interrupted, and
    RuntimeError, which it does not, when train failed."""
    run = out / "runs" / f"{algo}-s{seed}"
    done = run / "summary.json"
    if done.exists():
        return json.loads(done.read_text())
    run.mkdir(parents=True, exist_ok=True)
    if (run / "checkpoints" / "last.pt").exists():
        argv = ["--resume", str(run)]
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
    summary |= {"wall_s": round(time.time() - t0, 1), "host": platform.node(), "commit": commit,
                "resumed_at_steps": resumed}
    done.write_text(json.dumps(summary, indent=2))
    return summary


def protocol_configs(proto: dict) -> tuple:
    """(TaskConfig, ReapConfig) of the protocol's runs: its file's task and reap sections with
    the reproduce.set overrides, the arena and planner Table I evaluates on."""
    from pripg_core import config_io
    from pripg_learner_node.train_node import REPRODUCE_SECTION, default_configs

    data = config_io.load_yaml(proto["file"])
    data.pop(REPRODUCE_SECTION, None)
    configs = default_configs().merge(data)
    for key, value in proto["set"].items():
        configs = configs.override(key, value)
    return configs.sections["task"], configs.sections["reap"]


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


DIGITS = {"success_rate": 1, "crash_rate": 1, "path_optimality": 3, "runtime_s": 2, "average_velocity": 3,
          "final_eval_success": 1}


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


def final_eval_success(run: Path) -> float:
    """Deterministic success % of the run's last periodic evaluation (the policy at the end of
    training, where Table I's columns use the best checkpoint)."""
    with open(run / "eval.csv") as f:
        rows = list(csv.DictReader(f))
    return float(rows[-1]["success_rate"]) if rows else float("nan")


def evaluate_run(algo: str, seed: int, proto: dict, out: Path, backend: str, task, configs_key: dict) -> dict:
    """Table I's row of one trained run (a task): its best policy (else its last) on the
    protocol's table_episodes fresh spawns, cached in the run's table1_eval.json."""
    run = out / "runs" / f"{algo}-s{seed}"
    policy = run / "checkpoints" / "policy_best.pt"
    if not policy.exists():
        policy = policy.with_name("policy_last.pt")
    key = {"policy": str(policy), "mtime": policy.stat().st_mtime, "episodes": proto["episodes"],
           "seed": 50_000 + seed, "backend": backend, **configs_key}
    result = cached(run / "table1_eval.json", key,
                    lambda: evaluate_policy(policy, proto["episodes"], 50_000 + seed, backend, task))
    return result | {"seed": seed, "final_eval_success": final_eval_success(run)}


def evaluate_reap_run(seed: int, proto: dict, out: Path, backend: str, task, reap, configs_key: dict) -> dict:
    """Table I's REAP row for one seed (a task): the planner alone on that seed's spawns,
    cached in runs/reap_eval_s<seed>.json."""
    key = {"episodes": proto["episodes"], "seed": 50_000 + seed, "backend": backend, **configs_key}
    result = cached(out / "runs" / f"reap_eval_s{seed}.json", key,
                    lambda: evaluate_reap(proto["episodes"], 50_000 + seed, backend, task, reap))
    return result | {"seed": seed}


def mean_std(values: list[float], digits: int) -> str:
    vals = [v for v in values if v == v]  # NaN where no episode succeeded
    if not vals:
        return "-"
    m = statistics.fmean(vals)
    if len(vals) == 1:  # one seed: no spread to show
        return f"{m:.{digits}f}"
    return f"{m:.{digits}f} ± {statistics.stdev(vals):.{digits}f}"


def write_table(rows: dict[str, list[dict]], out: Path) -> None:
    with open(out / "table1.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["method", "seed", *METRICS, "final_eval_success"])
        for method, results in rows.items():
            for r in results:
                w.writerow([method, r["seed"], *[r[m] for m in METRICS], r.get("final_eval_success", "")])
    lines = ["| method | success % | crash % | path optimality | runtime (s) | avg. velocity (m/s) "
             "| success % of the last policy | paper (success / crash / path / runtime / velocity) |",
             "|---|---|---|---|---|---|---|---|"]
    for method, results in rows.items():
        cells = [mean_std([r[m] for r in results], DIGITS[m]) for m in METRICS]
        cells.append(mean_std([r["final_eval_success"] for r in results if "final_eval_success" in r],
                              DIGITS["final_eval_success"]))
        lines.append(f"| {LABELS[method]} | " + " | ".join(cells) + f" | {PAPER.get(method, '-')} |")
    (out / "table1.md").write_text("\n".join(lines) + "\n")


def copy_eval_curves(out: Path, table: dict[str, list[int]]) -> None:
    """out/eval_curves/<run>.csv: each run's eval.csv, small enough to commit where the run
    folders (checkpoints, TensorBoard) are not."""
    folder = out / "eval_curves"
    folder.mkdir(exist_ok=True)
    for algo, seeds in table.items():
        for seed in seeds:
            shutil.copyfile(out / "runs" / f"{algo}-s{seed}" / "eval.csv", folder / f"{algo}-s{seed}.csv")


def plot_curves(out: Path, table: dict[str, list[int]]) -> None:
    from pripg_learner_node.evaluation.plotting import plot_training_curves

    plot_training_curves({LABELS[a]: [out / "runs" / f"{a}-s{s}" for s in seeds] for a, seeds in table.items()},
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
                 table: dict[str, list[int]], task, reap, configs_key: dict) -> dict:
    """Every training run (args.algos x seeds), then its evaluation, the evaluation of every
    other finished run of `table` (Table I's {row: seeds}; cached: seconds), and REAP's on
    every seed of table["reap"], as Ray tasks collected as they finish (ray.wait): one line
    per finished task above a total bar.
    Returns {"summaries", "rows"} keyed by (algo, seed), "failures" (one line each), and
    "train_s" / "eval_s": until the last run finished, and from then until the last evaluation."""
    from tqdm import tqdm

    train = ray.remote(train_run).options(
        num_cpus=args.cpus_per_run, num_gpus=1 if args.device == "cuda" else 0,
        max_retries=args.max_retries, retry_exceptions=[ChildProcessError])  # killed or interrupted
    evaluation = ray.remote(evaluate_run).options(num_cpus=1, max_retries=args.max_retries)
    reap_evaluation = ray.remote(evaluate_reap_run).options(num_cpus=1, max_retries=args.max_retries)
    t0 = time.time()
    pending = {train.remote(a, s, proto, out, args.backend, args.device, args.cpus_per_run): ("train", a, s)
               for a in args.algos for s in seeds}  # submitted first: the long tasks start first
    # the other finished runs of the table (a trained run's evaluation follows its training)
    pending |= {evaluation.remote(a, s, proto, out, args.backend, task, configs_key): ("eval", a, s)
                for a, row in table.items() if a != "reap" for s in row if not (a in args.algos and s in seeds)}
    pending |= {reap_evaluation.remote(s, proto, out, args.backend, task, reap, configs_key): ("eval", "reap", s)
                for s in table["reap"]}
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
            "cpus": resources.get("CPU", 0), "gpus": resources.get("GPU", 0),
            "cpus_per_run": args.cpus_per_run, "device": args.device, "max_retries": args.max_retries}


class _HelpFormatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """Each flag's default, and the epilog's lines as written."""


CLUSTER_HELP = """\
On a Ray cluster: every node has this repository at the same path, set up with
`bash scripts/setup.sh`, and --out is a folder every node (and this one) shares at the same
path (NFS or the like: the runs write their folders there, this process reads them back).
Start the cluster with `.venv/bin/ray start --head` on one node and `.venv/bin/ray start
--address HEAD:6379` on the others, then run the same protocol from any machine with
  .venv/bin/python scripts/reproduce_results.py --protocol paper \\
      --address ray://HEAD:10001 --out /shared/results/paper
(or --address auto from a node of the cluster)."""


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0], epilog=CLUSTER_HELP,
                                formatter_class=_HelpFormatter)
    p.add_argument("--protocol", choices=PROTOCOLS, default="cpu", help="config/<protocol>.yaml")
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
                   help="an existing Ray cluster: ray://HOST:PORT (Ray Client, from any machine) or auto "
                   "(from one of its nodes); None: Ray embedded on this machine (see below)")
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
        task, reap = protocol_configs(proto)
    except config_io.ConfigError as err:
        p.error(f"--set: {err}")
    # evaluations are cached per key; a protocol that changes the task or planner adds them
    from pripg_core.task import TaskConfig
    from pripg_planner_node.config import ReapConfig

    configs_key = {} if (task, reap) == (TaskConfig(), ReapConfig()) else \
        {"task": config_io.to_dict(task), "reap": config_io.to_dict(reap)}
    seeds = args.seeds if args.seeds is not None else proto["seeds"]
    out = Path(args.out or f"results/{args.protocol}").resolve()  # absolute: the workers' paths too
    (out / "runs").mkdir(parents=True, exist_ok=True)
    # Table I's {row: seeds}: this invocation's runs and every finished one already in --out
    earlier = finished_runs(out)
    table = {a: sorted(set(earlier.get(a, [])) | set(seeds if a in args.algos else [])) for a in ALGOS}
    table = {a: row for a, row in table.items() if row}
    table["reap"] = sorted(set(seeds).union(*table.values()))
    t0, commit = time.time(), code_commit()  # the code this invocation started with
    ray = start_ray(args)
    try:
        done = run_protocol(ray, args, proto, out, seeds, table, task, reap, configs_key)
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
    train_s, eval_s = done["train_s"], done["eval_s"]
    # each run's own training time (cached runs: as trained), and the runs that were resumed
    run_wall = {f"{a}-s{s}": summary.get("wall_s") for (a, s), summary in sorted(done["summaries"].items())}
    run_commit = {f"{a}-s{s}": summary.get("commit") for (a, s), summary in sorted(done["summaries"].items())}
    resumed = {f"{a}-s{s}": summary["resumed_at_steps"] for (a, s), summary in sorted(done["summaries"].items())
               if summary.get("resumed_at_steps")}
    write_table({a: [done["rows"][(a, s)] for s in row] for a, row in table.items()}, out)
    learners = {a: row for a, row in table.items() if a != "reap"}
    if learners:
        plot_curves(out, learners)
        copy_eval_curves(out, learners)
    planner_s = None if args.no_planner_benchmark else \
        planner_benchmark(out / "planner", quick=args.protocol == "smoke")
    record = {"started": time.strftime("%Y-%m-%dT%H:%M:%S", time.localtime(t0)), "commit": commit,
              # training until the last run finished; evaluations from then on (they overlap it)
              "train_wall_s": round(train_s, 1), "eval_wall_s": round(eval_s, 1),
              "planner_benchmark_wall_s": planner_s, "total_wall_s": round(time.time() - t0, 1),
              "run_wall_s": run_wall,
              "run_commit": run_commit,  # the code each run trained with (None: not recorded then)
              "resumed_at_steps": resumed, "scheduler": scheduler}
    path = out / "protocol.json"
    previous = json.loads(path.read_text()).get("invocations", []) if path.exists() else []
    path.write_text(json.dumps({
        "protocol": args.protocol, **proto, "seeds": seeds, "algos": args.algos, "backend": args.backend,
        "jobs": args.jobs, "table": table,  # the seeds of each row of table1, all invocations together
        # every invocation, oldest first: one from scratch trains everything; a rerun that
        # skips finished runs and evaluations takes seconds
        "invocations": [*previous, record],
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform(), "python": platform.python_version()},
    }, indent=2))
    print((out / "table1.md").read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
