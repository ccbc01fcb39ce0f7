"""The actor-critic networks of the learned planner (the paper's "Network Architecture").

One network class, two variants, chosen by ``NetworkConfig.core``:

* ``"ff"`` (Ours-noLSTM): the encoded observation goes through one more dense layer;
* ``"gru"`` / ``"lstm"`` (Ours-LSTM): a recurrent cell whose hidden state is carried from one
  decision to the next within a search and reset (zeroed) when a new search starts;
* ``"ff_gru"`` (recurrent): the feed-forward core's layer with a GRU memory beside it,
  ``y = ReLU(fc(x)); h' = GRU(y, h); out = y + proj(h')``, ``proj`` initialised to zero. Its
  parameter names include the feed-forward core's, so it can start from a trained ``ff``
  network (``TrainConfig.init_weights``) and compute exactly that network's outputs until the
  memory has learned something worth adding;
* ``"ff_lstm"`` (Ours-LSTM): the same with an LSTM memory, ``h', c' = LSTM(y, (h, c)); out = y +
  proj(h')``, ``proj`` initialised to zero; state = [h, c].

Encoders (the reference implementation's sizes by default, ~0.75 M parameters)::

    maps (B, C, w, w) -> flatten (C*w*w = 2304) -> MLP map_hidden (256, 128, 64, 64)
    position (B, 2)          -> Linear + ReLU (aux_hidden)
    vertex (B, V)            -> Linear + ReLU (aux_hidden)
    previous_action (B, A)   -> Linear + ReLU (aux_hidden)
    concat -> Linear + ReLU (core_size) -> core -> heads

With a ``budget`` entry in the observation layout (``ObservationConfig.budget_scale_j``, not in
the paper) the budget b (B, 1) is added inside the fuse layer's ReLU,
``ReLU(W x + b_0 + W_b ReLU(W_e b + b_e))``, with ``W_b`` zero at initialisation: a network with
the input can start from one without it (``TrainConfig.init_weights``) and computes exactly
its outputs until ``W_b`` has learned what the energy left is worth.

With ``map_conv`` (not in the paper) a small convolutional stack over the same maps (every
channel of every scale, 3x3 kernels, the first at stride 1 and the others at stride 2) adds
its term inside the same ReLU, ``... + W_m conv(maps)``, with ``W_m`` zero at initialisation:
what the dense encoder cannot see easily (where in the window things are, next to what) is
offered to a network that can start, exactly, from one without it.

Action heads (``NetworkConfig.action_head``):

* ``"index"`` (the paper): Linear(core_size, A) logits, one per action index;
* ``"edge"``: the index logits plus a score of each action from what it does
  (``policies.action_features``: the edge's geometry and energy, and sums of the 1x window's
  unseen cells, belief, entropy and obstacles over the cells its footprint sweeps)::

      h_a = ReLU(W2 ReLU(W_s features + W_f f_a)) -> logit_a += w_p . h_a, valid_a += w_v . h_a

  With ``edge_seen_features`` the head also reads, per action, the sums over its sweep of the
  *seen* cells' entropy and belief x entropy (``SEEN_FEATURES``): the detections not yet
  confirmed that the primitive would look at again (the other sums cannot tell two found
  targets under a sweep from three cells at belief 0.67); and the same two plus the unseen
  cells and their belief over the cells around where the primitive ends (``EdgeGeometry.reach``),
  what the decisions after it can reach. They enter through their own weight
  matrix ``W_c`` (zero at initialisation), so a network with them can start from one without
  (``TrainConfig.init_weights``) and computes exactly its outputs until ``W_c`` has learned.

  The same observation, the same outputs: only the head differs.

Heads (all (B, A) or (B,)): ``logits`` of the policy (unmasked: masking is
``policies.losses.masked_logits``), ``valid_logits`` (the valid-action prediction, a sigmoid
per action, trained by the asymmetric BCE), ``value`` (the critic).

The recurrent state is one tensor (B, state_size): the GRU's h (state_size = core_size), or
the LSTM's [h, c] concatenated (2 * core_size); the feed-forward variant has state_size 0 and
passes an empty (B, 0) tensor through, so every variant has the same signature and the
exported TorchScript module can be scripted from it unchanged.
"""

from __future__ import annotations

