<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>kac_ros_common</name>
  <version>0.1.0</version>
  <description>The ROS 2 runtime helpers the kac nodes share: how a node spins (executor choice,
    clean shutdown) and how it publishes to keep-all reliable topics (waiting for slow readers
    instead of failing).</description>
  <maintainer email="kac@example.com">kac maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
