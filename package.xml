<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>exo_adrc</name>
  <!-- the same version as pyproject.toml's (a test holds them equal) -->
  <version>0.1.0</version>
  <description>Observer-based (ADRC) control of a 2-DOF rehabilitation exoskeleton on ROS 2 Jazzy: the simulated plant, the reference, the controller and the metrics nodes, and the exo command line</description>
  <maintainer email="maintainers@users.noreply.exoadrc.example">exo-adrc maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- The ROS packages the nodes import or load. The Python packages (numpy, scipy,
       rosbags, optuna, dask, ...) come from pip (requirements.txt, constraints.txt):
       several have no rosdep key. -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rmw_fastrtps_cpp</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>std_srvs</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
