"""Two reference robots that ignore the crowd: ``still`` and ``linear``.

They are the simplest members of a robot mix for training crowds that see the robot
(``python -m crowdnav_mz.train_humans --robots orca,still,linear``) and yardsticks in evaluation
(``python -m crowdnav_mz.evaluate --robot linear``):

* :class:`StillRobot` stands where it starts for the whole episode (an obstacle that happens to
  be a robot: it never reaches its goal, so its episodes end by the time limit or by a human
  walking into it);
* :class:`LinearRobot` walks straight to its goal at its preferred speed and stops on it, whoever
  is in the way (the robot counterpart of the ``linear`` crowd model).

Both act with the environment's ``"velocity"`` kinematics: ``act(obs)`` returns a velocity in
the robot's observation frame (x axis towards its goal, :mod:`crowdnav_mz.spaces`), ``(2,)`` for
one observation or ``(B, 2)`` for a batch. They are deterministic and hold no state.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from crowdnav_mz.spaces import R_GOAL_DIST, R_V_PREF, ROBOT_DIM


def _rows(obs: Any) -> tuple[np.ndarray, bool]:
    single = np.ndim(obs) == 1
    rows = np.atleast_2d(np.asarray(obs, dtype=np.float64))
    if rows.ndim != 2 or rows.shape[1] < ROBOT_DIM:
        raise ValueError(f"a robot observation has at least {ROBOT_DIM} columns, got shape"
                         f" {np.shape(obs)}")
    return rows, single


class StillRobot:
    """Stands still: velocity ``(0, 0)`` every step."""

    name = "still"
    kinematics = "velocity"

    def reset(self, seed: int | None = None) -> None:
        """Nothing to reset."""

    def act(self, obs: np.ndarray) -> np.ndarray:
        rows, single = _rows(obs)
        v = np.zeros((rows.shape[0], 2))
        return v[0] if single else v

    def params(self) -> dict[str, Any]:
        return {}


class LinearRobot:
    """Straight to the goal at ``v_pref``; the last step's speed is cut to land on it
    (``time_step_s``: the step it plans for, taken from the environment by :meth:`bind`)."""

    name = "linear"
    kinematics = "velocity"

    def __init__(self, *, time_step_s: float | None = None) -> None:
        if time_step_s is not None and not (isinstance(time_step_s, (int, float))
                                            and np.isfinite(time_step_s) and time_step_s > 0):
            raise ValueError(f"time_step_s must be a positive number, got {time_step_s!r}")
        self.time_step_s = time_step_s

    def bind(self, env: Any) -> None:
        """Take the time step of the environment the robot will act in."""
        self.time_step_s = float(env.dt)

    def reset(self, seed: int | None = None) -> None:
        """Nothing to reset."""

    def act(self, obs: np.ndarray) -> np.ndarray:
        rows, single = _rows(obs)
        speed = rows[:, R_V_PREF].copy()
        if self.time_step_s is not None:
            speed = np.minimum(speed, rows[:, R_GOAL_DIST] / self.time_step_s)
        v = np.zeros((rows.shape[0], 2))
        v[:, 0] = speed
        return v[0] if single else v

    def params(self) -> dict[str, Any]:
        return {"time_step_s": self.time_step_s}
