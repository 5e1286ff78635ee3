<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>sioc_ros</name>
  <version>0.1.0</version>
  <description>
    Online inverse optimal control: Sequential Inverse Optimal Control (Cao, Luo, Quan,
    CoDIT 2023) as a live ROS 2 estimator node, a demo LQR publisher, rosbag2 tools and a
    ROS-free core library (sioc_core).
  </description>
  <maintainer email="sioc@example.com">sioc developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- progress bars of the bag commands; key in ros/rosdistro rosdep/python.yaml -->
  <exec_depend>python3-tqdm</exec_depend>
  <!-- python-control and rosbags: no rosdep key verified here; installed with pip
       (see README). -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
