<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pripg_core</name>
  <version>0.1.0</version>
  <description>What every PriPG-RL package shares, with no rclpy: the arena, world/body frames, the task (reward, termination, action box, goal), the privileged-state record, the topic names and QoS choices as plain data, and the C build helper.</description>
  <maintainer email="maintainers@pripg-rl.org">PriPG-RL maintainers</maintainer>
  <license>BSD-3-Clause</license>

  <!-- Exactly what the package imports (tests/test_import_boundaries.py checks). torch, mujoco,
       onnxruntime, osqp, gymnasium, rosbags, tqdm: from PyPI (requirements.txt,
       docker/requirements-docker.txt); they have no rosdep keys on Ubuntu 24.04. -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
