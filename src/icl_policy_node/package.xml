<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>icl_policy_node</name>
  <version>0.1.0</version>
  <description>Multimodal DQN, incremental curriculum trainer, policy node and ROS-aware trainer.</description>
  <maintainer email="maintainers@icl-ros.invalid">icl-ros maintainers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>icl_common</exec_depend>
  <exec_depend>icl_instruction_node</exec_depend>
  <exec_depend>icl_sim_node</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <!-- no rosdep key (rosdistro rosdep/python.yaml has none): torch (python3-pytorch-pip is only a migration alias of an end-of-life rule), tensorboard (torch.utils.tensorboard), gymnasium; pip install -r requirements.txt -->
  <!-- optional, imported only by the feature that needs it: stable-baselines3 (python3-stable-baselines3-pip; the
       peer baseline of icl experiments), ray (no rosdep key; the suite runner's ray executor) -->
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
