"""sioc_ros: the ROS 2 side of sioc, in three layers.

- :mod:`sioc_ros.pipeline` — ROS-free message handling: conversion, pairing and the live
  estimator loop, rosbag2 files (through ``rosbags``), the node-only problem-file keys.
- :mod:`sioc_ros.nodes` — everything that imports rclpy: the estimator and demo nodes,
  bag record/play, the demo's monitor.
- :mod:`sioc_ros.cli` — entry points for people: the ``sioc`` command, the main-job
  launcher, plots and the network-rule environment.
"""
