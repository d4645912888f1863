<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>gym_sim</name>
  <version>0.1.0</version>
  <description>Any registered Gymnasium environment (Box or Discrete spaces) as a lockstep
    ROS 2 simulator node that owns /clock. Gymnasium itself comes from requirements/python.txt.</description>
  <maintainer email="kac@example.com">kac maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>kac_msgs</exec_depend>
  <exec_depend>kac_ros_common</exec_depend>
  <exec_depend>python3-numpy</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
