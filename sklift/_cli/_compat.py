"""The paper's protocol helpers (sklift.model_selection), until they are on every branch."""

try:
    from sklift.model_selection import evaluate_scenarios, make_lifter, make_lifting_data
except ImportError:  # pragma: no cover - development only
    from sklift.model_selection._protocol import (  # noqa: F401
        evaluate_scenarios,
        make_lifter,
        make_lifting_data,
    )

__all__ = ["evaluate_scenarios", "make_lifter", "make_lifting_data"]
