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


# Two circle crossers, a 10 s limit: short training runs.
FEW_HUMANS = """
name = "two_circle"
time_step_s = 0.25
time_limit_s = 10.0
[[humans]]
count = 2
spawn = "circle"
"""


# A wall segment and a 1 m x 2 m box between the crowd and its goals (obstacle tests).
WALLED = """
name = "walled"
time_step_s = 0.25
time_limit_s = 30.0
[robot]
start = [-3.5, -3.5]
goal = [-3.5, 3.5]
[[humans]]
count = 2
spawn = "circle"
[[obstacles]]
vertices = [[-2.0, 0.0], [2.0, 0.0]]
[[obstacles]]
vertices = [[2.5, -1.0], [3.5, -1.0], [3.5, 1.0], [2.5, 1.0]]
"""
