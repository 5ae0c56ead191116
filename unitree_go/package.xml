<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>unitree_go</name>
  <version>0.1.0</version>
  <description>Unitree Go2 robot-state wire types (SportModeState with its IMUState, TimeSpec and PathPoint), defined from the public unitree_ros2 field lists so that PriPG-RL reads the Go2's /sportmodestate.</description>
  <maintainer email="maintainers@pripg-rl.org">PriPG-RL maintainers</maintainer>
  <license>BSD-3-Clause</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>
  <exec_depend>rosidl_default_runtime</exec_depend>
  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
