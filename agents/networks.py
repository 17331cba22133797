"""The networks of Hyp²Nav and of its Euclidean baselines (SPEC section 4), all from the same parts.

Inputs are batches of robot observations ``(B, 9 + 5n)`` in the environment's layout
(:mod:`crowdnav_mz.env`): the rotated joint state, robot row first, then ``n`` human rows
``(px, py, vx, vy, r_h + r_robot)``. ``n`` may be any number, 0 included: the graph has one node
per agent. A model built with ``wall_nodes = w > 0`` (:class:`ModelConfig`; the scenario's
``robot.wall_nodes``) reads ``(B, 9 + 5n + 7w)``: the same, then ``w`` wall nodes, nodes of their
own type in every graph encoder of the model (:class:`GraphEncoder`).

Parts
-----
* :class:`GraphEncoder` — robot MLP 9→64→32 and human MLP 5→64→32 (ReLU after each layer), two
  attention layers that score node pairs with an MLP 64→64→1 on concatenated features, then
  LeakyReLU(0.04) and a row softmax, with no feature projection; humans do not attend to the
  robot; output ``X + H1 + H2``. The robot's row is the 32-d state embedding. 13,634 parameters.
* :class:`HyperPlannerHead` — exp map at the origin, hyperbolic linear 32→32, hyperbolic ReLU,
  hyperbolic linear 32→E; the E-d point of the ball is read out through the log map into a value
  stream E→32→1 and an advantage stream E→32→81; ``Q = V + A − mean_a A`` per sample.
  3,826 + 97·E parameters.
* :class:`EuclideanHead` — the same head with ordinary linear layers (the paper's Euclidean
  counterpart at embedding size E); same parameter count.
* :class:`DuelingHead` — SG-D3QN's own dueling head (32→128→128; streams 128→128→1 and
  128→128→81): 64,338 parameters.
* :class:`StatePredictor` — its own graph encoder and an MLP 32→64→5 on each human node, predicting
  the human's next observable state (in the current observation frame) as a correction to a
  constant-velocity step. 16,071 parameters.
* :class:`HyperCuriosity`, :class:`ICM`, :class:`RE3` — the curiosity modules (see each).

Every hyperbolic part takes the curvature ``c`` of the model it belongs to (one float, stored in
the model config, the same for every layer and map).
"""

from __future__ import annotations

import functools
import math
from dataclasses import asdict, dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from crowdnav_mz.agents import hyperbolic as hyp
from crowdnav_mz.agents._attention_kernels import pair_attention, pair_scores
from crowdnav_mz.spaces import (DEFAULT_TIME_STEP_S, H_POS, H_VEL, H_VX, HUMAN_DIM, N_ACTIONS,
                                ROBOT_DIM, W_MASK, WALL_DIM, WALL_FEATURES, robot_obs_n_humans)

NODE_DIM = 32
ATTENTION_SLOPE = 0.04
FUSED_ATTENTION = True
"""Use the fused numba kernels for attention (set False for the plain-torch path, which
materialises the pair tensor: the reference implementation the benchmarks compare against)."""


def split_obs(obs: Tensor) -> tuple[Tensor, Tensor]:
    """``(B, 9 + 5n)`` → robot ``(B, ROBOT_DIM)`` and humans ``(B, n, HUMAN_DIM)`` (an
    observation without wall nodes; :func:`split_walls` for one with them)."""
    n = robot_obs_n_humans(obs.shape[-1])
    return obs[:, :ROBOT_DIM], obs[:, ROBOT_DIM:].reshape(obs.shape[0], n, HUMAN_DIM)


def split_walls(obs: Tensor, n_walls: int) -> tuple[Tensor, Tensor, Tensor]:
    """``(B, 9 + 5n + 7w)`` → robot ``(B, ROBOT_DIM)``, humans ``(B, n, HUMAN_DIM)`` and wall
    nodes ``(B, w, WALL_DIM)`` (``w = n_walls``)."""
    n = robot_obs_n_humans(obs.shape[-1], n_walls)
    end = ROBOT_DIM + HUMAN_DIM * n
    return (obs[:, :ROBOT_DIM], obs[:, ROBOT_DIM:end].reshape(obs.shape[0], n, HUMAN_DIM),
            obs[:, end:].reshape(obs.shape[0], n_walls, WALL_DIM))


def mlp(dims: list[int], last_relu: bool = False) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(dims, dims[1:])):
        layers.append(nn.Linear(a, b))
        if last_relu or i < len(dims) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


