<?xml version="1.0"?>
<!-- The live demo as a launch file: the demo LQR publisher and the SIOC estimator in one
     namespace, connected with no remapping (relative topics state, control).
       ros2 launch sioc_ros demo.launch.xml [config:=FILE] [namespace:=NS] [input_mode:=array]
     Both nodes read the same problem file (see config/demo.yaml); its input.mode holds
     unless input_mode is given (default "": as the config says). -->
<launch>
  <arg name="config" default="$(find-pkg-share sioc_ros)/config/demo.yaml"
       description="problem file (ROS 2 params YAML) for both nodes"/>
  <arg name="namespace" default="sioc_demo" description="namespace of both nodes"/>
  <arg name="input_mode" default=""
       description="stamped | array | joint_states overrides the config's input.mode; empty: the config's"/>
  <arg name="rate" default="50.0" description="demo pairs per second"/>
  <arg name="use_sim_time" default="false" description="both nodes on /clock time"/>
  <group>
    <push-ros-namespace namespace="$(var namespace)"/>
    <!-- the config's input.mode -->
    <group unless="$(eval '\'$(var input_mode)\' != \'\'')">
      <node pkg="sioc_ros" exec="estimator" name="sioc_estimator" output="screen">
        <param from="$(var config)"/>
        <param name="use_sim_time" value="$(var use_sim_time)"/>
      </node>
      <node pkg="sioc_ros" exec="demo_lqr" name="demo_lqr" output="screen">
        <param from="$(var config)"/>
        <param name="demo.rate" value="$(var rate)"/>
        <param name="use_sim_time" value="$(var use_sim_time)"/>
      </node>
    </group>
    <!-- input_mode given: both nodes use it -->
    <group if="$(eval '\'$(var input_mode)\' != \'\'')">
      <node pkg="sioc_ros" exec="estimator" name="sioc_estimator" output="screen">
        <param from="$(var config)"/>
        <param name="input.mode" value="$(var input_mode)"/>
        <param name="use_sim_time" value="$(var use_sim_time)"/>
      </node>
      <node pkg="sioc_ros" exec="demo_lqr" name="demo_lqr" output="screen">
        <param from="$(var config)"/>
        <param name="input.mode" value="$(var input_mode)"/>
        <param name="demo.rate" value="$(var rate)"/>
        <param name="use_sim_time" value="$(var use_sim_time)"/>
      </node>
    </group>
  </group>
</launch>
