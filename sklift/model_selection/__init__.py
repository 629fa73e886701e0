"""Shuffled chunk, held-out block and forward splits, repeated evaluation of lifting models, and the paper's experiments."""

# The lifting data and the standard lifters live in sklift.lifting; they are importable from
# here too, where the paper's protocol first put them.
from sklift.lifting import PRESETS, make_lifter, make_lifting_data  # noqa: E402
from sklift.model_selection._evaluate import EvaluationResult, evaluate_lifter
from sklift.model_selection._forward import ForwardSplit
from sklift.model_selection._scenario_result import PAPER_TABLE, ScenarioResult
from sklift.model_selection._scenario_settings import ScenarioSettings
from sklift.model_selection._scenarios import evaluate_scenarios
from sklift.model_selection._split import BlockShuffleSplit, ChunkShuffleSplit
from sklift.model_selection._sweep import window_sweep

__all__ = [
    "PAPER_TABLE",
    "PRESETS",
    "BlockShuffleSplit",
    "ChunkShuffleSplit",
    "EvaluationResult",
    "ForwardSplit",
    "ScenarioResult",
    "ScenarioSettings",
    "evaluate_lifter",
    "evaluate_scenarios",
    "make_lifter",
    "make_lifting_data",
    "window_sweep",
]
