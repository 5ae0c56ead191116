"""The deploy node against a Go2 written only with Unitree's own SDK types (unitree_sdk2py on
CycloneDDS 0.10.2, the robot's DDS), in a private network namespace: what reaches the robot.

The robot (this file with --role robot, run by the SDK's Python 3.10) subscribes to
rt/api/sport/request (unitree_api::msg::dds_::Request_), answers every request that wants an
answer on rt/api/sport/response, publishes rt/sportmodestate (unitree_go::msg::dds_::
SportModeState_, the SDK's type) at 200 Hz and its mocap pose on rt/vrpn_mocap/go2/pose
(geometry_msgs::msg::dds_::PoseStamped_) at 100 Hz. It lies damp (mode 7) until StandUp and
BalanceStand, refuses Move while it does not stand, and walks at the commanded body velocity.
`go2 --stand-up` (Fast DDS, the pip route) drives it to the goal. The result, one JSON object:
the requests in order by api id, their header fields (noreply, lease, priority), Move's JSON
(every parameter the SDK side's json.loads read, with keys x, y, z), the Move rate, the final
StopMove's parameter and answer, the node's exit code, and whether the robot reached the goal.

    python benchmarks/bench_deploy_unitree_sdk.py [--sdk-python PY] [--out results/bench/deploy_unitree_sdk.json]

--sdk-python is a Python 3.10 with unitree_sdk2py and cyclonedds==0.10.2; without it a venv is
made under ~/.cache/pripg/unitree-sdk310 with pyenv's 3.10 (pip, `unitree-sdk2 --no-deps`; its
`__init__` line that imports the missing b2 subpackage is dropped). Where that cannot be done,
or there is no network namespace (root, unshare), it prints one JSON line {"skipped": why}.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
CACHE = Path.home() / ".cache" / "pripg" / "unitree-sdk310"
MOVE, STOP, STAND_UP, BALANCE_STAND = 1008, 1003, 1004, 1002


# ------------------------------------------------------------------- the robot (Python 3.10)
def robot(out: str, duration: float, x0: float, y0: float) -> int:
    from unitree_sdk2py.core.channel import ChannelFactoryInitialize, ChannelPublisher, ChannelSubscriber
    from unitree_sdk2py.idl.default import (
        geometry_msgs_msg_dds__PoseStamped_,
        unitree_api_msg_dds__ResponseHeader_,
        unitree_go_msg_dds__SportModeState_,
    )
    from unitree_sdk2py.idl.geometry_msgs.msg.dds_ import PoseStamped_
    from unitree_sdk2py.idl.unitree_api.msg.dds_ import Request_, Response_
    from unitree_sdk2py.idl.unitree_go.msg.dds_ import SportModeState_

    ChannelFactoryInitialize(0, "lo")
    rows: list[dict] = []
    st = {"mode": 7, "v": [0.0, 0.0, 0.0], "t_move": -1e9, "x": x0, "y": y0, "yaw": math.pi / 2, "stop_at": None}
    resp_pub = ChannelPublisher("rt/api/sport/response", Response_)
    resp_pub.Init()

    def on_request(msg) -> None:
        h = msg.header
        row = {"t": time.time(), "api_id": h.identity.api_id, "id": h.identity.id, "noreply": bool(h.policy.noreply),
               "priority": h.policy.priority, "lease": h.lease.id, "parameter": msg.parameter, "json_ok": True}
        code = 0
        try:
            p = json.loads(msg.parameter)
        except ValueError:
            p, row["json_ok"] = None, False
        if h.identity.api_id == MOVE:
            if not (isinstance(p, dict) and {"x", "y", "z"} <= set(p)):
                row["json_ok"], code = False, 1
            elif st["mode"] not in (1, 3):
                code = 3
            else:
                st["v"], st["t_move"], st["mode"] = [float(p["x"]), float(p["y"]), float(p["z"])], time.monotonic(), 3
        elif h.identity.api_id == STOP:
            st["v"], st["mode"] = [0.0, 0.0, 0.0], 1 if st["mode"] == 3 else st["mode"]
            st["stop_at"] = time.monotonic()
        elif h.identity.api_id == STAND_UP:
            st["mode"] = 6
        elif h.identity.api_id == BALANCE_STAND:
            code = 0 if st["mode"] in (6, 1, 3) else 3
            st["mode"] = 1 if code == 0 else st["mode"]
        row["code"] = code
        rows.append(row)
        if not h.policy.noreply:
            r = Response_(unitree_api_msg_dds__ResponseHeader_(), "", [])  # the SDK's default has 7 arguments
            r.header.identity.id, r.header.identity.api_id, r.header.status.code = h.identity.id, h.identity.api_id, code
            resp_pub.Write(r)

    sub = ChannelSubscriber("rt/api/sport/request", Request_)
    sub.Init(on_request, 100)
    state_pub = ChannelPublisher("rt/sportmodestate", SportModeState_)
    state_pub.Init()
    pose_pub = ChannelPublisher("rt/vrpn_mocap/go2/pose", PoseStamped_)
    pose_pub.Init()
    state, pose = unitree_go_msg_dds__SportModeState_(), geometry_msgs_msg_dds__PoseStamped_()
    pose.header.frame_id = "world"
    start = last = time.monotonic()
    k = 0
    while time.monotonic() - start < duration:
        now = time.monotonic()
        dt, last = now - last, now
        v = st["v"] if now - st["t_move"] < 1.0 else [0.0, 0.0, 0.0]  # the Go2 coasts ~1 s
        c, s = math.cos(st["yaw"]), math.sin(st["yaw"])
        st["x"] += dt * (c * v[0] - s * v[1])
        st["y"] += dt * (s * v[0] + c * v[1])
        st["yaw"] += dt * v[2]
        state.mode = st["mode"]
        state.position = [st["x"], st["y"], 0.3]
        state_pub.Write(state)
        if k % 2 == 0:
            t = time.time_ns()
            pose.header.stamp.sec, pose.header.stamp.nanosec = t // 1_000_000_000, t % 1_000_000_000
            pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = st["x"], st["y"], 0.3
            pose.pose.orientation.z, pose.pose.orientation.w = math.sin(st["yaw"] / 2), math.cos(st["yaw"] / 2)
            pose_pub.Write(pose)
        k += 1
        if st["stop_at"] is not None and now - st["stop_at"] > 1.0:
            break
        time.sleep(max(0.0, start + k * 0.005 - time.monotonic()))
    Path(out).write_text(json.dumps({"requests": rows, "final": {"x": st["x"], "y": st["y"]}}))
    return 0


# -------------------------------------------------------------------------- the benchmark
def sdk_python(given: str | None) -> tuple[str | None, str]:
    """A Python with unitree_sdk2py and cyclonedds 0.10.2, or (None, why not)."""
    check = ("import importlib.metadata as m, unitree_sdk2py.core.channel; "
             "assert m.version('cyclonedds') == '0.10.2'")
    if given:
        ok = subprocess.run([given, "-c", check], capture_output=True, text=True)
        return (given, "") if ok.returncode == 0 else (None, f"{given}: {ok.stderr.strip().splitlines()[-1:]}")
    py = CACHE / "bin" / "python"
    if py.exists() and subprocess.run([str(py), "-c", check], capture_output=True).returncode == 0:
        return str(py), ""
    base = shutil.which("python3.10") or str(Path.home() / ".pyenv/versions/3.10.13/bin/python")
    if not Path(base).exists():
        return None, "no Python 3.10 (the cyclonedds 0.10.2 wheel is for Python <= 3.10)"
    steps = [[base, "-m", "venv", str(CACHE)],
             [str(py), "-m", "pip", "install", "-q", "cyclonedds==0.10.2", "numpy"],
             [str(py), "-m", "pip", "install", "-q", "--no-deps", "unitree-sdk2"]]
    for cmd in steps:
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
        if r.returncode != 0:
            return None, f"{' '.join(cmd[-3:])} failed: {(r.stderr.strip().splitlines() or ['?'])[-1]}"
    init = next(CACHE.glob("lib/python3.10/site-packages/unitree_sdk2py/__init__.py"))
    init.write_text(init.read_text().replace("from . import idl, utils, core, rpc, go2, b2",
                                             "from . import idl, utils, core, rpc, go2"))
    if subprocess.run([str(py), "-c", check], capture_output=True).returncode != 0:
        return None, "unitree_sdk2py does not import in the new venv"
    return str(py), ""


def in_netns(script: str) -> subprocess.CompletedProcess:
    """Run a bash script in a new network namespace with only lo (multicast on, as DDS needs)."""
    setup = "ip link set lo up && ip link set lo multicast on && ip route add 224.0.0.0/4 dev lo && "
    return subprocess.run(["unshare", "--net", "bash", "-c", setup + script], capture_output=True, text=True,
                          timeout=300)


def summarize(robot_rows: list[dict], node_log: str, rc: int, t0: float, goal_y: float, final: dict) -> dict:
    moves = [r for r in robot_rows if r["api_id"] == MOVE]
    walked = [r for r in moves if r["code"] == 0]
    stops = [r for r in robot_rows if r["api_id"] == STOP]
    span = walked[-1]["t"] - walked[0]["t"] if len(walked) > 1 else 0.0
    order = []
    for r in robot_rows:
        if not order or order[-1][0] != r["api_id"]:
            order.append([r["api_id"], 0])
        order[-1][1] += 1
    return {
        "node_exit_code": rc,
        "request_runs": order,  # [api id, consecutive count]: StandUp, BalanceStand, Moves, StopMove
        "moves": len(moves), "moves_refused": len(moves) - len(walked),
        "move_rate_hz": round((len(walked) - 1) / span, 2) if span > 0 else None,
        "move_noreply_all": all(r["noreply"] for r in moves),
        "move_json_ok_all": all(r["json_ok"] for r in moves),
        "answered_requests_noreply_false": all(not r["noreply"] for r in robot_rows if r["api_id"] != MOVE),
        "priority_lease": sorted({(r["priority"], r["lease"]) for r in robot_rows}),
        "last_request": robot_rows[-1]["api_id"] if robot_rows else None,
        "stop_parameters": sorted({r["parameter"] for r in stops}),
        "final_stop_answered": "final StopMove answered by the robot (code 0)" in node_log,
        "stood_up": "standing (mode 1 balanceStand): commands flow" in node_log,
        "goal_reached": final["y"] > goal_y - 0.35 and rc == 0,
        "walked_s": round(span, 2),
        "seconds_from_start_to_final_stop": round(stops[-1]["t"] - t0, 1) if stops else None,
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--role", choices=["bench", "robot"], default="bench")
    p.add_argument("--sdk-python", help="a Python 3.10 with unitree_sdk2py and cyclonedds==0.10.2")
    p.add_argument("--out", help="write the JSON result here too")
    p.add_argument("--robot-out", help=argparse.SUPPRESS)
    p.add_argument("--duration", type=float, default=60.0, help="the robot's longest run (s)")
    a = p.parse_args(argv)
    x0, y0, goal = 0.0, 1.2, (0.0, 2.8)
    if a.role == "robot":
        return robot(a.robot_out, a.duration, x0, y0)
    if os.geteuid() != 0 or shutil.which("unshare") is None or shutil.which("ip") is None:
        print(json.dumps({"skipped": "needs root, unshare and ip for a private network namespace"}))
        return 0
    py, why = sdk_python(a.sdk_python)
    if py is None:
        print(json.dumps({"skipped": f"unitree_sdk2py cannot be used here: {why}"}))
        return 0
    from pripg_deploy_node.demo_policy import write_demo_policy

    with tempfile.TemporaryDirectory() as tmp:
        policy, robot_out, node_log = Path(tmp) / "policy.pt", Path(tmp) / "robot.json", Path(tmp) / "go2.log"
        write_demo_policy(policy)
        ros2 = Path(sys.prefix) / "bin" / "ros2"
        env = "unset ROS_AUTOMATIC_DISCOVERY_RANGE ROS_STATIC_PEERS RMW_IMPLEMENTATION; export ROS_DOMAIN_ID=0; "
        script = (f"{env} {py} {Path(__file__).resolve()} --role robot --robot-out {robot_out} "
                  f"--duration {a.duration} & R=$!; sleep 2; "
                  f"timeout {a.duration} {ros2} run pripg_deploy_node go2 --policy {policy} --stand-up "
                  f"--goal {goal[0]} {goal[1]} --status-period 1.0 > {node_log} 2>&1; echo \"rc=$?\"; wait $R")
        t0 = time.time()
        done = in_netns(script)
        rc_lines = [ln for ln in done.stdout.splitlines() if ln.startswith("rc=")]
        if not robot_out.exists() or not rc_lines:
            print(json.dumps({"error": "the run did not finish", "stderr": done.stderr[-800:],
                              "node": node_log.read_text()[-800:] if node_log.exists() else ""}))
            return 1
        data = json.loads(robot_out.read_text())
        result = {"bench": "deploy_unitree_sdk", "robot": "unitree_sdk2py types on CycloneDDS 0.10.2",
                  "node": "go2 --stand-up (Fast DDS)",
                  **summarize(data["requests"], node_log.read_text(), int(rc_lines[-1][3:]), t0 + 2.0, goal[1],
                              data["final"])}
    text = json.dumps(result)
    print(text)
    if a.out:
        Path(a.out).write_text(json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
