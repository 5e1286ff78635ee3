"""Tests of sioc_core.noisy: the estimator, its SRIF kernel, the batch-ML oracle."""
