<?xml version="1.0"?>
<!-- The SIOC estimator alone, against a robot's (or a bag's) topics.
       ros2 launch sioc_ros estimator.launch.xml config:=FILE [namespace:=NS]
           [use_sim_time:=true] [state:=/robot/state] [control:=/robot/control]
           [joint_states:=/joint_states] [lifecycle:=true]
     The topics are remapped from the estimator's relative names (state, control,
     joint_states: which are used depends on the config's input.mode). lifecycle:=true
     starts the managed variant (lifecycle_estimator: configure, then activate). -->
<launch>
  <arg name="config" description="problem file (ROS 2 params YAML) of the estimator"/>
  <arg name="namespace" default="" description="namespace of the node"/>
  <arg name="use_sim_time" default="false" description="the node on /clock time (bag play --clock)"/>
  <arg name="state" default="state" description="topic of the states (stamped, array modes)"/>
  <arg name="control" default="control" description="topic of the controls (stamped, array modes)"/>
  <arg name="joint_states" default="joint_states" description="topic of input.mode joint_states"/>
  <arg name="lifecycle" default="false" description="true: the managed (lifecycle) node"/>
  <group>
    <push-ros-namespace namespace="$(var namespace)"/>
    <node pkg="sioc_ros" exec="estimator" name="sioc_estimator" output="screen"
          unless="$(var lifecycle)">
      <param from="$(var config)"/>
      <param name="use_sim_time" value="$(var use_sim_time)"/>
      <remap from="state" to="$(var state)"/>
      <remap from="control" to="$(var control)"/>
      <remap from="joint_states" to="$(var joint_states)"/>
    </node>
    <node pkg="sioc_ros" exec="lifecycle_estimator" name="sioc_estimator" output="screen"
          if="$(var lifecycle)">
      <param from="$(var config)"/>
      <param name="use_sim_time" value="$(var use_sim_time)"/>
      <remap from="state" to="$(var state)"/>
      <remap from="control" to="$(var control)"/>
      <remap from="joint_states" to="$(var joint_states)"/>
    </node>
  </group>
</launch>
