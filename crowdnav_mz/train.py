"""Train a robot with D3QN: ``python -m crowdnav_mz.train --scenario complex``.

Defaults reproduce the paper's Hyp²Nav (HyperPlanner head with E = 2, HyperCuriosity) with the
reference values of SPEC section 5: 10,000 episodes, replay 100,000, 50 batches of 100 after every
episode, hard target update every 500 episodes, validation on 100 episodes of the validation
split every 500, Adam lr 1e-3 (curiosity 1e-4). ``--agent sgd3qn`` trains the Euclidean SG-D3QN
(its own dueling head, or the Euclidean mirror of the HyperPlanner head with ``--embedding-dim``);
``--curiosity hyper|icm|re3|none`` picks the exploration.

Two departures from the reference recipe are on by default, both against the robot learning to
hover short of its goal for the curiosity bonus (``docs/design.md``): the batch's mean intrinsic
reward is subtracted before it enters the TD targets (``--no-centre-intrinsic`` turns it off), and
the intrinsic rewards' weight falls linearly from 1 at episode 3,000 to 0 at episode 6,000
(``--intrinsic-fade START END`` moves it; ``--no-intrinsic-fade`` keeps the weight at 1, as the
reference does). Runs of at most 3,000 episodes never fade.

Two more departures are off by default: ``--step-penalty P`` teaches the learner that every step
costs P (the TD targets use ``r − P``; the environment's reward and every evaluation are
unchanged), and ``--epsilon-floor F`` explores ε-greedily with ε = F once the curiosity bonus has
faded (rising with the fade), where the reference acts greedily throughout.

``--scenario a,b,…`` trains one robot on several scenarios: episode i plays scenario i mod k, each
scenario keeps its own replay of ``--buffer-size / k`` transitions (their observations differ in
size with their crowds), the gradient steps after an episode take their batches from each replay
in turn, and each validation runs ``--val-episodes`` on every scenario and ranks checkpoints by
the average return over all of them. The scenarios must share the time step, the robot's speed
and radius, its wall nodes and the reward (the error names what differs). Checkpoints name the
mix (``a+b``) and keep each scenario's description.

Training episodes use the *train* split with seeds derived from ``--seed`` and the episode number;
validation always uses the same 100 validation-split seeds; test seeds are never touched.

Output directory ``--out``:

* ``best.pt`` — checkpoint with the best validation average return; ``last.pt`` — the latest.
  Both are small (:mod:`crowdnav_mz.agents.checkpoint`) and load with
  ``python -m crowdnav_mz.evaluate --checkpoint PATH``. With ``--keep-checkpoints``, also
  ``checkpoints/episode-NNNNN.pt``: the robot checkpoint of every validation, for studies of
  how the robot changes along training (``python -m crowdnav_mz.analyze radius``).
* ``resume.pt`` — everything ``--resume`` needs to continue exactly where the last checkpoint left
  off (replay buffer, optimisers, target network, random generators, counters), format
  ``"crowdnav-mz/resume"``: tensors and plain Python values only (the replay buffer's arrays as
  tensors, the generator's state as a dict of ints), so it loads as data
  (:func:`crowdnav_mz.datafiles.load_data`); files from before, with numpy arrays and no
  format, still resume.
* ``train.csv`` (one row per episode: outcome, return, losses, intrinsic reward, and the seconds
  spent acting — environment and planning — and learning), ``validation.csv`` and TensorBoard event files in ``tb/``
  (``charts/``, ``losses/``, ``val/`` namespaces).

All files are written atomically. The same ``--seed`` (and ``--threads``) gives the same run, and
a run killed and resumed ends with the same weights as one left alone. ``--resume`` first
removes the temporary files a killed write left, drops the CSV rows logged after the checkpoint
and hides the TensorBoard events logged after it (each step is logged once), and refuses an
``--episodes`` below the episodes already trained; at exactly that many it says there is nothing
to do. A full disk, an
``--out`` that is a file or a ``resume.pt`` that is not this trainer's is one line of error.

``--device auto|cpu|cuda[:N]`` (default ``auto``: a CUDA GPU when torch sees one): where the
learner's networks, its training step and its planner compute
(:mod:`crowdnav_mz.agents.device`); files are saved from the CPU and load on any machine, and a
run may be resumed on another device (it goes on from the same state; its numbers then round as
that device's kernels do).

``--threads N`` (default 2): with N ≥ 2 the curiosity module's and the state predictor's parts of
each gradient step run on a second thread beside the Q network's part
(:meth:`~crowdnav_mz.agents.d3qn.D3QNLearner.update`), and each of the two threads uses N // 2
torch threads; with N = 1 everything runs on one. The arithmetic is the same, so ``--threads 1``,
2 and 3 give the same run, and ``--resume`` may switch between them.
"""

from __future__ import annotations

from crowdnav_mz.robot_training import PROG, TRAIN_FIELDS, VAL_FIELDS, Options, default_out, train
from crowdnav_mz.runs import train_command

__all__ = ["Options", "TRAIN_FIELDS", "VAL_FIELDS", "main", "train"]


def main(argv: list[str] | None = None) -> int:
    """The command (``argv``: its arguments, default ``sys.argv[1:]``); returns the exit status."""
    return train_command(argv, prog=PROG, description=__doc__.split("\n")[0], options=Options,
                         default_out=default_out, train=train)


if __name__ == "__main__":
    raise SystemExit(main())
