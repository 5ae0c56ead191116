<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>mocap4r2_msgs</name>
  <version>0.0.3</version>
  <description>The mocap4r2 motion-capture messages (Marker, Markers, RigidBody, RigidBodies), field for field those of MOCAP4ROS2-Project/mocap4r2_msgs, so that the deploy node reads the mocap4r2 OptiTrack driver's rigid_bodies topic. Where the real package is installed, use it instead.</description>
  <maintainer email="maintainers@pripg-rl.org">PriPG-RL maintainers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>
  <depend>std_msgs</depend>
  <depend>geometry_msgs</depend>
  <exec_depend>rosidl_default_runtime</exec_depend>
  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
