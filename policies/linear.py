"""Linear crowd model: every human walks straight at its goal, ignoring everyone.

``act`` returns ``(goal − position)`` scaled to the human's preferred speed, or shorter when the
goal is closer than one step (so a human does not overshoot it): speed
``min(v_pref, |goal − position| / time_step)``. Padding and neighbour slots are ignored.
"""

from __future__ import annotations

import numpy as np

from crowdnav_mz.spaces import GOAL, POS, V_PREF, split_human_obs

from .base import HumanPolicy


class Linear(HumanPolicy):
    """Straight to the goal at the preferred speed."""

    name = "linear"

    def __init__(self, time_step_s: float | None = None) -> None:
        super().__init__()
        if time_step_s is not None and not time_step_s > 0:
            raise ValueError(f"time_step_s must be > 0, got {time_step_s!r}")
        self.time_step_s = time_step_s

    def bind(self, spec) -> None:
        super().bind(spec)
        if self.time_step_s is None:
            self.time_step_s = spec.time_step_s

    def act(self, obs: np.ndarray) -> np.ndarray:
        own, _ = split_human_obs(obs)
        to_goal = own[:, GOAL].astype(np.float64) - own[:, POS]
        dist = np.hypot(to_goal[:, 0], to_goal[:, 1])
        speed = own[:, V_PREF].astype(np.float64)
        if self.time_step_s is not None:
            speed = np.minimum(speed, dist / self.time_step_s)
        with np.errstate(invalid="ignore", divide="ignore"):
            scale = np.where(dist > 0, speed / np.where(dist > 0, dist, 1.0), 0.0)
        return to_goal * scale[:, None]

    def params(self) -> dict:
        return {"time_step_s": self.time_step_s}
