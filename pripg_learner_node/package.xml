<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pripg_learner_node</name>
  <version>0.1.0</version>
  <description>P2P-SAC learning agent of PriPG-RL and the baselines (SAC, Accelerated SAC, PPO): trains a reactive navigation policy from public observations and planner answers.</description>
  <maintainer email="maintainers@pripg-rl.org">PriPG-RL maintainers</maintainer>
  <license>BSD-3-Clause</license>

  <!-- Exactly what the package imports (tests/test_import_boundaries.py checks). torch, mujoco,
       onnxruntime, osqp, gymnasium, rosbags, tqdm: from PyPI (requirements.txt,
       docker/requirements-docker.txt); they have no rosdep keys on Ubuntu 24.04. -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>pripg_msgs</exec_depend>
  <exec_depend>pripg_core</exec_depend>
  <exec_depend>pripg_ros</exec_depend>
  <exec_depend>pripg_bag</exec_depend>
  <exec_depend>pripg_sim_node</exec_depend>
  <exec_depend>pripg_planner_node</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>ros2launch</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
