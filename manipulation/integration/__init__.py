"""Integration: the full-stack builders (thesis figs. 6-1, 6-2, 6-3), tasks and benchmarks — the one place that wires station, perception and planning together."""

from manipulation.integration.ground_truth import (
    BuildGroundTruthPlanningDiagram,
    GroundTruthPlanningDiagram,
    GroundTruthPoseBundle,
)

__all__ = ["BuildGroundTruthPlanningDiagram", "GroundTruthPlanningDiagram",
           "GroundTruthPoseBundle"]