import dataclasses
import itertools
import typing
from typing import Annotated, Any, Literal, NamedTuple

import numpy as np
import pydantic.dataclasses
import torch
from pydantic import Field, Strict, model_validator
from torch import Tensor, nn

from companion.configs import CONFIG, Flag, load_config
from companion.core.observation import ObservationLayout
from companion.core.search import EdgeTable
from policies.action_features import CELLS_SCALE, DYNAMIC_FEATURES, EdgeGeometry, edge_geometry

Core = Literal["ff", "gru", "lstm", "ff_gru", "ff_lstm"]
CORES: tuple[str, ...] = typing.get_args(Core)
SEEN_FEATURES = ("seen_entropy_bits", "seen_belief_x_entropy",  # under the sweep
                 "reach_seen_entropy_bits", "reach_seen_belief_x_entropy",  # around the end
                 "reach_unseen", "reach_unseen_belief")
ActionHead = Literal["index", "edge"]
ACTION_HEADS: tuple[str, ...] = typing.get_args(ActionHead)
PositiveInt = Annotated[int, Strict(), Field(gt=0)]
INPUT_KEYS = ("maps", "position", "previous_action", "vertex")
OPTIONAL_INPUT_KEYS = ("budget",)


@pydantic.dataclasses.dataclass(frozen=True, config=CONFIG)
class NetworkConfig:
    """Sizes of the actor-critic network.

    Attributes:
        core: "ff" (feed-forward, Ours-noLSTM), "gru", "lstm", "ff_gru" or "ff_lstm" (recurrent).
        map_hidden: widths of the map encoder's dense layers (at least one).
        aux_hidden: width of the position, vertex and previous-action encoders.
        core_size: width of the fused features and of the core (the recurrent hidden size).
        action_head: "index" (the paper's logits per action index) or "edge" (scored from each
            action's edge; module docstring).
        action_hidden: width of the edge head's hidden layers.
        edge_seen_features: the edge head also reads the seen cells' uncertainty under each
            action's sweep and around its end, and the unseen cells there (module docstring;
            needs action_head "edge").
        map_conv: channel widths of the optional convolutional map path (module docstring);
            empty (the paper): none.
    """

    core: Core = "ff"
    map_hidden: Annotated[tuple[PositiveInt, ...], Field(min_length=1)] = (256, 128, 64, 64)
    aux_hidden: PositiveInt = 32
    core_size: PositiveInt = 128
    action_head: ActionHead = "index"
    action_hidden: PositiveInt = 64
    edge_seen_features: Flag = False
    map_conv: tuple[PositiveInt, ...] = ()

    @model_validator(mode="after")
    def _seen_features_need_the_edge_head(self) -> NetworkConfig:
        if self.edge_seen_features and self.action_head != "edge":
            raise ValueError(f"edge_seen_features needs action_head 'edge', got {self.action_head!r}")
        return self

    @classmethod
    def from_dict(cls, data: typing.Mapping[str, Any], where: str = "") -> NetworkConfig:
        """From a parsed YAML mapping; unknown keys raise ValueError naming the key."""
        return load_config(cls, data, where)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["map_hidden"] = list(self.map_hidden)
        d["map_conv"] = list(self.map_conv)
        return d

    @property
    def recurrent(self) -> bool:
        return self.core != "ff"

    @property
    def state_size(self) -> int:
        """Width of the carried state: 0 (ff), core_size (gru, ff_gru), 2 * core_size (lstm, ff_lstm)."""
        size = self.core_size
        return {"ff": 0, "gru": size, "lstm": 2 * size, "ff_gru": size, "ff_lstm": 2 * size}[self.core]


class NetOutput(NamedTuple):
    """One forward pass: logits (B, A), valid_logits (B, A), value (B,), state (B, state_size)."""

    logits: Tensor
    valid_logits: Tensor
    value: Tensor
    state: Tensor


class FFCore(nn.Module):
    """Dense core; the state (B, 0) is passed through untouched."""

    def __init__(self, size: int) -> None:
        super().__init__()
        self.fc = nn.Linear(size, size)

    def forward(self, x: Tensor, state: Tensor) -> tuple[Tensor, Tensor]:
        return torch.relu(self.fc(x)), state


