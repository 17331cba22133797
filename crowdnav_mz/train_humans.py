"""Train a crowd model with PPO and parameter sharing: ``python -m crowdnav_mz.train_humans --scenario complex``.

The human agents of the scenario's :class:`crowdnav_mz.env.CrowdNavParallelEnv`, seen through
:class:`crowdnav_mz.human_env.HumanCrowdEnv` (each human leaves the episode at its goal), are
driven by one shared :class:`~crowdnav_mz.policies.learned.CrowdPolicyNet`. The copies of the
env are one vector env whose rows are humans (:func:`crowdnav_mz.human_env.make_vec_env`): for a
robot-blind crowd the batched :class:`~crowdnav_mz.human_env.HumanVectorEnv`, all copies in one
compiled step; with ``--robots``, SuperSuit's ``pettingzoo_env_to_vec_env_v1`` and
``concat_vec_envs_v1`` (both give the same rows to the bit, so the same run). Each update is
clipped PPO on one rollout:

* every update starts ``--num-envs`` fresh episodes (copy ``j`` seeded by the run's seed, the
  update number and ``j``) and runs ``--rollout`` steps; copies that finish start their next
  episode, which the rollout's end cuts (bootstrapped with the critic, like the time limit);
* rows of humans that have left their episode are masked out of every loss (``info["active"]``);
  a human's last step is terminal when it reached its goal and bootstrapped from its true last
  observation when the time limit cut it;
* GAE (γ, λ), advantages normalised per update, ``--epochs`` passes of ``--minibatches``
  minibatches, Adam, gradient norm clipped at 0.5;
* the humans' reward is the environment's (progress, goal, collision), with the collision weight
  ``--collision-reward`` (default −1.0 per overlapping step instead of the scenario's −0.25, the
  robot's weight: with −0.25, 37 % of validation humans still overlapped someone after 50
  updates, with −1.0 none did — one run each, seed 0).

The robot: without ``--robots`` it is parked far outside the scene, unseen (a *robot-blind*
crowd, like the shipped ``learned``). ``--robots orca,still,linear`` (any robots the suite can
load: ``orca``, ``still``, ``linear``, a shipped robot such as ``hyp2nav-e2-complex``, a robot
checkpoint ``.pt``, ``package.module:Class``) trains a *robot-aware* crowd: every episode one
robot of the mix, drawn from the episode's seed, drives ``robot_0`` from its own observation,
visible to every human (a neighbour slot flagged ``is_robot``); the humans walk on after the
robot's episode ends. Overlapping the robot costs the collision weight like overlapping a human,
and a near miss costs ``--robot-near-miss`` (default 2.0) per metre that the closest approach
to the robot during a step falls short of ``--near-miss-m`` (default: the scenario's discomfort
distance, 0.2 m); ``--human-near-miss`` (default 0) charges near misses between humans the same
way (:mod:`crowdnav_mz.human_env`, Rewards). Validation then runs with the same mix.

``--scenario a,b,c`` trains one policy on several scenarios: each update collects one rollout
in each (``--num-envs`` copies of each) and takes its PPO steps on all of them together
(neighbour and wall slots padded to the widest scenario). The policy sees a scenario's walls as
neighbour slots (:mod:`crowdnav_mz.policies.learned`); in the humans env, ending a step overlapping
an obstacle costs the collision weight too.

Validation every ``--validate-every`` updates: ``--val-episodes`` episodes of the validation split
of each scenario with the deterministic policy; goal rate, collision rate, wall-hit rate and time
to goal averaged over the scenarios (:func:`crowdnav_mz.human_env.evaluate_crowd`); the score is
goal rate minus collision rate minus wall-hit rate.

Output directory ``--out``: ``best.pt`` (best validation score) and
``last.pt``, small checkpoints that load with ``--humans learned`` semantics
(``Learned(checkpoint=PATH)``, or ``--humans learned`` plus ``--humans-checkpoint`` where a command
has it); ``resume.pt`` (networks, optimiser, counters; format ``"crowdnav-mz/crowd-resume"``,
tensors and plain values, read as data only) for ``--resume``; ``train.csv`` (one row per
update), ``validation.csv`` and TensorBoard files in ``tb/``. All written atomically. Since each
update reseeds its episodes, a run killed and resumed ends with the same weights as one left alone,
and the same ``--seed`` gives the same run (one torch thread). ``--resume`` removes a killed
write's temporary files, drops the CSV rows logged after the checkpoint, hides the TensorBoard
events logged after it (each update is logged once) and refuses an ``--updates`` below the updates
already made.
"""

from __future__ import annotations

from crowdnav_mz.agents.ppo import collect, gae
from crowdnav_mz.crowd_training import PROG, TRAIN_FIELDS, VAL_FIELDS, Options, default_out, train
from crowdnav_mz.runs import train_command

__all__ = ["Options", "TRAIN_FIELDS", "VAL_FIELDS", "collect", "gae", "main", "train"]


def main(argv: list[str] | None = None) -> int:
    """The command (``argv``: its arguments, default ``sys.argv[1:]``); returns the exit status."""
    return train_command(argv, prog=PROG, description=__doc__.split("\n")[0], options=Options,
                         default_out=default_out, train=train)


if __name__ == "__main__":
    raise SystemExit(main())
