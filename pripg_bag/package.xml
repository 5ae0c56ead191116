<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pripg_bag</name>
  <version>0.1.0</version>
  <description>rosbag2 MCAP recording, replay and reading for PriPG-RL (rosbags): ros2 run pripg_bag record|replay, and the pip route's ros2 bag info|record|play.</description>
  <maintainer email="maintainers@pripg-rl.org">PriPG-RL maintainers</maintainer>
  <license>BSD-3-Clause</license>

  <!-- Exactly what the package imports (tests/test_import_boundaries.py checks). torch, mujoco,
       onnxruntime, osqp, gymnasium, rosbags, tqdm: from PyPI (requirements.txt,
       docker/requirements-docker.txt); they have no rosdep keys on Ubuntu 24.04. -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>pripg_ros</exec_depend>
  <exec_depend>python3-ruamel.yaml</exec_depend>
  <exec_depend>ros2launch</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
