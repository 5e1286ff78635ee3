"""Tests of sioc_ros: the nodes, the pipeline, the CLI, the fleet and the bag tools."""
