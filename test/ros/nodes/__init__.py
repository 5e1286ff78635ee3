"""Tests of sioc_ros.nodes over real DDS (child processes, the network rule)."""
