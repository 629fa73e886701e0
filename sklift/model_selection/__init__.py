"""Shuffled chunk splits, repeated evaluation of lifting models, and the paper's experiments."""

from sklift.model_selection._evaluate import EvaluationResult, evaluate_lifter
from sklift.model_selection._protocol import (
    PAPER_TABLE,
    PRESETS,
    ScenarioResult,
    evaluate_scenarios,
    make_lifter,
    make_lifting_data,
    window_sweep,
)
from sklift.model_selection._split import ChunkShuffleSplit

__all__ = [
    "PAPER_TABLE",
    "PRESETS",
    "ChunkShuffleSplit",
    "EvaluationResult",
    "ScenarioResult",
    "evaluate_lifter",
    "evaluate_scenarios",
    "make_lifter",
    "make_lifting_data",
    "window_sweep",
]