# ----------------------------------------------------------------------------------- encoder
def _humans_to_robot(m: int, n: int) -> Tensor:
    """``(m, n)`` mask of the forbidden pairs: humans (rows ≥ 1) attending to the robot (node 0)."""
    rows = torch.arange(m)[:, None]
    cols = torch.arange(n)[None, :]
    return (rows > 0) & (cols == 0)


def _forbidden_pairs(n_agents: int, n_walls: int) -> Tensor:
    """``(N, N)`` mask of the forbidden pairs of a graph of ``n_agents`` agent nodes (the robot,
    then the humans) and ``n_walls`` wall nodes after them: humans attending to the robot, and
    wall nodes attending to anything but themselves (a wall's feature is its own)."""
    n = n_agents + n_walls
    forbidden = _humans_to_robot(n, n)
    if n_walls:
        rows = torch.arange(n)[:, None]
        cols = torch.arange(n)[None, :]
        forbidden = forbidden | ((rows >= n_agents) & (rows != cols))
    return forbidden


class PairAttention(nn.Module):
    """One attention layer: ``e_ij = LeakyReLU(w2·ReLU(W1 [x_i, x_j] + b1) + b2)``, row softmax
    over the allowed pairs, ``H' = A H``. ``W1 [x_i, x_j]`` is computed as ``W1a x_i + W1b x_j``,
    the rest by the fused kernel of :mod:`crowdnav_mz.agents._attention_kernels` (the
    ``(B, N, N, 64)`` hidden layer is never stored). Under ``torch.compile`` the plain-torch
    formulation is traced instead, and inductor fuses it the same way."""

    def __init__(self, dim: int = NODE_DIM) -> None:
        super().__init__()
        self.dim = dim
        self.score_hidden = nn.Linear(2 * dim, 2 * dim)
        self.score_out = nn.Linear(2 * dim, 1)

    def forward(self, x: Tensor, allowed: np.ndarray, rows: int | None = None,
                key_mask: Tensor | None = None, n_walls: int = 0) -> tuple[Tensor, Tensor]:
        """``H' = A x`` for the first ``rows`` nodes (default: all) and their weights ``A``.
        ``key_mask`` ``(B, N)`` (bool), when given, removes the nodes it is false for from every
        row's softmax (padding wall nodes); ``n_walls``: how many of the last nodes are walls
        (the forbidden pairs of the plain-torch path, :func:`_forbidden_pairs`)."""
        w = self.score_hidden.weight
        q = x if rows is None else x[:, :rows]
        left = F.linear(q, w[:, : self.dim], self.score_hidden.bias)     # (B, M, 2D)
        right = F.linear(x, w[:, self.dim:])                             # (B, N, 2D)
        if FUSED_ATTENTION and not torch.compiler.is_compiling():
            a = pair_attention(left, right, self.score_out.weight[0], self.score_out.bias,
                               ATTENTION_SLOPE, allowed[: q.shape[1]], key_mask)
        else:
            e = F.leaky_relu(pair_scores(left, right, self.score_out.weight[0], self.score_out.bias),
                             ATTENTION_SLOPE)
            if n_walls:
                forbidden = _forbidden_pairs(x.shape[1] - n_walls, n_walls)[: q.shape[1]]
            else:
                forbidden = _humans_to_robot(q.shape[1], x.shape[1])
            forbidden = forbidden.to(e.device)
            if key_mask is not None:
                forbidden = forbidden | ~key_mask[:, None, :]
            a = torch.softmax(e.masked_fill(forbidden, float("-inf")), -1)
        return torch.matmul(a, x), a


