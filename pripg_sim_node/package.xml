<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pripg_sim_node</name>
  <version>0.1.0</version>
  <description>MuJoCo Go2 arena simulator of PriPG-RL: batched learner observations on public topics, planner state and arena geometry on privileged topics; Go2 stand-in for deployment tests.</description>
  <maintainer email="maintainers@pripg-rl.org">PriPG-RL maintainers</maintainer>
  <license>BSD-3-Clause</license>

  <!-- Exactly what the package imports (tests/test_import_boundaries.py checks). torch, mujoco,
       onnxruntime, osqp, gymnasium, rosbags, tqdm: from PyPI (requirements.txt,
       docker/requirements-docker.txt); they have no rosdep keys on Ubuntu 24.04. -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>pripg_msgs</exec_depend>
  <exec_depend>unitree_api</exec_depend>
  <exec_depend>unitree_go</exec_depend>
  <exec_depend>mocap4r2_msgs</exec_depend>
  <exec_depend>pripg_core</exec_depend>
  <exec_depend>pripg_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
