import textwrap
from pathlib import Path

import pytest


@pytest.fixture
def scenario_file(tmp_path: Path):
    """Write a scenario TOML built from the `simple` one with replaced sections."""

    def make(body: str, name: str = "custom") -> Path:
        path = tmp_path / f"{name}.toml"
        path.write_text(textwrap.dedent(body))
        return path

    return make


ONE_HUMAN = """
name = "one_human"
time_step_s = 0.25
time_limit_s = 30.0
[robot]
kinematics = "holonomic"
[[humans]]
count = 1
spawn = "circle"
"""
