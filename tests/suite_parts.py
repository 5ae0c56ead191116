"""Which package's part of the suite each tests/ file is: `colcon test` of a package runs its
part (<pkg>/test/test_suite.py calls run_part), and tests/test_colcon_workspace.py checks that
every tests/test_*.py file is in exactly one part. A new test file goes into the part of the
package whose code it tests (repository-wide checks: pripg_core's)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

TESTS = Path(__file__).resolve().parent

PARTS: dict[str, list[str]] = {
    "pripg_core": ["test_arena.py", "test_arena_file.py", "test_atomic_file.py", "test_config_io.py", "test_colcon_workspace.py",
                   "test_docker_files.py", "test_import_boundaries.py", "test_lint.py", "test_netns.py"],
    "pripg_ros": ["test_entry.py", "test_executors.py", "test_messages_graph.py", "test_parameters.py"],
    "pripg_bag": ["test_bag_io.py", "test_bag_record.py", "test_bag_replay.py"],
    "pripg_cli": ["test_launch.py", "test_ros2_cli.py", "test_ros2_run.py"],
    "pripg_sim_node": ["test_env_state.py", "test_go2_mujoco.py", "test_go2_standin.py", "test_go2_tick.py",
                       "test_gym_api.py", "test_kinematic_env.py", "test_sim_node.py", "test_sim_state_service.py",
                       "test_viz_graph.py"],
    "pripg_planner_node": ["test_lag_compensation.py", "test_mpc_problem.py", "test_osqp_reference.py",
                           "test_planner_agent.py", "test_reap.py",
                           "test_reap_kernel.py", "test_reap_node.py", "test_reap_node_states.py"],
    "pripg_learner_node": ["test_baselines_as_paper.py", "test_best_checkpoint.py", "test_checkpoint.py",
                           "test_cpu_pinning.py", "test_evaluate.py", "test_export_onnx.py", "test_fused_adam.py",
                           "test_multihost_train.py", "test_one_learner_graph.py", "test_own_room.py", "test_p2p_sac.py",
                           "test_params_graph.py", "test_replay.py", "test_reproduce_ray.py",
                           "test_reproduce_table.py", "test_ros_planner.py", "test_runner.py", "test_sac.py",
                           "test_sac_kernel.py", "test_schedule.py", "test_train_config.py", "test_train_graph.py"],
    "pripg_deploy_node": ["test_calibration.py", "test_deploy_arena.py", "test_deploy_config.py",
                          "test_deploy_graph.py", "test_deploy_robot_graph.py",
                          "test_deploy_safety_graph.py", "test_deploy_sim_loop.py", "test_deploy_units.py",
                          "test_multihost_deploy.py", "test_record_flags.py"],
}


def run_part(package: str, extra: list[str] | None = None) -> int:
    """pytest on the package's part of the suite, in this interpreter; its exit code."""
    files = [str(TESTS / name) for name in PARTS[package]]
    return subprocess.run([sys.executable, "-m", "pytest", "-q", *files, *(extra or [])],
                          cwd=TESTS.parent).returncode
