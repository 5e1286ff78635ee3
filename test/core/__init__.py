"""Tests of sioc_core (numpy/scipy only, no ROS): one file per module or subpackage."""
