<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pripg_cli</name>
  <version>0.1.0</version>
  <description>The pip route's ros2 command, where ros2cli is not installable: run, pkg, topic, node, param and bag verbs over rclpy's graph and parameter APIs and pripg_bag. A real ROS 2 install uses ros2cli instead.</description>
  <maintainer email="maintainers@pripg-rl.org">PriPG-RL maintainers</maintainer>
  <license>BSD-3-Clause</license>

  <!-- Exactly what the package imports (tests/test_import_boundaries.py checks). -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>pripg_bag</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>pripg_learner_node</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