class GraphEncoder(nn.Module):
    """Crowd graph → node features ``(B, 1 + n + w, 32)``; row 0 is the robot's state embedding.

    With ``wall_nodes = w > 0`` the observation's wall nodes (:mod:`crowdnav_mz.spaces`) are
    nodes of their own type: a wall MLP 6→64→32 (ReLU after each layer) embeds their columns
    but the mask (2,528 parameters more), the robot and the humans attend to them in both
    layers, and they keep their own feature (a wall attends to itself only); padding nodes are
    left out of every softmax. Nodes: robot, humans, walls, in the observation's order."""

    def __init__(self, wall_nodes: int = 0) -> None:
        super().__init__()
        self.wall_nodes = int(wall_nodes)
        self.robot_mlp = mlp([ROBOT_DIM, 64, NODE_DIM], last_relu=True)
        self.human_mlp = mlp([HUMAN_DIM, 64, NODE_DIM], last_relu=True)
        if self.wall_nodes:
            self.wall_mlp = mlp([WALL_FEATURES, 64, NODE_DIM], last_relu=True)
        self.attention = nn.ModuleList([PairAttention(), PairAttention()])
        self.last_attention: Tensor | None = None
        """The robot's row of the first attention layer in the last forward pass ``(B, N)``."""
        self.last_attention_layer2: Tensor | None = None
        """The same of the second layer."""

    @staticmethod
    @functools.lru_cache(maxsize=64)
    def allowed_pairs(n_nodes: int, n_walls: int = 0) -> np.ndarray:
        """Which node ``j`` node ``i`` may attend to: all, except humans to the robot (node 0)
        and the last ``n_walls`` (wall) nodes to anything but themselves."""
        return ~_forbidden_pairs(n_nodes - n_walls, n_walls).numpy()

    def forward(self, obs: Tensor, robot_only: bool = False) -> Tensor:
        """Node features ``X + H1 + H2`` ``(B, 1 + n + w, 32)``; with ``robot_only`` just the
        robot's row ``(B, 1, 32)`` (the second layer is then evaluated for that row alone)."""
        w = self.wall_nodes
        if w:
            robot, humans, walls = split_walls(obs, w)
        else:
            robot, humans = split_obs(obs)
        x = self.robot_mlp(robot).unsqueeze(1)
        if humans.shape[1]:
            x = torch.cat([x, self.human_mlp(humans)], dim=1)
        if not w:
            allowed = None if torch.compiler.is_compiling() else self.allowed_pairs(x.shape[1])
            h1, a1 = self.attention[0](x, allowed)
            rows = 1 if robot_only else None
            h2, a2 = self.attention[1](h1, allowed, rows)
            self.last_attention = a1[:, 0].detach()
            self.last_attention_layer2 = a2[:, 0].detach()
            if robot_only:
                return x[:, :1] + h1[:, :1] + h2
            return x + h1 + h2
        agents = x.shape[1]
        mask = walls[..., W_MASK] > 0.5
        x = torch.cat([x, self.wall_mlp(walls[..., :WALL_FEATURES]) * mask[..., None]], dim=1)
        key_mask = torch.cat([torch.ones(x.shape[0], agents, dtype=torch.bool, device=x.device),
                              mask], dim=1)
        allowed = None if torch.compiler.is_compiling() else self.allowed_pairs(x.shape[1], w)
        h1, a1 = self.attention[0](x, allowed, agents, key_mask, w)   # walls keep their feature
        h1 = torch.cat([h1, x[:, agents:]], dim=1)
        h2, a2 = self.attention[1](h1, allowed, 1 if robot_only else agents, key_mask, w)
        self.last_attention = a1[:, 0].detach()
        self.last_attention_layer2 = a2[:, 0].detach()
        if robot_only:
            return x[:, :1] + h1[:, :1] + h2
        return x + h1 + torch.cat([h2, h1[:, agents:]], dim=1)

    def embed(self, obs: Tensor) -> Tensor:
        """The robot's 32-d state embedding ``(B, 32)``."""
        return self.forward(obs, robot_only=True)[:, 0]


# -------------------------------------------------------------------------------------- heads
class _Dueling(nn.Module):
    """Value stream ``E→32→1`` and advantage stream ``E→32→81``; per-sample advantage mean."""

    def __init__(self, dim: int, hidden: int = 32, n_actions: int = N_ACTIONS) -> None:
        super().__init__()
        self.value = mlp([dim, hidden, 1])
        self.advantage = mlp([dim, hidden, n_actions])

    def forward(self, z: Tensor) -> Tensor:
        a = self.advantage(z)
        return self.value(z) + a - a.mean(dim=-1, keepdim=True)


class HyperPlannerHead(nn.Module):
    """Hyp²Nav's policy head: the state embedding mapped into the Poincaré ball and through two
    hyperbolic linear layers to an E-d point (the *hyperbolic embedding*, whose distance from the
    origin the paper analyses), read out by the dueling streams."""

    def __init__(self, embedding_dim: int, curvature: float = 1.0) -> None:
        super().__init__()
        self.curvature = float(curvature)
        self.hyp1 = hyp.HypLinear(NODE_DIM, NODE_DIM)
        self.hyp2 = hyp.HypLinear(NODE_DIM, embedding_dim)
        self.dueling = _Dueling(embedding_dim)

    def embed(self, s: Tensor) -> Tensor:
        """The E-d point of the ball for state embeddings ``s`` ``(B, 32)``."""
        c = self.curvature
        z = self.hyp1(hyp.expmap0(s, c), c)
        return self.hyp2(hyp.hyp_relu(z, c), c)

    def forward(self, s: Tensor) -> Tensor:
        return self.dueling(hyp.logmap0(self.embed(s), self.curvature))


