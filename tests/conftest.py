"""Fixtures every test directory may use; plain helpers live in ``helpers.py``."""

import can
import can.util
import pytest
from helpers import SCENARIOS


@pytest.fixture
def no_can_config(monkeypatch):
    """No python-can configuration from the environment or files: open_bus's own choice."""
    for var in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setattr(can.util, "CONFIG_FILES", [])
    monkeypatch.setattr(can, "rc", {})
    return monkeypatch


@pytest.fixture
def paper_text() -> str:
    return (SCENARIOS / "paper.toml").read_text()
