"""Tests of the bag support: sioc_ros.pipeline.bag offline, sioc bag record/play."""
