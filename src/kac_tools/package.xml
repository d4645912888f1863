<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>kac_tools</name>
  <version>0.1.0</version>
  <description>Bags and runs: the MCAP recorder node, the rosbag2-layout bag reader/writer, the
    analysis (the paper's Table 1, the crawler's speed), the figures, a bag player, and the
    library the orchestrator, experiments and benchmarks in scripts/ use (in-process runner,
    Gymnasium environments, Ray sweeps, shared-memory cleanup).</description>
  <maintainer email="kac@example.com">kac maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>kac_msgs</exec_depend>
  <exec_depend>kac_ros_common</exec_depend>
  <exec_depend>kac_controller</exec_depend>
  <exec_depend>tunnel_sim</exec_depend>
  <exec_depend>crawler_sim</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- not in the ROS package index; pinned in requirements/python.txt (pip) -->
  <exec_depend>python3-mcap-pip</exec_depend>
  <exec_depend>python3-mcap-ros2-support-pip</exec_depend>
  <exec_depend>python3-gymnasium-pip</exec_depend>
  <exec_depend>python3-ray-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