class EuclideanHead(nn.Module):
    """The Euclidean counterpart of :class:`HyperPlannerHead`: linear 32→32, ReLU, linear 32→E,
    then the same dueling streams."""

    def __init__(self, embedding_dim: int) -> None:
        super().__init__()
        self.lin1 = nn.Linear(NODE_DIM, NODE_DIM)
        self.lin2 = nn.Linear(NODE_DIM, embedding_dim)
        self.dueling = _Dueling(embedding_dim)

    def embed(self, s: Tensor) -> Tensor:
        return self.lin2(torch.relu(self.lin1(s)))

    def forward(self, s: Tensor) -> Tensor:
        return self.dueling(self.embed(s))


class DuelingHead(nn.Module):
    """SG-D3QN's dueling head: features 32→128→128, value 128→128→1, advantage 128→128→81 (the
    advantage mean is taken per sample, not over the batch as in the reference code)."""

    def __init__(self, hidden: int = 128) -> None:
        super().__init__()
        self.features = mlp([NODE_DIM, hidden, hidden], last_relu=True)
        self.dueling = _Dueling(hidden, hidden)

    def embed(self, s: Tensor) -> Tensor:
        return self.features(s)

    def forward(self, s: Tensor) -> Tensor:
        return self.dueling(self.features(s))


# ---------------------------------------------------------------------------- configuration
@dataclass(frozen=True)
class ModelConfig:
    """What a checkpoint needs to rebuild the model.

    ``agent``: ``"hyp2nav"`` (HyperPlanner head) or ``"sgd3qn"`` (Euclidean). ``embedding_dim``:
    E of the head; for ``sgd3qn`` ``None`` selects SG-D3QN's own 128-wide dueling head, an integer
    the Euclidean mirror of the HyperPlanner head. ``curiosity``: ``"hyper"``, ``"icm"``,
    ``"re3"`` or ``"none"``. ``curvature``: c of every hyperbolic map and layer.
    ``wall_nodes``: the wall nodes of the observations the model reads (the scenario's
    ``robot.wall_nodes``; 0, the paper's models, on open floors): every graph encoder of the
    model (Q, state predictor, curiosity) then takes them as nodes of their own type.
    """

    agent: str = "hyp2nav"
    embedding_dim: int | None = 2
    curiosity: str = "hyper"
    curvature: float = 1.0
    wall_nodes: int = 0

    def __post_init__(self) -> None:
        if self.agent not in ("hyp2nav", "sgd3qn"):
            raise ValueError(f"agent must be 'hyp2nav' or 'sgd3qn', got {self.agent!r}")
        if self.curiosity not in ("hyper", "icm", "re3", "none"):
            raise ValueError(f"curiosity must be one of hyper, icm, re3, none, got {self.curiosity!r}")
        if self.embedding_dim is None:
            if self.agent == "hyp2nav":
                raise ValueError("the hyp2nav agent needs an embedding dimension (E >= 1)")
        elif isinstance(self.embedding_dim, bool) or int(self.embedding_dim) != self.embedding_dim \
                or self.embedding_dim < 1:
            raise ValueError(f"embedding_dim must be a positive integer, got {self.embedding_dim!r}")
        if not (isinstance(self.curvature, (int, float)) and math.isfinite(self.curvature)
                and self.curvature > 0):
            raise ValueError(f"curvature must be a positive finite number, got {self.curvature!r}")
        if isinstance(self.wall_nodes, bool) or not isinstance(self.wall_nodes, int) \
                or self.wall_nodes < 0:
            raise ValueError(f"wall_nodes must be a non-negative integer, got {self.wall_nodes!r}")

    @property
    def curiosity_dim(self) -> int:
        """E of HyperCuriosity: the head's E, or 2 when the head has none."""
        return self.embedding_dim or 2

    def to_dict(self) -> dict:
        return asdict(self)


class QNetwork(nn.Module):
    """Graph encoder + head: ``Q(s, ·)`` ``(B, 81)`` for observations ``(B, 9 + 5n)``."""

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        self.encoder = GraphEncoder(config.wall_nodes)
        if config.agent == "hyp2nav":
            self.head: nn.Module = HyperPlannerHead(config.embedding_dim, config.curvature)
        elif config.embedding_dim is None:
            self.head = DuelingHead()
        else:
            self.head = EuclideanHead(config.embedding_dim)

    def forward(self, obs: Tensor) -> Tensor:
        return self.head(self.encoder.embed(obs))


