#!/usr/bin/env python3
"""Record the fixture bags of the bag-replay tests (tests/test_bag_*.py) into tests/data/.

    cd /work/main && .venv/bin/python tests/data/make_bags.py [--only rollout|deploy] [--out DIR]

Each bag is recorded from a live node graph (isolated ROS domain, as in the tests) by the
project's own recorder (`ros2 run pripg_bag record`), stopped with SIGINT:

rollout_bag/  a short training rollout: the kinematic sim (4 envs, seed 3) driven by a
    client that, for every step k, calls the REAP planner's plan service (pripg/plan) for
    step k, publishes the Plan response it got on pripg/recorded/plan (type
    pripg_msgs/srv/Plan_Response), and sends the plan's actions (zero where invalid, plus
    a little seeded noise) as the ActionBatch of step k. Topics: pripg/privileged/state,
    pripg/privileged/arena (latched), pripg/observation, pripg/action, pripg/recorded/plan.
    custom_data: sim_args, reap_args (JSON argv lists).
deploy_bag/  a deployment: the Go2 stand-in (kinematic backend, OptiTrack-like PoseStamped
    at 50 Hz on /vrpn_mocap/go2/pose) driven by the deploy node `go2` with the hand-built
    goal-seeking test policy (pripg_deploy_node.demo_policy, deterministic) until it
    reaches the goal. The deploy node runs with command smoothing off and --trace, so each
    command is a function of one pose and names the stamp of that pose. Topics:
    /vrpn_mocap/go2/pose, /api/sport/request, /pripg/deploy/trace.
    custom_data: deploy_args, standin_args (JSON argv lists).

An existing bag directory is replaced. Each bag stays far below 200 KB (printed at the end).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))  # tests/: bag_harness

from graph_harness import ProcessManager, RosClient, isolate_ros_environment, reserve_domain_id  # noqa: E402

PLAN_TOPIC = "pripg/recorded/plan"
ROLLOUT_TOPICS = ["pripg/privileged/state", "pripg/privileged/arena", "pripg/observation", "pripg/action", PLAN_TOPIC]
SIM_ARGS = ["--backend", "kinematic", "--num-envs", "4", "--seed", "3"]
REAP_ARGS = ["--state-timeout", "5.0", "--stats-period", "0"]
ROLLOUT_STEPS = 40
ROLLOUT_SEED = 3

POSE_TOPIC = "/vrpn_mocap/go2/pose"
DEPLOY_TOPICS = [POSE_TOPIC, "/api/sport/request", "/pripg/deploy/trace"]
DEPLOY_ARGS = ["--trigger", "pose", "--rate", "100", "--smoothing-tau", "0", "--pose-timeout", "1.0", "--trace"]
STANDIN_ARGS = ["--backend", "kinematic", "--standing", "--x", "0.0", "--y", "1.6", "--pose-rate", "50"]


def _stop_recorder(proc, bag: Path) -> None:
    rc = proc.stop()
    if rc != 0 or not (bag / "metadata.yaml").exists():
        raise RuntimeError(f"recorder exited {rc} without a complete bag: {proc.output()[-2000:]}")


def record_rollout(out: Path, processes: ProcessManager, ros: RosClient) -> None:
    import numpy as np
    from bag_harness import wait_for_recorder
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from pripg_core import topics
    from pripg_msgs.msg import ActionBatch, ObservationBatch
    from pripg_msgs.srv import Plan
    from pripg_ros import codecs, qos

    bag = out / "rollout_bag"
    shutil.rmtree(bag, ignore_errors=True)
    recorder = processes.ros2_run("pripg_bag", "record", str(bag), "--topics", *ROLLOUT_TOPICS,
                                  "--meta", "sim_args=" + json.dumps(SIM_ARGS),
                                  "--meta", "reap_args=" + json.dumps(REAP_ARGS))
    processes.ros2_run("pripg_planner_node", "reap", *REAP_ARGS)
    processes.ros2_run("pripg_sim_node", "sim", *SIM_ARGS)
    action_pub = ros.node.create_publisher(ActionBatch, topics.ACTION, qos.BATCH_QOS)
    plan_pub = ros.node.create_publisher(Plan.Response, PLAN_TOPIC,
                                         QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    observations = ros.collect(ObservationBatch, topics.OBSERVATION, qos.BATCH_QOS)
    wait_for_recorder(ros, ROLLOUT_TOPICS, timeout=30.0)
    ros.spin_until(lambda: action_pub.get_subscription_count() >= 2, 30.0, "the sim's action subscription")
    ros.spin_for(0.5)

    def send(step: int, action, reset: bool = False) -> None:
        msg = ActionBatch()
        codecs.stamp(ros.node, msg.header)
        msg.step, msg.num_envs, msg.action_dim = step, 4, 2
        msg.action = codecs.f32(action)
        msg.reset, msg.seed = reset, ROLLOUT_SEED
        n = len(observations)
        action_pub.publish(msg)
        ros.spin_until(lambda: len(observations) > n and observations[-1].step == (0 if reset else step + 1),
                       15.0, f"the observation after step {step}")

    rng = np.random.default_rng(ROLLOUT_SEED)
    send(0, np.zeros((4, 2)), reset=True)
    for k in range(ROLLOUT_STEPS):
        request = Plan.Request(step=k, num_envs=4, budget_s=0.0)
        response = ros.call(Plan, topics.PLAN, request)
        plan_pub.publish(response)
        u = np.frombuffer(response.u_dagger, np.float32).reshape(4, 2).astype(np.float64)
        valid = np.asarray(response.valid, bool)
        action = np.where(valid[:, None], u, 0.0) + rng.normal(0.0, 0.05, (4, 2))
        send(k, np.clip(action, -0.7, 0.7))
    ros.spin_for(0.5)
    _stop_recorder(recorder, bag)


def record_deploy(out: Path, processes: ProcessManager, ros: RosClient) -> None:
    from bag_harness import wait_for_recorder

    from pripg_deploy_node.demo_policy import write_demo_policy

    bag = out / "deploy_bag"
    shutil.rmtree(bag, ignore_errors=True)
    policy = Path(tempfile.mkdtemp(prefix="pripg-bags-")) / "policy.pt"
    write_demo_policy(policy)
    recorder = processes.ros2_run("pripg_bag", "record", str(bag), "--topics", *DEPLOY_TOPICS,
                                  "--meta", "deploy_args=" + json.dumps(DEPLOY_ARGS),
                                  "--meta", "standin_args=" + json.dumps(STANDIN_ARGS),
                                  "--meta", "policy=pripg_deploy_node.demo_policy.write_demo_policy()")
    standin = processes.ros2_run("pripg_sim_node", "go2_standin", *STANDIN_ARGS)
    wait_for_recorder(ros, [POSE_TOPIC], timeout=30.0)
    go2 = processes.ros2_run("pripg_deploy_node", "go2", "--policy", str(policy), *DEPLOY_ARGS)
    deadline = time.monotonic() + 60.0
    while go2.alive():
        if time.monotonic() > deadline:
            raise RuntimeError(f"the deploy node did not reach the goal: {go2.output()[-2000:]}")
        ros.spin_for(0.1)
    if go2.popen.returncode != 0:
        raise RuntimeError(f"the deploy node exited {go2.popen.returncode}: {go2.output()[-2000:]}")
    ros.spin_for(0.3)
    _stop_recorder(recorder, bag)
    standin.stop()


def bag_size(bag: Path) -> int:
    return sum(f.stat().st_size for f in bag.iterdir())


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", choices=["rollout", "deploy"])
    parser.add_argument("--out", type=Path, default=HERE)
    args = parser.parse_args(argv)
    isolate_ros_environment(reserve_domain_id())
    from pripg_bag.bag_io import BagReader

    jobs = {"rollout": record_rollout, "deploy": record_deploy}
    for name, job in jobs.items():
        if args.only not in (None, name):
            continue
        logs = Path(tempfile.mkdtemp(prefix=f"pripg-bags-{name}-"))
        processes = ProcessManager(logs)
        ros = RosClient(f"make_bags_{name}")
        try:
            job(args.out, processes, ros)
        finally:
            ros.close()
            processes.stop_all()
        bag = args.out / f"{name}_bag"
        with BagReader(bag) as reader:
            counts = {t: i.count for t, i in reader.topics.items()}
        print(json.dumps({"bag": str(bag), "bytes": bag_size(bag), "counts": counts}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
