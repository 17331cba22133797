"""Robot agents.

* :class:`ORCARobot` — the ORCA baseline (no torch).
* The Hyp²Nav learner and its Euclidean baselines, in submodules that import torch:
  :mod:`~crowdnav_mz.agents.hyperbolic` (Poincaré-ball operations),
  :mod:`~crowdnav_mz.agents.networks` (graph encoder, HyperPlanner and Euclidean heads, state
  predictor, HyperCuriosity / ICM / RE3), :mod:`~crowdnav_mz.agents.planning` (one-step
  look-ahead and reward estimator), :mod:`~crowdnav_mz.agents.d3qn` (the D3QN learner and the
  planning robot).
* :mod:`~crowdnav_mz.agents.checkpoint` — the one reader of every file the suite saves with
  torch (robot and crowd checkpoints, resume files; data only), importing torch when it reads or
  writes one.
"""

from .orca_robot import ORCARobot

__all__ = ["ORCARobot"]
