"""Tests of sioc_core.robots: the URDF model and its structural slopes."""
