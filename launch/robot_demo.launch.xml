<?xml version="1.0"?>
<!-- The robot demo: the robot_planner node (Crocoddyl-optimal motions of a URDF arm on
     joint_states, as a driver publishes them) and the SIOC estimator in one namespace.
       ros2 launch sioc_ros robot_demo.launch.xml [config:=FILE] [namespace:=NS]
     Both nodes read the same problem file (default config/ur5.yaml, input.mode
     joint_states); needs the robots extra (Pinocchio, Crocoddyl). -->
<launch>
  <arg name="config" default="$(find-pkg-share sioc_ros)/config/ur5.yaml"
       description="problem file (ROS 2 params YAML, with system.urdf) for both nodes"/>
  <arg name="namespace" default="sioc_robot" description="namespace of both nodes"/>
  <arg name="use_sim_time" default="false" description="both nodes on /clock time"/>
  <group>
    <push-ros-namespace namespace="$(var namespace)"/>
    <node pkg="sioc_ros" exec="estimator" name="sioc_estimator" output="screen">
      <param from="$(var config)"/>
      <param name="use_sim_time" value="$(var use_sim_time)"/>
    </node>
    <node pkg="sioc_ros" exec="robot_planner" name="robot_planner" output="screen">
      <param from="$(var config)"/>
      <param name="use_sim_time" value="$(var use_sim_time)"/>
    </node>
  </group>
</launch>
