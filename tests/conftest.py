from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / "scenarios"


@pytest.fixture
def paper_text() -> str:
    return (SCENARIOS / "paper.toml").read_text()
