#!/usr/bin/env python3
"""scripts/reproduce_results.py on a real Ray cluster whose nodes are network namespaces.

Three throw-away hosts on one switch (tests/netns.py): `head` runs `ray start --head` with no
CPUs (the GCS and the driver), `worker` joins it with `ray start --address HEAD:6379`, and the
smoke protocol (two short runs on the kinematic arena, a checkpoint every 1000 env steps) is run
the way the README's cluster line runs it: the driver on the head node,
reproduce_results.CLUSTER_COMMAND with --address HEAD:6379. Once a run's first checkpoint
exists, every process of the worker host gets SIGKILL at once (a machine losing power); then
`spare` joins the cluster, and Ray must start the lost tasks again there, where each run
resumes from its last checkpoint (train --resume), not from step 0. The three hosts see the
same file system (the shared --out a real cluster needs), and talk only to each other's
addresses on the test subnet (no namespace has a route beyond it).

Prints one JSON object (and writes it to --out): the wall times (cluster start, protocol, from
the kill to the resumed attempts' end), where each run trained and resumed, and the checks.
Needs root (network namespaces); says why in one line otherwise.

    sudo .venv/bin/python benchmarks/bench_ray_cluster.py --out results/bench/ray_cluster.json
"""

from __future__ import annotations

import argparse
import csv
import importlib.util
import json
import os
import secrets
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))  # netns (test tooling)
VENV_BIN = Path(sys.executable).parent
TOTAL, CHECKPOINT_EVERY = 8000, 1000
ALGOS = ["p2p_sac", "ppo"]
# fast node-death detection, so the lost tasks are retried within seconds of the kill
SYSTEM_CONFIG = {"health_check_period_ms": 1000, "health_check_timeout_ms": 1000,
                 "health_check_failure_threshold": 3}


def _reproduce():
    spec = importlib.util.spec_from_file_location("reproduce_results", REPO / "scripts" / "reproduce_results.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _ray_start(host, env: dict, temp: Path, *args: str) -> float:
    """`ray start` on `host` (it returns once the node's processes run); its wall time."""
    t0 = time.monotonic()
    cmd = host.wrap([str(VENV_BIN / "ray"), "start", "--node-ip-address", host.address, "--temp-dir", str(temp),
                     "--object-store-memory", str(100 * 2**20), "--disable-usage-stats", *args])
    done = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300, stdin=subprocess.DEVNULL)
    if done.returncode != 0:
        raise SystemExit(f"bench_ray_cluster: error: ray start on {host.name} failed: "
                         f"{(done.stderr or done.stdout).strip().splitlines()[-1:]}")
    return round(time.monotonic() - t0, 1)


def _wait(predicate, timeout: float, what: str, proc: subprocess.Popen) -> float:
    t0 = time.monotonic()
    while not predicate():
        if proc.poll() is not None:
            raise SystemExit(f"bench_ray_cluster: error: the driver exited ({proc.returncode}) before {what}")
        if time.monotonic() - t0 > timeout:
            raise SystemExit(f"bench_ray_cluster: error: timed out after {timeout:.0f} s waiting for {what}")
        time.sleep(0.1)
    return time.monotonic()


def _attempts(run: Path) -> int:
    log = run / "train.log"
    return log.read_text().count("=== ") if log.exists() else 0


