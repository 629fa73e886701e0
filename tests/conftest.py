from pathlib import Path

import numpy as np
import pytest

# The real recordings: ../shared/data beside the repository (or beside a folder of worktrees).
_ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = next(
    (
        p / "shared" / "data"
        for p in (_ROOT.parent, _ROOT.parent.parent)
        if (p / "shared" / "data").is_dir()
    ),
    _ROOT.parent / "shared" / "data",
)


@pytest.fixture(scope="session")
def shared_data():
    """The real recordings in ../shared/data (skip when the folder is not beside the repo)."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"real data folder {SHARED_DATA} is not present")
    return SHARED_DATA


@pytest.fixture
def rng():
    return np.random.default_rng(0)
