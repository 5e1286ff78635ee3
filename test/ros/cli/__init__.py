"""Tests of sioc_ros.cli: the sioc command line and its figures."""
