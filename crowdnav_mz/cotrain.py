"""Co-train a robot and a crowd in the one parallel environment: ``python -m crowdnav_mz.cotrain --scenario complex``.

The D3QN robot and the PPO crowd learn in alternating rounds
(:mod:`crowdnav_mz.cotraining`), each against the other as it stands, in the scenario's
:class:`~crowdnav_mz.env.CrowdNavParallelEnv` with the robot visible to the humans:

1. the robot plays ``--robot-episodes`` (60) training episodes among the current crowd and
   learns after each (the recipe of ``python -m crowdnav_mz.train``: the starting checkpoint's
   training configuration, except ``--robot-batches`` (10) gradient steps per episode; one
   replay buffer kept across rounds, the target network copied every ``target_update_episodes``
   robot episodes, the curiosity weight of the episodes the starting robot had played plus
   these);
2. the crowd takes ``--crowd-updates`` (15) PPO updates (the recipe of
   ``python -m crowdnav_mz.train_humans``: its rewards, near-miss terms and collision weight)
   with ``robot_0`` driven by a frozen copy of that robot, plus the robots of ``--robots`` if
   given, one drawn per episode.

Both start from trained models — the robot from ``--robot-init`` (default the shipped
``hyp2nav-e2-complex``, trained among ORCA humans that do not see it), the crowd from
``--crowd-init`` (default the shipped robot-aware ``reactive`` crowd); ``--rounds`` (6) rounds
in all. A starting crowd file
without a critic (the shipped ones keep only the actor) gets ``--critic-warmup`` updates that fit
a fresh critic alone before the first crowd phase. After every round both are validated on the
validation split — the robot among the crowd (success, collision, timeout, time) and the crowd
with the robot (goal rate, overlaps between humans and with the robot, near misses) — and
``validation.csv`` gets a row.

Output directory ``--out``: ``robot.pt`` (a robot checkpoint: ``evaluate --checkpoint``,
``train_humans --robots PATH``), ``crowd.pt`` (a learned-crowd checkpoint with its critic:
``evaluate --humans learned --humans-checkpoint PATH``), the same pair for every round in
``rounds/``, ``resume.pt`` (both learners, optimisers, the replay buffer and the random
generators; format ``"crowdnav-mz/cotrain-resume"``, read as data only), ``train.csv`` and
``validation.csv`` (one row per round), TensorBoard files in ``tb/`` and ``config.json``. All
written atomically at the end of every round. A run killed mid-round resumes (``--resume``)
from the start of that round, and ends with the same weights as one left alone: every episode
and update is seeded by the run's seed and its place in the run (one torch thread).
"""

from __future__ import annotations

from crowdnav_mz.cotraining import PROG, TRAIN_FIELDS, VAL_FIELDS, Options, default_out, train
from crowdnav_mz.runs import train_command

__all__ = ["Options", "TRAIN_FIELDS", "VAL_FIELDS", "main", "train"]


def main(argv: list[str] | None = None) -> int:
    """The command (``argv``: its arguments, default ``sys.argv[1:]``); returns the exit status."""
    return train_command(argv, prog=PROG, description=__doc__.split("\n")[0], options=Options,
                         default_out=default_out, train=train)


if __name__ == "__main__":
    raise SystemExit(main())
