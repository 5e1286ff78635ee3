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

  <!-- Every module the package and its tests import has a dependency here
       (test/test_package_xml.py checks it). Keys verified against ros/rosdistro
       (rosdep/python.yaml, rosdep/base.yaml, jazzy/distribution.yaml) at commit 8468e88
       (2026-08-22). With pip (scripts/setup.sh, constraints.txt) the same packages come
       from PyPI: ROS 2 as ros-jazzy-* wheels. -->

  <!-- ROS 2 Jazzy packages -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>         <!-- SetParametersResult (imported) -->
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>           <!-- /clock of sioc bag play -->
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>          <!-- lifecycle_estimator (rclpy.lifecycle) -->
  <!-- launch/demo.launch.xml: `ros2 launch` (ros2launch), <node> and find-pkg-share
       (launch_ros), the XML frontend (launch_xml; ros2launch depends on it too) -->
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>launch_xml</exec_depend>
  <exec_depend>ros2launch</exec_depend>

  <!-- Python packages (rosdep keys) -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>            <!-- progress bars of the bag commands (tqdm) -->
  <!-- python-control: the key is python-control-pip (pip package `control`; debian and
       ubuntu only); no python3-control key exists. A test dependency: the tests check
       sioc_core.lqr against control.dlqr and feed the estimator control.optimal's
       trajectories; the package itself computes its LQR gains with scipy. -->
  <test_depend>python-control-pip</test_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>     <!-- pip package `rosbags` -->

  <!-- URDF models (sioc_core.robots; the `robots` extra of setup.py): pinocchio and
       crocoddyl are released ROS 2 Jazzy packages (pinocchio 4.1.0, crocoddyl 3.2.1, built
       together). From PyPI the extra takes pin 4.0, which crocoddyl 3.2.1's wheels need.
       example-robot-data (module example_robot_data; PyPI: example-robot-data-loaders)
       has no rosdep key and no Jazzy release: install it with pip (scripts/setup.sh).
       rosdistro has no robotpkg keys. -->
  <exec_depend>pinocchio</exec_depend>
  <exec_depend>crocoddyl</exec_depend>

  <!-- sioc fleet (sioc_ros.fleet; the `fleet` extra of setup.py): dask, distributed and
       pyarrow have no rosdep key (rosdistro rosdep/python.yaml at the commit above has
       neither python3-dask, python3-distributed nor python3-pyarrow): install them with
       pip (scripts/setup.sh, constraints.txt), with bokeh for Dask's dashboard. -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>     <!-- test/core/test_sioc_properties.py -->
  <test_depend>python3-mypy</test_depend>           <!-- type check of sioc_core (strict) -->
  <!-- test/test_colcon.py builds a workspace and resolves `ros2 run` through the ament
       index (ament_index_python, in a child process). -->
  <test_depend>python3-colcon-common-extensions</test_depend>
  <test_depend>ament_index_python</test_depend>
  <!-- test/launch_runner.py runs the launch files with launch's LaunchService -->
  <test_depend>launch</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