class GRUCore(nn.Module):
    """GRU cell; state = h (B, size)."""

    def __init__(self, size: int) -> None:
        super().__init__()
        self.cell = nn.GRUCell(size, size)

    def forward(self, x: Tensor, state: Tensor) -> tuple[Tensor, Tensor]:
        h = self.cell(x, state)
        return h, h


class LSTMCore(nn.Module):
    """LSTM cell; state = [h, c] (B, 2 * size)."""

    def __init__(self, size: int) -> None:
        super().__init__()
        self.size = size
        self.cell = nn.LSTMCell(size, size)

    def forward(self, x: Tensor, state: Tensor) -> tuple[Tensor, Tensor]:
        h, c = self.cell(x, (state[:, : self.size], state[:, self.size:]))
        return h, torch.cat([h, c], dim=1)


class FFGRUCore(nn.Module):
    """FFCore's layer plus a residual GRU memory (module docstring); state = h (B, size)."""

    def __init__(self, size: int) -> None:
        super().__init__()
        self.fc = nn.Linear(size, size)
        self.cell = nn.GRUCell(size, size)
        self.proj = nn.Linear(size, size)

    def forward(self, x: Tensor, state: Tensor) -> tuple[Tensor, Tensor]:
        y = torch.relu(self.fc(x))
        h = self.cell(y, state)
        return y + self.proj(h), h


class FFLSTMCore(nn.Module):
    """FFCore's layer plus a residual LSTM memory (module docstring); state = [h, c] (B, 2 * size)."""

    def __init__(self, size: int) -> None:
        super().__init__()
        self.size = size
        self.fc = nn.Linear(size, size)
        self.cell = nn.LSTMCell(size, size)
        self.proj = nn.Linear(size, size)

    def forward(self, x: Tensor, state: Tensor) -> tuple[Tensor, Tensor]:
        y = torch.relu(self.fc(x))
        h, c = self.cell(y, (state[:, : self.size], state[:, self.size:]))
        return y + self.proj(h), torch.cat([h, c], dim=1)


class BudgetPath(nn.Module):
    """The budget's term inside the fuse layer (module docstring); ``out`` starts at zero."""

    def __init__(self, hidden: int, size: int) -> None:
        super().__init__()
        self.encoder = nn.Linear(1, hidden)
        self.out = nn.Linear(hidden, size, bias=False)

    def forward(self, budget: Tensor | None, like: Tensor) -> Tensor:
        if budget is None:
            raise ValueError("this network reads the observation's budget entry: it is missing")
        return self.out(torch.relu(self.encoder(budget)))


class NoBudgetPath(nn.Module):
    """The term of a network without the budget input: zero (whatever it is given)."""

    def forward(self, budget: Tensor | None, like: Tensor) -> Tensor:
        return torch.zeros_like(like)


class MapConvPath(nn.Module):
    """The convolutional map path's term inside the fuse layer (module docstring); ``out`` starts
    at zero."""

    def __init__(self, map_shape: tuple[int, int, int], widths: tuple[int, ...], size: int) -> None:
        super().__init__()
        c, h, w = map_shape
        layers: list[nn.Module] = []
        for i, width in enumerate(widths):
            stride = 1 if i == 0 else 2
            layers += [nn.Conv2d(c, width, 3, stride=stride, padding=1), nn.ReLU()]
            c = width
            if stride == 2:
                h, w = (h + 1) // 2, (w + 1) // 2
        self.conv = nn.Sequential(*layers)
        self.out = nn.Linear(c * h * w, size, bias=False)

    def forward(self, maps: Tensor, like: Tensor) -> Tensor:
        return self.out(self.conv(maps).flatten(1))


class NoMapConvPath(nn.Module):
    """The term of a network without the convolutional path: zero."""

    def forward(self, maps: Tensor, like: Tensor) -> Tensor:
        return torch.zeros_like(like)


def entropy_bits(b: Tensor) -> Tensor:
    """Binary entropy (bits) of beliefs b, clamped away from 0 and 1."""
    p = b.clamp(1e-6, 1.0 - 1e-6)
    return -(p * torch.log2(p) + (1.0 - p) * torch.log2(1.0 - p))


