"""Shuffled chunk splits and repeated evaluation of lifting models."""

from sklift.model_selection._evaluate import EvaluationResult, evaluate_lifter
from sklift.model_selection._split import ChunkShuffleSplit

__all__ = ["ChunkShuffleSplit", "EvaluationResult", "evaluate_lifter"]
