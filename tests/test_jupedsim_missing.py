"""Without the optional JuPedSim the suite works, and building a JuPedSim crowd says how to install
it (run whether or not JuPedSim is installed: its absence is simulated)."""

from __future__ import annotations

import sys

import pytest

import crowdnav_mz
from crowdnav_mz import policies

LEAN = 'pip install "shapely~=2.0" "deprecated~=1.2.18" && pip install --no-deps jupedsim==1.4.2'


@pytest.mark.parametrize("name", ["JuPedSimSpeedModel", "JuPedSimSpeedModelWeidmann",
                                  "JuPedSimSocialForce", "JuPedSimAnticipationModel"])
def test_building_a_jupedsim_crowd_without_jupedsim_names_the_lean_install(monkeypatch, name):
    monkeypatch.setitem(sys.modules, "jupedsim", None)           # `import jupedsim` fails
    from crowdnav_mz.policies import jupedsim_crowd               # the module itself imports

    assert jupedsim_crowd.LEAN_INSTALL == LEAN
    with pytest.raises(ImportError, match="needs JuPedSim") as exc:
        policies.make(f"crowdnav_mz.policies.jupedsim_crowd:{name}")
    assert LEAN in str(exc.value) and "\n" not in str(exc.value)
    assert isinstance(exc.value, ValueError)                      # one line from the commands
    with pytest.raises(jupedsim_crowd.JuPedSimNotInstalled):
        getattr(jupedsim_crowd, name)()
    # the rest of the suite is unaffected
    env = crowdnav_mz.make_robot_env("simple", humans="orca")
    env.reset(seed=0)
    env.step(0)
