"""Robot agents.

* :class:`ORCARobot` — the ORCA baseline (no torch).
* The Hyp²Nav learner and its Euclidean baselines, in submodules that import torch:
  :mod:`~crowdnav_mz.agents.hyperbolic` (Poincaré-ball operations),
  :mod:`~crowdnav_mz.agents.networks` (graph encoder, HyperPlanner and Euclidean heads, state
  predictor, HyperCuriosity / ICM / RE3), :mod:`~crowdnav_mz.agents.planning` (one-step
  look-ahead and reward estimator), :mod:`~crowdnav_mz.agents.d3qn` (the D3QN learner and the
  planning robot) and :mod:`~crowdnav_mz.agents.checkpoint`.
"""

from .orca_robot import ORCARobot

__all__ = ["ORCARobot"]
