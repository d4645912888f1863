<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>kac_ros_common</name>
  <version>0.1.0</version>
  <description>What the kac nodes share: one parameter schema (declared with full descriptors,
    unknown names refused), the plants' topic table, the lockstep plant node every plant runs
    (stepping, fail-safe, republish, reset service, /clock), how a node starts and spins
    (executor choice, clean shutdown) and how it publishes to keep-all reliable topics
    (waiting for slow readers instead of failing).</description>
  <maintainer email="kac@example.com">kac maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>kac_msgs</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