class StatePredictor(nn.Module):
    """Next human states ``(B, n, 5)`` in the *current* observation frame, from the current
    observation: a constant-velocity step corrected by an MLP on each human's node feature.
    Walls are static: the predictor reads their nodes (the humans attend to them) but predicts
    nothing for them; the look-ahead moves them into the next frame
    (:class:`crowdnav_mz.agents.planning.Lookahead`)."""

    def __init__(self, time_step_s: float = DEFAULT_TIME_STEP_S, wall_nodes: int = 0) -> None:
        super().__init__()
        self.time_step_s = float(time_step_s)
        self.encoder = GraphEncoder(wall_nodes)
        self.motion = mlp([NODE_DIM, 64, HUMAN_DIM])

    def forward(self, obs: Tensor) -> Tensor:
        w = self.encoder.wall_nodes
        humans = split_walls(obs, w)[1] if w else split_obs(obs)[1]
        if humans.shape[1] == 0:
            return humans
        delta = self.motion(self.encoder(obs)[:, 1:1 + humans.shape[1]])
        base = torch.cat([humans[..., H_POS] + self.time_step_s * humans[..., H_VEL],
                          humans[..., H_VX:]], -1)
        return base + delta


# ---------------------------------------------------------------------------------- curiosity
class _LearnedCuriosity(nn.Module):
    """Pathak et al.'s scheme shared by HyperCuriosity and ICM: a feature net ``φ``, a forward
    model ``f̂(φ(s), a)``, an inverse model ``g(φ(s), φ(s')) → logits(a)``, a prediction error
    ``err(φ(s'), f̂)``. Loss ``(1−β)·CE(g, a) + β·mean err``; intrinsic reward ``η·err``.
    Subclasses define ``features``, ``predict``, ``error`` and ``inverse_logits``."""

    beta: float
    eta: float

    def _both(self, obs: Tensor, next_obs: Tensor) -> tuple[Tensor, Tensor]:
        """``φ(obs), φ(next_obs)`` from one batched call when they have the same layout."""
        if obs.shape[1] == next_obs.shape[1]:
            both = self.features(torch.cat([obs, next_obs]))
            return both[: obs.shape[0]], both[obs.shape[0]:]
        return self.features(obs), self.features(next_obs)

    @torch.no_grad()
    def intrinsic_reward(self, obs: Tensor, action: Tensor, next_obs: Tensor,
                         index: Tensor | None = None) -> Tensor:
        """``η·err`` per transition; row ``j`` of ``action``/``next_obs`` starts from
        ``obs[index[j]]`` (default: row ``j``)."""
        phi, phi_next = self._both(obs, next_obs)
        if index is not None:
            phi = phi[index]
        return self.eta * self.error(phi_next, self.predict(phi, action))

    def loss(self, obs: Tensor, action: Tensor, next_obs: Tensor) -> Tensor:
        return self.real_step(obs, action, next_obs)[0]

    def real_step(self, obs: Tensor, action: Tensor, next_obs: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """The training loss on the real transitions, their intrinsic rewards (from the same
        forward pass, before the update) and the features ``φ(obs)`` (detached: the start points
        of :meth:`extra_rewards`)."""
        phi, phi_next = self._both(obs, next_obs)
        err = self.error(phi_next, self.predict(phi, action))
        ce = F.cross_entropy(self.inverse_logits(phi, phi_next), action)
        loss = (1 - self.beta) * ce + self.beta * err.mean()
        return loss, self.eta * err.detach(), phi.detach()

    @torch.no_grad()
    def extra_rewards(self, phi: Tensor, action: Tensor, phi_next: Tensor) -> Tensor:
        """``η·err`` of transitions given by their features: from ``phi`` under ``action`` to
        ``phi_next`` (the simulated transitions: ``phi`` rows of :meth:`real_step`, ``phi_next``
        from :meth:`features`)."""
        return self.eta * self.error(phi_next, self.predict(phi, action))


class HyperCuriosity(_LearnedCuriosity):
    """Hyperbolic curiosity (SPEC section 4): feature net φ (own graph encoder, exp0, hyperbolic
    linear 32→2E, hyperbolic ReLU, hyperbolic linear 2E→E), forward model
    ``[log0 φ(s), onehot(a)] → exp0 → (E+81)→64→32 (hyperbolic linear), hyperbolic ReLU, 32→E``,
    inverse model on ``[log0 φ(s), log0 φ(s')]``: 2E→32→E, ReLU, E→81 logits. The error is the
    Poincaré distance ``d_P(φ(s'), f̂)``; β = 0.2, η = 0.1. 21,075 + 342·E + 2·E² parameters."""

    def __init__(self, embedding_dim: int = 2, curvature: float = 1.0, beta: float = 0.2,
                 eta: float = 0.1, wall_nodes: int = 0) -> None:
        super().__init__()
        e = embedding_dim
        self.curvature, self.beta, self.eta = float(curvature), float(beta), float(eta)
        self.encoder = GraphEncoder(wall_nodes)
        self.f1 = hyp.HypLinear(NODE_DIM, 2 * e)
        self.f2 = hyp.HypLinear(2 * e, e)
        self.fwd1 = hyp.HypLinear(e + N_ACTIONS, 64)
        self.fwd2 = hyp.HypLinear(64, 32)
        self.fwd3 = hyp.HypLinear(32, e)
        self.inverse = mlp([2 * e, 32, e, N_ACTIONS])

    def features(self, obs: Tensor) -> Tensor:
        return self.ball_features(self.encoder.embed(obs))

    def ball_features(self, s: Tensor) -> Tensor:
        """The feature net after the graph encoder: state embeddings ``(B, 32)`` → ball ``(B, E)``."""
        c = self.curvature
        return self.f2(hyp.hyp_relu(self.f1(hyp.expmap0(s, c), c), c), c)

    def predict(self, phi: Tensor, action: Tensor) -> Tensor:
        c = self.curvature
        x = torch.cat([hyp.logmap0(phi, c), F.one_hot(action, N_ACTIONS).to(phi.dtype)], -1)
        h = self.fwd2(self.fwd1(hyp.expmap0(x, c), c), c)
        return self.fwd3(hyp.hyp_relu(h, c), c)

    def error(self, phi_next: Tensor, predicted: Tensor) -> Tensor:
        return hyp.dist(phi_next, predicted, self.curvature)

    def inverse_logits(self, phi: Tensor, phi_next: Tensor) -> Tensor:
        c = self.curvature
        return self.inverse(torch.cat([hyp.logmap0(phi, c), hyp.logmap0(phi_next, c)], -1))


class ICM(_LearnedCuriosity):
    """The ICM of Martinez et al. (Pathak et al.'s module on SG-D3QN's graph): feature net (own
    graph encoder, 32→256→128), inverse 256→256→128→81, forward (128+81)→256→128→128. The error
    is ``½|φ(s') − f̂|²``; β = 0.2, η = 0.1."""

    def __init__(self, beta: float = 0.2, eta: float = 0.1, wall_nodes: int = 0) -> None:
        super().__init__()
        self.beta, self.eta = float(beta), float(eta)
        self.encoder = GraphEncoder(wall_nodes)
        self.feature = mlp([NODE_DIM, 256, 128])
        self.inverse = mlp([256, 256, 128, N_ACTIONS])
        self.forward_model = mlp([128 + N_ACTIONS, 256, 128, 128])

    def features(self, obs: Tensor) -> Tensor:
        return self.feature(self.encoder.embed(obs))

    def predict(self, phi: Tensor, action: Tensor) -> Tensor:
        return self.forward_model(torch.cat([phi, F.one_hot(action, N_ACTIONS).to(phi.dtype)], -1))

    def error(self, phi_next: Tensor, predicted: Tensor) -> Tensor:
        return 0.5 * (predicted - phi_next).pow(2).sum(-1)

    def inverse_logits(self, phi: Tensor, phi_next: Tensor) -> Tensor:
        return self.inverse(torch.cat([phi, phi_next], -1))


class RE3(nn.Module):
    """RE3 (Seo et al. 2021): a fixed, randomly initialised encoder (graph encoder, 32→256→128);
    the intrinsic reward of a state is ``β·log(1 + d_k / σ)``, ``d_k`` the Euclidean *distance* to
    its k-th nearest neighbour among the batch's next states and ``σ`` a running standard
    deviation of those distances. Not trained (``loss`` is ``None``)."""

    def __init__(self, beta: float = 0.2, k: int = 3, wall_nodes: int = 0) -> None:
        super().__init__()
        if k < 1:
            raise ValueError(f"RE3 needs k >= 1, got {k}")
        self.beta, self.k = float(beta), int(k)
        self.encoder = GraphEncoder(wall_nodes)
        self.feature = mlp([NODE_DIM, 256, 128])
        for p in self.parameters():
            p.requires_grad_(False)
        self.register_buffer("_count", torch.zeros((), dtype=torch.float64))
        self.register_buffer("_mean", torch.zeros((), dtype=torch.float64))
        self.register_buffer("_m2", torch.zeros((), dtype=torch.float64))

    @torch.no_grad()
    def intrinsic_reward(self, obs: Tensor, action: Tensor, next_obs: Tensor,
                         index: Tensor | None = None) -> Tensor:
        y = self.feature(self.encoder.embed(next_obs))
        b = y.shape[0]
        if b < 2:
            return torch.zeros(b, dtype=y.dtype, device=y.device)
        d = torch.cdist(y, y)
        k = min(self.k, b - 1)
        dk = d.kthvalue(k + 1, dim=1).values            # the 1st smallest is the state itself
        self._update(dk.double())
        sigma = torch.sqrt(self._m2 / self._count.clamp_min(1)).clamp_min(1e-8).to(y.dtype)
        return self.beta * torch.log1p(dk / sigma)

    def _update(self, x: Tensor) -> None:
        """Chan et al.'s parallel update of the running mean and variance."""
        n_b = float(x.numel())
        mean_b = x.mean()
        m2_b = ((x - mean_b) ** 2).sum()
        n = self._count + n_b
        delta = mean_b - self._mean
        self._mean += delta * n_b / n
        self._m2 += m2_b + delta ** 2 * self._count * n_b / n
        self._count.copy_(n)

    def loss(self, obs: Tensor, action: Tensor, next_obs: Tensor) -> None:
        return None


def make_curiosity(config: ModelConfig) -> nn.Module | None:
    if config.curiosity == "hyper":
        return HyperCuriosity(config.curiosity_dim, config.curvature, wall_nodes=config.wall_nodes)
    if config.curiosity == "icm":
        return ICM(wall_nodes=config.wall_nodes)
    if config.curiosity == "re3":
        return RE3(wall_nodes=config.wall_nodes)
    return None


def count_parameters(module: nn.Module | None, trainable_only: bool = False) -> int:
    if module is None:
        return 0
    return sum(p.numel() for p in module.parameters() if p.requires_grad or not trainable_only)


RADIUS_DEFINITIONS = {
    "head": "the point the Q head's dueling streams read: the HyperPlanner's E-d output point"
            " (Euclidean heads: their E-d feature)",
    "state": "the 32-d state embedding s itself: d(0, exp0(s)) = 2|s| in closed form, the"
             " radius exp0 gives before the ball's clamp (Euclidean heads: |s|)",
    "input": "the HyperPlanner's input point exp0(s) as the head computes it, clamped into the"
             " ball (float32: geodesic radius at most 6.21), so it saturates once |s| > 3.1"
             " (Euclidean heads: s)",
    "hidden": "the HyperPlanner's hidden point, after its first hyperbolic linear layer and"
              " hyperbolic ReLU (Euclidean heads: their first hidden layer)",
    "curiosity": "HyperCuriosity's feature point phi(s), from its own graph encoder (ICM: its"
                 " feature vector); only checkpoints that keep the curiosity module have it",
}
"""The embeddings whose radius (geodesic distance from the ball's origin; for a Euclidean
embedding, its norm) :func:`embedding_readings` reads."""

ATTENTION_DEFINITIONS = {
    "others": "1 - the robot's weight on itself in the first attention layer",
    "others-layer2": "1 - the robot's weight on itself in the second attention layer",
    "nearest": "the first layer's weight on the nearest human (smallest surface gap)",
    "max": "the first layer's largest weight on any one human",
}
"""Readings of the attention the robot pays to the crowd, from its row of the Q network's graph
encoder."""

NEAR_M = 2.0
"""Centre-to-centre distance (m) within which a human counts as near the robot."""


def _ball_radius(p: Tensor, c: float) -> Tensor:
    return hyp.dist(torch.zeros_like(p), p, c)


def _head_points(head: nn.Module, s: Tensor) -> tuple[Tensor, Tensor, Tensor, float | None]:
    """The input, hidden and output points of a Q head for state embeddings ``s``, and the
    curvature of the ball they lie in (None: Euclidean)."""
    if isinstance(head, HyperPlannerHead):
        c = head.curvature
        p_in = hyp.expmap0(s, c)
        p_hidden = hyp.hyp_relu(head.hyp1(p_in, c), c)
        return p_in, p_hidden, head.hyp2(p_hidden, c), c
    if isinstance(head, EuclideanHead):
        hidden = torch.relu(head.lin1(s))
        return s, hidden, head.lin2(hidden), None
    hidden = head.features[:2](s)           # DuelingHead: its first layer and ReLU
    return s, hidden, head.features[2:](hidden), None


def embedding_readings(q: QNetwork, obs: np.ndarray,
                       curiosity: nn.Module | None = None) -> dict[str, np.ndarray]:
    """For robot observations ``obs`` ``(B, D)``: every radius of :data:`RADIUS_DEFINITIONS`
    (``radius:<name>``; ``radius:curiosity`` is NaN without a curiosity module that has
    features), every attention reading of :data:`ATTENTION_DEFINITIONS` (``attention:<name>``;
    human readings are NaN without humans), ``nearest_gap_m`` (the smallest surface gap to a
    human, NaN without humans) and ``humans_near`` (humans within :data:`NEAR_M` centre to
    centre), each ``(B,)`` float64."""
    obs = np.asarray(obs, np.float32)
    if obs.ndim != 2:
        raise ValueError(f"embedding_readings: observations must be (B, D), got shape {obs.shape}")
    w = q.encoder.wall_nodes
    with torch.no_grad():
        x = torch.as_tensor(obs, device=next(q.parameters()).device)
        s = q.encoder.embed(x)
        a1 = q.encoder.last_attention.double().cpu().numpy()
        a2 = q.encoder.last_attention_layer2.double().cpu().numpy()
        p_in, p_hidden, p_head, c = _head_points(q.head, s)
        size = (lambda p: _ball_radius(p, c)) if c is not None else \
            (lambda p: torch.linalg.vector_norm(p, dim=-1))
        norm_s = torch.linalg.vector_norm(s, dim=-1)
        out = {"radius:head": size(p_head), "radius:state": 2 * norm_s if c is not None else norm_s,
               "radius:input": size(p_in), "radius:hidden": size(p_hidden)}
        if isinstance(curiosity, HyperCuriosity):
            out["radius:curiosity"] = _ball_radius(curiosity.features(x), curiosity.curvature)
        elif curiosity is not None and hasattr(curiosity, "features"):
            out["radius:curiosity"] = torch.linalg.vector_norm(curiosity.features(x), dim=-1)
        else:
            out["radius:curiosity"] = torch.full((len(obs),), float("nan"))
    read = {k: v.double().cpu().numpy() for k, v in out.items()}
    x = x.cpu()
    if w:
        _, humans, _ = split_walls(x, w)
    else:
        _, humans = split_obs(x)
    humans = humans.double().numpy()
    n = humans.shape[1]
    read["attention:others"] = 1.0 - a1[:, 0]
    read["attention:others-layer2"] = 1.0 - a2[:, 0]
    if n:
        centre = np.hypot(humans[..., 0], humans[..., 1])
        gap = centre - humans[..., 4]
        nearest = np.argmin(gap, axis=1)
        on_humans = a1[:, 1:1 + n]
        read["attention:nearest"] = on_humans[np.arange(len(obs)), nearest]
        read["attention:max"] = on_humans.max(axis=1)
        read["nearest_gap_m"] = gap.min(axis=1)
        read["humans_near"] = (centre <= NEAR_M).sum(axis=1).astype(np.float64)
    else:
        nan = np.full(len(obs), np.nan)
        read.update({"attention:nearest": nan, "attention:max": nan.copy(),
                     "nearest_gap_m": nan.copy(), "humans_near": np.zeros(len(obs))})
    return read


def radius_and_attention(q: QNetwork, obs: np.ndarray, radius: str = "head") -> tuple[float, np.ndarray]:
    """For one robot observation: the radius of one of ``q``'s embeddings (``radius``, a key of
    :data:`RADIUS_DEFINITIONS` but ``curiosity``; default the head's point: geodesic ``d(0, z)``
    for the HyperPlanner head, ``|z|`` for a Euclidean one) and the robot's row of the first
    attention layer ``(1 + n + w,)`` (entry 0: itself; then the humans, then the wall nodes)."""
    if radius not in RADIUS_DEFINITIONS or radius == "curiosity":
        raise ValueError(f"radius: unknown embedding {radius!r}; one of head, state, input, hidden")
    with torch.no_grad():
        s = q.encoder.embed(torch.as_tensor(obs[None], dtype=torch.float32,
                                            device=next(q.parameters()).device))
        att = q.encoder.last_attention[0].cpu().numpy().copy()
        p_in, p_hidden, p_head, c = _head_points(q.head, s)
        if radius == "state":
            value = torch.linalg.vector_norm(s, dim=-1) * (2 if c is not None else 1)
        else:
            p = {"head": p_head, "input": p_in, "hidden": p_hidden}[radius]
            value = _ball_radius(p, c) if c is not None else torch.linalg.vector_norm(p, dim=-1)
    return float(value[0].cpu()), att