class NoEdgeHead(nn.Module):
    """The "index" head's edge term: zeros."""

    def __init__(self, n_actions: int) -> None:
        super().__init__()
        self.n_actions = n_actions

    def forward(self, features: Tensor, maps: Tensor, vertex: Tensor) -> tuple[Tensor, Tensor]:
        zeros = features.new_zeros(features.shape[0], self.n_actions)
        return zeros, zeros


class EdgeHead(nn.Module):
    """Per-action scores from each action's features (module docstring, policies.action_features).

    Args:
        geometry: the lattice's static features (V, A, F) and sweeps (V, A, w*w).
        channels: indices in maps of the 1x window's belief, obstacle and coverage channels.
    """

    def __init__(self, geometry: EdgeGeometry, channels: tuple[int, int, int], core_size: int,
                 hidden: int) -> None:
        super().__init__()
        self.static: Tensor
        self.sweep: Tensor
        self.register_buffer("static", torch.from_numpy(np.array(geometry.static, dtype=np.float32)))
        self.register_buffer("sweep", torch.from_numpy(np.array(geometry.sweep, dtype=np.float32)))
        self.belief_ch, self.obstacle_ch, self.coverage_ch = channels
        self.cells_scale = float(CELLS_SCALE)
        n_features = geometry.static.shape[2] + len(DYNAMIC_FEATURES)
        self.state_in = nn.Linear(core_size, hidden)
        self.action_in = nn.Linear(n_features, hidden)
        self.hidden = nn.Linear(hidden, hidden)
        self.policy_out = nn.Linear(hidden, 1)
        self.valid_out = nn.Linear(hidden, 1)

    def action_features(self, maps: Tensor, vertex: Tensor) -> Tensor:
        """(B, A, F) features of the actions at each observation's vertex."""
        v = vertex.argmax(dim=1)
        sweep = self.sweep[v]
        b = maps[:, self.belief_ch].flatten(1)
        obstacle = maps[:, self.obstacle_ch].flatten(1)
        unseen = (1.0 - maps[:, self.coverage_ch].flatten(1)) * (1.0 - obstacle)
        entropy = entropy_bits(b) * (1.0 - obstacle)
        per_cell = torch.stack([unseen, unseen * b, b, entropy, obstacle], dim=2)
        dynamic = torch.bmm(sweep, per_cell) / self.cells_scale
        return torch.cat([self.static[v], dynamic], dim=2)

    def forward(self, features: Tensor, maps: Tensor, vertex: Tensor) -> tuple[Tensor, Tensor]:
        f = self.action_features(maps, vertex)
        return self.scores(self.state_in(features).unsqueeze(1) + self.action_in(f))

    def scores(self, pre: Tensor) -> tuple[Tensor, Tensor]:
        """(policy, valid) scores (B, A) from the first layer's pre-activations (B, A, hidden)."""
        h = torch.relu(self.hidden(torch.relu(pre)))
        return self.policy_out(h).squeeze(2), self.valid_out(h).squeeze(2)


class SeenEdgeHead(EdgeHead):
    """EdgeHead plus the seen cells' uncertainty under each sweep and around each primitive's end
    (``SEEN_FEATURES``, module docstring), through a zero-initialised weight matrix of its own."""

    def __init__(self, geometry: EdgeGeometry, channels: tuple[int, int, int], core_size: int,
                 hidden: int) -> None:
        super().__init__(geometry, channels, core_size, hidden)
        self.reach: Tensor
        self.register_buffer("reach", torch.from_numpy(np.array(geometry.reach, dtype=np.float32)))
        self.seen_in = nn.Linear(len(SEEN_FEATURES), hidden, bias=False)

    def seen_features(self, maps: Tensor, vertex: Tensor) -> Tensor:
        """(B, A, 6) ``SEEN_FEATURES``: sums over each action's sweep of the seen cells' entropy
        and belief x entropy, and over its reach of those and of the unseen cells and their belief."""
        v = vertex.argmax(dim=1)
        b = maps[:, self.belief_ch].flatten(1)
        obstacle = maps[:, self.obstacle_ch].flatten(1)
        seen = (maps[:, self.coverage_ch].flatten(1) > 0).to(b.dtype) * (1.0 - obstacle)
        unseen = (1.0 - seen) * (1.0 - obstacle)
        entropy = entropy_bits(b) * seen
        uncertain = torch.stack([entropy, b * entropy], dim=2)
        under = torch.bmm(self.sweep[v], uncertain)
        per_cell = torch.cat([uncertain, torch.stack([unseen, unseen * b], dim=2)], dim=2)
        around = torch.bmm(self.reach[v], per_cell)
        return torch.cat([under, around], dim=2) / self.cells_scale

    def forward(self, features: Tensor, maps: Tensor, vertex: Tensor) -> tuple[Tensor, Tensor]:
        f = self.action_features(maps, vertex)
        seen = self.seen_in(self.seen_features(maps, vertex))
        return self.scores(self.state_in(features).unsqueeze(1) + self.action_in(f) + seen)


