"""Tests of sioc_ros.pipeline without DDS: params, live, pool, recording, input."""
