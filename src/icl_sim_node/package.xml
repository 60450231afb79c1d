<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>icl_sim_node</name>
  <version>0.1.0</version>
  <description>PyBullet kitchen world, tasks, oracle, gymnasium env and the simulation node.</description>
  <maintainer email="maintainers@icl-ros.invalid">icl-ros maintainers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>icl_common</exec_depend>
  <exec_depend>icl_instruction_node</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-pybullet-pip</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- no rosdep key (rosdistro rosdep/python.yaml has none): gymnasium; pip install -r requirements.txt -->
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
