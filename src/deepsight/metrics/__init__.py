"""Closed-loop (Bench2Drive) and open-loop driving metrics."""

from deepsight.metrics.bench2drive import (
    ABILITIES,
    Bench2DriveMetrics,
    ResultsError,
    compute_metrics,
    load_results,
)

__all__ = ["ABILITIES", "Bench2DriveMetrics", "ResultsError", "compute_metrics", "load_results"]
