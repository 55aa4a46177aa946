"""Reconstruction evaluation (paper Sec. VIII, eq. 20-21): judges of what photogrammetry
achieves from a set of views, independent of the information map's code."""

from .fast import FastEvaluator, FastEvaluatorConfig
from .metrics import ReconstructionMetrics, metrics_from_errors

__all__ = ["FastEvaluator", "FastEvaluatorConfig", "ReconstructionMetrics", "metrics_from_errors"]