def run(tmp: Path) -> dict:
    import netns

    reproduce = _reproduce()
    token = tmp / "auth_token"  # the cluster's one token, every node and the driver read it
    token.write_text(secrets.token_hex(32))
    env = dict(os.environ, RAY_AUTH_TOKEN_PATH=str(token), RAY_USAGE_STATS_ENABLED="0")
    out = tmp / "out"
    result: dict = {"ray": reproduce.RAY_VERSION, "protocol": "smoke", "algos": ALGOS, "total_steps": TOTAL,
                    "checkpoint_every": CHECKPOINT_EVERY}
    t_all = time.monotonic()
    with netns.Lan.create(["head", "worker", "spare"]) as lan:
        head, worker, spare = lan["head"], lan["worker"], lan["spare"]
        result["hosts"] = {h.name: h.address for h in (head, worker, spare)}
        result["head_start_s"] = _ray_start(head, env, tmp / "rh", "--head", "--port", "6379", "--num-cpus", "0",
                                            "--include-dashboard", "false",
                                            "--system-config", json.dumps(SYSTEM_CONFIG))
        result["worker_start_s"] = _ray_start(worker, env, tmp / "rw", "--address", f"{head.address}:6379",
                                              "--num-cpus", "2")
        command = reproduce.CLUSTER_COMMAND.format(protocol="smoke", head=head.address, out=out)
        extra = ["--algos", *ALGOS, "--backend", "kinematic", "--no-planner-benchmark",
                 "--set", f"total_steps={TOTAL}", "--set", f"checkpoint_every={CHECKPOINT_EVERY}"]
        argv = [str(VENV_BIN / "python"), *command.split()[1:], *extra]
        result["command"] = " ".join([command, *extra])
        t0 = time.monotonic()
        with open(tmp / "driver.log", "w") as log:
            driver = subprocess.Popen(head.wrap(argv), cwd=REPO, env=env, stdout=log, stderr=subprocess.STDOUT,
                                      stdin=subprocess.DEVNULL)
        try:
            runs = [out / "runs" / f"{a}-s0" for a in ALGOS]
            _wait(lambda: any((r / "checkpoints" / "last.pt").exists() for r in runs), 600,
                  "a run's first checkpoint", driver)
            lost = [r.name for r in runs if r.exists() and not (r / "summary.json").exists()]
            resumable = [r.name for r in runs if r.name in lost and (r / "checkpoints" / "last.pt").exists()]
            killed = worker.kill_all()
            t_kill = time.monotonic()
            result["first_checkpoint_s"] = round(t_kill - t0, 1)
            result["killed_worker_processes"] = len(killed)
            result["runs_lost_with_the_worker"] = lost
            result["runs_lost_with_a_checkpoint"] = resumable
            result["spare_start_s"] = _ray_start(spare, env, tmp / "rs", "--address", f"{head.address}:6379",
                                                 "--num-cpus", "2")
            driver.wait(timeout=900)
        finally:
            if driver.poll() is None:
                driver.kill()
                driver.wait()
        result["driver_exit"] = driver.returncode
        result["protocol_wall_s"] = round(time.monotonic() - t0, 1)
        result["kill_to_end_s"] = round(time.monotonic() - t_kill, 1)
        result["driver_log_tail"] = (tmp / "driver.log").read_text().strip().splitlines()[-12:]
        # no `ray stop`: it stops every Ray process of the machine, not only these hosts'
        inside = {pid: _cmdline(pid) for h in (head, spare) for pid in h.pids()}
    # Lan.close() stopped every process of the hosts (the nodes' raylets, GCS, workers)
    result["processes_left"] = sorted(pid for pid, line in inside.items() if line and _cmdline(pid) == line)
    result["total_wall_s"] = round(time.monotonic() - t_all, 1)
    result |= _checks(out, result, lost, resumable)
    return result


def _cmdline(pid: int) -> str | None:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace")
    except OSError:
        return None


def _checks(out: Path, result: dict, lost: list[str], resumable: list[str]) -> dict:
    """Where each run trained and resumed, and whether the protocol came out whole."""
    runs = {}
    for algo in ALGOS:
        run = out / "runs" / f"{algo}-s0"
        summary = json.loads((run / "summary.json").read_text()) if (run / "summary.json").exists() else {}
        with open(run / "train.csv") as f:
            steps = [int(r["env_steps"]) for r in csv.DictReader(f)]
        runs[f"{algo}-s0"] = {"env_steps": summary.get("env_steps"), "node_ip": summary.get("node_ip"),
                              "resumed_at_steps": summary.get("resumed_at_steps"), "attempts": _attempts(run),
                              "restarted_from_step_0": steps.count(steps[0]) > 1 if steps else None}
    with open(out / "table1.csv") as f:
        rows = sorted({r["method"] for r in csv.DictReader(f)})
    protocol = json.loads((out / "protocol.json").read_text())
    scheduler = protocol["invocations"][-1]["scheduler"]
    spare = result["hosts"]["spare"]
    ok = (result["driver_exit"] == 0 and bool(lost)
          and all(r["env_steps"] == TOTAL for r in runs.values())
          and all(runs[name]["node_ip"] == spare and runs[name]["attempts"] == 2 for name in lost)
          and bool(resumable)
          and all(len(runs[name]["resumed_at_steps"] or []) == 1 and 0 < runs[name]["resumed_at_steps"][0] < TOTAL
                  and not runs[name]["restarted_from_step_0"] for name in resumable)
          and rows == sorted([*ALGOS, "reap", "reap_u025"])
          and spare in scheduler.get("node_addresses", []) and result["hosts"]["worker"] not in
          scheduler.get("node_addresses", [])
          and not result["processes_left"])
    return {"runs": runs, "table_rows": rows, "scheduler": scheduler, "ok": ok}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default=None, help="also write the JSON here")
    args = p.parse_args()
    import netns

    why = netns.unavailable()
    if why is not None:
        print(f"bench_ray_cluster: error: {why}", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="rayc", dir="/tmp") as tmp:  # short: Ray's socket paths
        result = run(Path(tmp))
    text = json.dumps(result, indent=2)
    print(text)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(text + "\n")
    return 0 if result["ok"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
