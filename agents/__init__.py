"""Robot agents.

* :class:`ORCARobot` — the ORCA baseline (no torch).
* The Hyp²Nav learner and its Euclidean baselines, in submodules that import torch:
  :mod:`~crowdnav_mz.agents.hyperbolic` (Poincaré-ball operations),
  :mod:`~crowdnav_mz.agents.networks` (graph encoder, HyperPlanner and Euclidean heads, state
  predictor, HyperCuriosity / ICM / RE3), :mod:`~crowdnav_mz.agents.planning` (one-step
  look-ahead and reward estimator), :mod:`~crowdnav_mz.agents.d3qn` (the D3QN learner and the
  planning robot).
* :mod:`~crowdnav_mz.agents.ppo` — the crowd's learner (PPO with one policy for every human).
* :mod:`~crowdnav_mz.agents.checkpoint` — robot checkpoints and
  :func:`~crowdnav_mz.agents.checkpoint.load_robot`, the one loader of a trained robot (a
  checkpoint file or a shipped robot, :mod:`~crowdnav_mz.agents.shipped`); every file is read as
  data only (:mod:`crowdnav_mz.datafiles`), importing torch when it reads or writes one.
"""

from .orca_robot import ORCARobot

__all__ = ["ORCARobot"]
