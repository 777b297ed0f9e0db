<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ucika_sim</name>
  <version>0.1.0</version>
  <description>Simulation of the UC-Ika 1 fish robot: swimming dynamics, tail driver and episode evaluation nodes.</description>
  <maintainer email="ucika-sim@example.com">UC-Ika sim maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ucika_msgs</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- the bag code (ucika_sim.bag) uses mcap and mcap-ros2-support, which have no rosdep keys: they come from pip (requirements.txt). -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <!-- numba comes from pip (requirements.txt), not rosdep: rosdistro's python3-numba
       has rules for Ubuntu bionic and focal only, none for Jazzy's noble. -->
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <!-- foxglove_bridge: the foxglove-sdk wheel (pip; no rosdep key), installed by scripts/setup.sh -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
