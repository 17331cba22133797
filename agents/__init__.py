"""Robot agents: the ORCA robot baseline (no torch); the Hyp2Nav learner and its Euclidean
baselines arrive with the learner (they import torch lazily, inside their modules)."""

from .orca_robot import ORCARobot

__all__ = ["ORCARobot"]