def _mlp(sizes: list[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for a, b in itertools.pairwise(sizes):
        layers += [nn.Linear(a, b), nn.ReLU()]
    return nn.Sequential(*layers)


class PolicyNet(nn.Module):
    """The actor-critic network (module docstring).

    Args:
        config: the sizes and the variant.
        map_shape: (C, w, w) of the observation's maps; n_actions: A; n_vertices: V.
        geometry, edge_channels: the edge head's action features and the indices of the 1x
            belief, obstacle and coverage channels in maps (required with action_head "edge").
        budget_input: whether the observation has a ``budget`` entry the network reads.
    """

    def __init__(self, config: NetworkConfig, map_shape: tuple[int, int, int], n_actions: int,
                 n_vertices: int, geometry: EdgeGeometry | None = None,
                 edge_channels: tuple[int, int, int] | None = None, budget_input: bool = False) -> None:
        super().__init__()
        self.config = config
        self.map_shape = tuple(int(s) for s in map_shape)
        self.n_actions, self.n_vertices = int(n_actions), int(n_vertices)
        self.state_size = config.state_size
        c, h, w = self.map_shape
        aux = config.aux_hidden
        self.map_encoder = _mlp([c * h * w, *config.map_hidden])
        self.position_encoder = _mlp([2, aux])
        self.vertex_encoder = _mlp([self.n_vertices, aux])
        self.action_encoder = _mlp([self.n_actions, aux])
        self.fuse = _mlp([config.map_hidden[-1] + 3 * aux, config.core_size])
        self.budget_input = bool(budget_input)
        self.budget_path: nn.Module = BudgetPath(aux, config.core_size) if budget_input else NoBudgetPath()
        self.conv_path: nn.Module = (MapConvPath((c, h, w), config.map_conv, config.core_size)
                                     if config.map_conv else NoMapConvPath())
        cores: dict[str, type[nn.Module]] = {"ff": FFCore, "gru": GRUCore, "lstm": LSTMCore,
                                             "ff_gru": FFGRUCore, "ff_lstm": FFLSTMCore}
        self.core = cores[config.core](config.core_size)
        self.policy_head = nn.Linear(config.core_size, self.n_actions)
        self.valid_head = nn.Linear(config.core_size, self.n_actions)
        self.value_head = nn.Linear(config.core_size, 1)
        self.edge_head: nn.Module
        if config.action_head == "edge":
            if geometry is None or edge_channels is None:
                raise ValueError("NetworkConfig.action_head 'edge' needs the lattice's edge geometry "
                                 "(build the network with PolicyNet.for_layout(..., table=...))")
            want = (self.n_vertices, self.n_actions, self.map_shape[1] * self.map_shape[2])
            if geometry.sweep.shape != want:
                raise ValueError(f"edge geometry has sweeps of shape {geometry.sweep.shape}, "
                                 f"the observation needs {want}")
            head = SeenEdgeHead if config.edge_seen_features else EdgeHead
            self.edge_head = head(geometry, edge_channels, config.core_size, config.action_hidden)
        else:
            self.edge_head = NoEdgeHead(self.n_actions)
        self._init_weights()

    @classmethod
    def for_layout(cls, config: NetworkConfig, layout: ObservationLayout, table: EdgeTable | None = None,
                   radius_cells: int = 2, cell_m: float = 1.0) -> PolicyNet:
        """The network for observations of ``layout`` (companion.core.observation); the edge head also
        needs the lattice's edge table, the sensor footprint radius and the cell size."""
        shape = layout.shapes()["maps"]
        geometry, channels = None, None
        if config.action_head == "edge":
            if table is None:
                raise ValueError("NetworkConfig.action_head 'edge' needs the lattice's edge table")
            names = layout.map_channels
            need = ("belief@1x", "obstacle@1x", "coverage@1x")
            missing = [n for n in need if n not in names]
            if missing:
                raise ValueError(f"NetworkConfig.action_head 'edge' needs the observation channels {missing} "
                                 f"(the observation has {list(names)})")
            channels = (names.index(need[0]), names.index(need[1]), names.index(need[2]))
            geometry = edge_geometry(table, shape[1], radius_cells, cell_m)
        return cls(config, (shape[0], shape[1], shape[2]), layout.n_actions, layout.n_vertices,
                   geometry, channels, budget_input="budget" in layout.shapes())

    def _init_weights(self) -> None:
        """Orthogonal dense weights (gain sqrt 2 for ReLU layers; convolutions keep torch's default
        init), zero biases; a near-uniform initial policy (gain 0.01) and a unit-gain value head,
        the usual actor-critic start; the ff_gru and ff_lstm cores' memory projection, the budget and
        convolutional paths' outputs and the edge head's seen-feature weights start at zero (the
        network then computes what the one without them does)."""
        for module in self.modules():
            if isinstance(module, nn.Linear):
                nn.init.orthogonal_(module.weight, gain=float(np.sqrt(2.0)))
                if module.bias is not None:
                    nn.init.zeros_(module.bias)
        nn.init.orthogonal_(self.policy_head.weight, gain=0.01)
        nn.init.orthogonal_(self.value_head.weight, gain=1.0)
        if isinstance(self.edge_head, EdgeHead):
            nn.init.orthogonal_(self.edge_head.policy_out.weight, gain=0.01)
        if isinstance(self.core, (FFGRUCore, FFLSTMCore)):
            nn.init.zeros_(self.core.proj.weight)
        if isinstance(self.budget_path, BudgetPath):
            nn.init.zeros_(self.budget_path.out.weight)
        if isinstance(self.conv_path, MapConvPath):
            nn.init.zeros_(self.conv_path.out.weight)
        if isinstance(self.edge_head, SeenEdgeHead):
            nn.init.zeros_(self.edge_head.seen_in.weight)

    def initial_state(self, batch: int) -> Tensor:
        """The state (batch, state_size) of a fresh search: zeros."""
        return torch.zeros(batch, self.state_size)

    def forward(self, maps: Tensor, position: Tensor, previous_action: Tensor, vertex: Tensor,
                state: Tensor, budget: Tensor | None = None) -> NetOutput:
        """One decision for B observations (shapes in the module docstring); ``budget`` (B, 1)
        is required by a network built with ``budget_input`` and ignored by one without."""
        x = torch.cat([self.map_encoder(maps.flatten(1)), self.position_encoder(position),
                       self.vertex_encoder(vertex), self.action_encoder(previous_action)], dim=1)
        pre = self.fuse[0](x)
        fused = torch.relu(pre + self.budget_path(budget, pre) + self.conv_path(maps, pre))
        features, new_state = self.core(fused, state)
        edge_logits, edge_valid = self.edge_head(features, maps, vertex)
        return NetOutput(self.policy_head(features) + edge_logits, self.valid_head(features) + edge_valid,
                         self.value_head(features).squeeze(1), new_state)

    def forward_obs(self, obs: typing.Mapping[str, Tensor], state: Tensor) -> NetOutput:
        """forward() with the observation as a mapping (extra keys such as action_mask ignored)."""
        return self.forward(obs["maps"], obs["position"], obs["previous_action"], obs["vertex"], state,
                            obs.get("budget"))


def obs_to_tensors(obs: typing.Mapping[str, np.ndarray]) -> dict[str, Tensor]:
    """The network inputs (the optional ``budget`` included where present) and the mask of a
    batched numpy observation, as float32 tensors (sharing memory with the arrays where they
    are already float32)."""
    missing = [k for k in (*INPUT_KEYS, "action_mask") if k not in obs]
    if missing:
        raise ValueError(f"observation lacks {missing} (has {sorted(obs)})")
    keys = (*INPUT_KEYS, *(k for k in OPTIONAL_INPUT_KEYS if k in obs), "action_mask")
    return {k: torch.from_numpy(np.ascontiguousarray(obs[k], dtype=np.float32)) for k in keys}


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
