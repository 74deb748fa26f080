"""The search network shared by every learning backend: plain PyTorch, no SB3 or RLlib.

:class:`SearchFeatures` turns one batch of our observation dict (as tensors) into a feature
vector; :class:`SearchActorCritic` adds the policy (logits) and value heads on top of it.
SB3 wraps :class:`SearchFeatures` as a ``BaseFeaturesExtractor``
(:mod:`agents.sb3_features`); an RLlib ``RLModule`` can hold the same module. Both are built
from :class:`NetworkSettings`, a small frozen dataclass of hyper-parameters that a model
card stores as JSON (``settings.to_dict()`` / ``NetworkSettings.from_dict(d)``).

What the network sees (N = batch; nx, ny = grid shape; C = nx * ny; flat label
N_g = ix + nx * iy, so ``reshape(ny, nx)`` gives rows from the south):

| key (``map_keys``)        | shape                    | meaning                                  |
|---------------------------|--------------------------|------------------------------------------|
| ``belief``                | (N, C)                   | probability of each cell                 |
| ``forecast`` (optional)   | (N, C) or (N, k, C)      | more map channels, e.g. the belief k     |
|                           |                          | steps ahead under no detection           |
| ``position``              | (N, 2) or (N, K, 2)      | normalised cell centre (x, y) in [0, 1]; |
|                           |                          | team env: every sonar, the observer first|
| every other key           | (N, d) or (N, ...)       | flattened as a vector (``time`` (N, 1),  |
|                           |                          | time left, ...)                          |

Inside (all tensor ops, batched; no Python loop over the batch):

1. Map channels: every map key reshaped to (N, c, ny, nx) and stacked to (N, M, ny, nx), then
   values below 1e-30 set to 0 (float32 denormals are slow on a CPU), then
   transformed (``transform``): ``"log1p"`` = log(1 + C p) (a uniform belief is log 2; a
   sharp peak does not swamp the rest), ``"cells"`` = C p, ``"linear"`` = p.
2. The observer's cell (ix, iy) from its position (the first row in the team env).
3. **Local view**: a ``crop`` x ``crop`` window of the maps centred on the observer's cell,
   zero outside the grid, plus one channel that is 1 on the grid and 0 off it (so an edge
   is not mistaken for an empty sea): (N, M + 1, crop, crop). Encoded by a small CNN
   (``encoder="cnn"``: ``conv_channels`` 3x3 convolutions, the last with stride 2) or an MLP
   (``encoder="mlp"``) on the flattened window.
4. **Coarse global view**: the maps summed over blocks of ``coarse_pool`` x ``coarse_pool``
   cells (mass preserved under ``"cells"``; zero-padded to a multiple), plus the on-grid
   fraction of each block: (N, M + 1, cy, cx) with cy = ceil(ny / coarse_pool). With
   ``coarse_frame="agent"`` it is re-centred on the observer's block in a (2 cy - 1,
   2 cx - 1) window (the whole grid is in it wherever the observer is), zero outside; with
   ``"grid"`` it stays in the grid frame. Flattened. ``coarse_pool=0`` drops it.
5. **Vector**: the observer's position (2), the other sonars' offsets from it (2 (K - 1),
   team env) and every other key flattened.
6. Concatenated and passed through one Linear + ReLU to ``features_dim``.

**Dihedral invariance** (``symmetries="dihedral"``, square grids and the 9 moves): the
network sees each observation in the 8 frames of the square grid's symmetries
(:mod:`agents.symmetry`: maps, positions and displacements transformed), stacked on the
batch axis; the heads run on every frame, and :class:`ViewMean` averages them: the logits
as the mean log-softmax of each frame's moves mapped back to the observation's own frame,
the value as the mean. So a move in a state is, by construction, the transformed move in
the transformed state (group averaging). It costs 8 forward passes; the parameters are
those of one frame, and ``set_symmetrise(net, False)`` runs the single frame (behaviour
cloning fits it that way, each minibatch under a random symmetry).

:class:`SearchActorCritic` (used for export and safe loading, :mod:`agents.ppo`): the
features, then ``pi_hidden`` Linear + activation layers and a Linear to ``n_actions`` logits;
``vf_hidden`` and a Linear to 1 for the value. Its parameter names follow SB3's
``ActorCriticPolicy`` (``features_extractor.net.*``, ``mlp_extractor.policy_net.*``,
``mlp_extractor.value_net.*``, ``action_net.*``, ``value_net.*``), so an SB3 policy's state
dict loads into it as is.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

__all__ = [
    "NetworkSettings",
    "SearchActorCritic",
    "SearchFeatures",
    "ViewMean",
    "from_sb3_state_dict",
    "own_cell",
    "set_symmetrise",
]

TRANSFORMS = ("log1p", "cells", "linear")
TINY = 1e-30
ENCODERS = ("cnn", "mlp")
FRAMES = ("agent", "grid")
ACTIVATIONS = {"tanh": nn.Tanh, "relu": nn.ReLU}
SYMMETRIES = ("none", "dihedral")


@dataclass(frozen=True)
class NetworkSettings:
    """Hyper-parameters of :class:`SearchFeatures` (and of the heads of
    :class:`SearchActorCritic`); JSON-able, stored in a policy's model card.

    Build one from an observation space with :meth:`from_space` (it reads the grid shape, the
    map keys and their channels, the number of sonars and the vector keys).
    """

    nx: int
    """Grid cells east (x)."""
    ny: int
    """Grid cells north (y)."""
    map_keys: tuple[str, ...] = ("belief",)
    """Observation keys that are maps over the grid (flat (C,) or (k, C))."""
    map_channels: tuple[int, ...] = (1,)
    """Channels of each map key (1 for (C,), k for (k, C))."""
    vector_keys: tuple[str, ...] = ("time",)
    """Other observation keys, flattened into the vector part (``position`` excluded)."""
    vector_dims: tuple[int, ...] = (1,)
    """Flattened size of each vector key."""
    n_positions: int = 1
    """Rows of ``position``: 1 for (N, 2), K for the team env's (N, K, 2)."""
    transform: str = "log1p"
    """Map transform: ``"log1p"`` log(1 + C p), ``"cells"`` C p, ``"linear"`` p."""
    crop: int = 11
    """Side of the agent-centred window, in cells (odd)."""
    encoder: str = "mlp"
    """Local-view encoder: ``"mlp"`` (3x faster to train on a CPU) or ``"cnn"``."""
    conv_channels: tuple[int, ...] = (16, 32)
    """``encoder="cnn"``: output channels of each 3x3 convolution (the last has stride 2)."""
    local_hidden: int = 128
    """``encoder="mlp"``: width of the one hidden layer on the flattened window."""
    coarse_pool: int = 4
    """Pooling factor of the global view: cells of coarse_pool x coarse_pool grid cells
    (0: no global view)."""
    coarse_frame: str = "agent"
    """``"agent"``: the global view re-centred on the observer; ``"grid"``: the plain grid."""
    features_dim: int = 128
    """Size of the feature vector."""
    pi_hidden: tuple[int, ...] = (64,)
    """:class:`SearchActorCritic`: hidden widths of the policy head."""
    vf_hidden: tuple[int, ...] = (64,)
    """:class:`SearchActorCritic`: hidden widths of the value head."""
    activation: str = "tanh"
    """Activation of the heads (``"tanh"``, SB3's default, or ``"relu"``)."""
    n_actions: int = 9
    """:class:`SearchActorCritic`: number of discrete actions."""
    symmetries: str = "none"
    """``"dihedral"``: invariant under the square grid's 8 symmetries by averaging over
    them (module docstring; square grid, 9 moves); ``"none"``: one frame."""
    extra: dict[str, Any] = field(default_factory=dict, compare=False, hash=False)
    """Free-form notes kept in the model card (never read by the network)."""

    def __post_init__(self) -> None:
        def check(name: str, ok: bool, allowed: str) -> None:
            if not ok:
                raise ValueError(f"{name}={getattr(self, name)!r}: expected {allowed}")

        check("nx", self.nx >= 1, "an integer >= 1")
        check("ny", self.ny >= 1, "an integer >= 1")
        check("map_keys", len(self.map_keys) >= 1 and len(self.map_keys) == len(
            self.map_channels), "one or more keys, as many as map_channels")
        check("vector_keys", len(self.vector_keys) == len(self.vector_dims),
              "as many keys as vector_dims")
        check("n_positions", self.n_positions >= 1, "an integer >= 1")
        check("transform", self.transform in TRANSFORMS, f"one of {TRANSFORMS}")
        check("crop", self.crop >= 1 and self.crop % 2 == 1, "an odd integer >= 1")
        check("encoder", self.encoder in ENCODERS, f"one of {ENCODERS}")
        check("conv_channels", len(self.conv_channels) >= 1, "at least one layer")
        check("coarse_pool", self.coarse_pool >= 0, "an integer >= 0")
        check("coarse_frame", self.coarse_frame in FRAMES, f"one of {FRAMES}")
        check("features_dim", self.features_dim >= 1, "an integer >= 1")
        check("activation", self.activation in ACTIVATIONS, f"one of {sorted(ACTIVATIONS)}")
        check("n_actions", self.n_actions >= 1, "an integer >= 1")
        check("symmetries", self.symmetries in SYMMETRIES, f"one of {SYMMETRIES}")
        if self.symmetries == "dihedral":
            from .symmetry import KNOWN_KEYS

            check("nx", self.nx == self.ny, f"a square grid for symmetries='dihedral' "
                  f"(ny={self.ny})")
            check("n_actions", self.n_actions == 9, "the 9 moves for symmetries='dihedral'")
            unknown = sorted(set(self.map_keys + self.vector_keys) - set(KNOWN_KEYS))
            if unknown:
                raise ValueError(f"symmetries='dihedral': observation keys {unknown} have no "
                                 f"known symmetry (known: {KNOWN_KEYS})")

    # ------------------------------------------------------------------ (de)serialise
    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (tuples as lists)."""
        out = dataclasses.asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in out.items()}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> NetworkSettings:
        """The settings of a model card; unknown keys raise ValueError (naming them)."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ValueError(f"unknown network settings {unknown}; known: {sorted(names)}")
        kw = {}
        for f in dataclasses.fields(cls):
            if f.name in d:
                v = d[f.name]
                kw[f.name] = tuple(v) if isinstance(v, list) else v
        return cls(**kw)

    @classmethod
    def from_space(cls, observation_space, n_actions: int | None = None,
                   **overrides: Any) -> NetworkSettings:
        """Settings for a Gymnasium ``Dict`` observation space of our envs: map keys are
        ``belief`` and any key whose last axis has the belief's size (``forecast``); the grid
        shape is read from ``overrides`` (``nx``, ``ny``) or taken square."""
        spaces = observation_space.spaces
        n_cells = int(spaces["belief"].shape[-1])
        nx = overrides.pop("nx", None)
        ny = overrides.pop("ny", None)
        if nx is None or ny is None:
            side = int(round(math.sqrt(n_cells)))
            if side * side != n_cells:
                raise ValueError(f"belief of {n_cells} cells is not square: pass nx= and ny=")
            nx = nx or side
            ny = ny or n_cells // nx
        map_keys, map_channels, vector_keys, vector_dims = [], [], [], []
        for key in sorted(spaces, key=lambda k: (k != "belief", k)):
            shape = spaces[key].shape
            if key == "position":
                continue
            if shape[-1] == n_cells and len(shape) in (1, 2):
                map_keys.append(key)
                map_channels.append(1 if len(shape) == 1 else int(shape[0]))
            else:
                vector_keys.append(key)
                vector_dims.append(int(math.prod(shape)))
        pos = spaces["position"].shape
        kw: dict[str, Any] = dict(
            nx=int(nx), ny=int(ny), map_keys=tuple(map_keys), map_channels=tuple(map_channels),
            vector_keys=tuple(vector_keys), vector_dims=tuple(vector_dims),
            n_positions=1 if len(pos) == 1 else int(pos[0]),
        )
        if n_actions is not None:
            kw["n_actions"] = int(n_actions)
        kw.update(overrides)
        return cls(**kw)

    @property
    def n_map_channels(self) -> int:
        return int(sum(self.map_channels))


def own_cell(position: torch.Tensor, nx: int, ny: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(ix, iy) int64 (N,) cell of the observer from ``position`` (N, 2) or (N, K, 2)
    (normalised cell centres; the observer is row 0)."""
    pos = position[:, 0] if position.dim() == 3 else position
    ix = torch.clamp((pos[:, 0] * nx).floor().long(), 0, nx - 1)
    iy = torch.clamp((pos[:, 1] * ny).floor().long(), 0, ny - 1)
    return ix, iy


def _window(maps: torch.Tensor, ix: torch.Tensor, iy: torch.Tensor, hx: int, hy: int):
    """(N, M, 2 hy + 1, 2 hx + 1) windows of ``maps`` (N, M, ny, nx) centred on (ix, iy),
    zero outside the grid, and the (N, 1, h, w) float mask of the cells on the grid: one
    gather of clamped indices (no padded copy of the maps)."""
    n, m, ny, nx = maps.shape
    rows = iy[:, None] + torch.arange(-hy, hy + 1, device=maps.device)  # (N, h)
    cols = ix[:, None] + torch.arange(-hx, hx + 1, device=maps.device)  # (N, w)
    valid = ((rows >= 0) & (rows < ny))[:, :, None] & ((cols >= 0) & (cols < nx))[:, None, :]
    flat = rows.clamp(0, ny - 1)[:, :, None] * nx + cols.clamp(0, nx - 1)[:, None, :]
    flat = flat.reshape(n, 1, -1).expand(n, m, -1)
    out = torch.gather(maps.reshape(n, m, -1), 2, flat).reshape(n, m, 2 * hy + 1, 2 * hx + 1)
    valid = valid[:, None].to(maps.dtype)
    return out * valid, valid


class SearchFeatures(nn.Module):
    """Observation dict (tensors, see the module docstring) -> (N, ``features_dim``)."""

    def __init__(self, settings: NetworkSettings) -> None:
        super().__init__()
        s = self.settings = settings
        m = s.n_map_channels + 1  # + the on-grid channel
        self.register_buffer("ones", torch.ones(1, 1, s.ny, s.nx), persistent=False)
        if s.encoder == "cnn":
            layers: list[nn.Module] = []
            c_in = m
            for i, c_out in enumerate(s.conv_channels):
                last = i == len(s.conv_channels) - 1
                layers += [nn.Conv2d(c_in, c_out, 3, stride=2 if last else 1, padding=1),
                           nn.ReLU()]
                c_in = c_out
            layers.append(nn.Flatten())
            self.local = nn.Sequential(*layers)
        else:
            self.local = nn.Sequential(
                nn.Flatten(), nn.Linear(m * s.crop * s.crop, s.local_hidden), nn.ReLU()
            )
        with torch.no_grad():
            n_local = self.local(torch.zeros(1, m, s.crop, s.crop)).shape[1]
        cy, cx = (-(-s.ny // s.coarse_pool), -(-s.nx // s.coarse_pool)) if s.coarse_pool \
            else (0, 0)
        if s.coarse_frame == "agent":
            cy, cx = max(2 * cy - 1, 0), max(2 * cx - 1, 0)
        n_coarse = m * cy * cx
        n_vector = 2 + 2 * (s.n_positions - 1) + sum(s.vector_dims)
        self.head = nn.Sequential(nn.Linear(n_local + n_coarse + n_vector, s.features_dim),
                                  nn.ReLU())
        self.features_dim = s.features_dim
        self.views = _views(s)
        self.symmetrise = bool(self.views)
        """Run every frame of :attr:`views` (the batch grows V-fold, frame-major)."""

    def maps(self, obs: Mapping[str, torch.Tensor]) -> torch.Tensor:
        """(N, M, ny, nx) transformed map channels."""
        s = self.settings
        chans = []
        for key in s.map_keys:
            x = obs[key]
            n = x.shape[0]
            chans.append(x.reshape(n, -1, s.ny, s.nx))
        x = torch.cat(chans, dim=1) if len(chans) > 1 else chans[0]
        # Probabilities below TINY are zero here: the belief holds float32 denormals (far
        # tails of the prior), and arithmetic on denormals is ~40x slower on a CPU.
        x = torch.where(x > TINY, x, 0.0)
        c = float(s.nx * s.ny)
        if s.transform == "log1p":
            return torch.log1p(x * c)
        if s.transform == "cells":
            return x * c
        return x

    def forward(self, obs: Mapping[str, torch.Tensor]) -> torch.Tensor:
        s = self.settings
        if self.symmetrise:
            frames = [g.tensors(obs) for g in self.views]
            obs = {k: torch.cat([f[k] for f in frames]) for k in obs}
        x = self.maps(obs)
        n = x.shape[0]
        position = obs["position"]
        ix, iy = own_cell(position, s.nx, s.ny)
        h = s.crop // 2
        local, valid = _window(x, ix, iy, h, h)
        parts = [self.local(torch.cat([local, valid], dim=1))]
        if s.coarse_pool:
            parts.append(self.coarse_view(x, ix, iy).flatten(1))
        if position.dim() == 3:
            own = position[:, 0]
            parts += [own, (position[:, 1:] - own[:, None]).flatten(1)]
        else:
            parts.append(position)
        for key in s.vector_keys:
            parts.append(obs[key].reshape(n, -1))
        return self.head(torch.cat(parts, dim=1))

    def coarse_view(self, x: torch.Tensor, ix: torch.Tensor, iy: torch.Tensor) -> torch.Tensor:
        """(N, M + 1, cy', cx') pooled maps (sums over the pooled cells) and the fraction of
        each pooled cell on the grid; ``"agent"`` frame: re-centred on the observer's pooled
        cell in a (2 cy - 1, 2 cx - 1) window, zero outside."""
        s = self.settings
        k = s.coarse_pool
        n = x.shape[0]
        py, px = -s.ny % k, -s.nx % k
        ones = self.ones.expand(n, 1, s.ny, s.nx)
        g = torch.cat([x, ones], dim=1)
        if py or px:
            g = F.pad(g, (0, px, 0, py))
        g = F.avg_pool2d(g, k)
        g = torch.cat([g[:, :-1] * float(k * k), g[:, -1:]], dim=1)
        if s.coarse_frame == "grid":
            return g
        cy, cx = g.shape[-2:]
        w, _ = _window(g, ix // k, iy // k, cx - 1, cy - 1)
        return w

def _views(s: NetworkSettings) -> list:
    """The frames a network of settings ``s`` averages over (none: [])."""
    if s.symmetries == "none":
        return []
    from .symmetry import dihedral

    return dihedral(s.nx * s.ny)


class ViewMean(nn.Linear):
    """A Linear head on the V frames of each of N samples ((V N, in), frame-major, as
    :class:`SearchFeatures` stacks them) -> (N, out), averaged over the frames: with
    ``moves`` (V, out), the action of frame v that is action a in the sample's own frame,
    the mean log-softmax of the logits mapped back (the policy head); without, the plain
    mean (the value head). With ``symmetrise`` off, a plain Linear on one frame."""

    def __init__(self, n_in: int, n_out: int, moves: torch.Tensor | None, views: int) -> None:
        super().__init__(n_in, n_out)
        self.views = views
        self.symmetrise = True
        self.register_buffer("moves", moves, persistent=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = super().forward(x)
        if not self.symmetrise:
            return y
        y = y.reshape(self.views, -1, y.shape[-1])
        if self.moves is not None:
            y = torch.gather(torch.log_softmax(y, -1), 2,
                             self.moves[:, None, :].expand(-1, y.shape[1], -1))
        return y.mean(0)


def symmetric_heads(s: NetworkSettings, action_net: nn.Linear,
                    value_net: nn.Linear) -> tuple[nn.Linear, nn.Linear]:
    """The policy and value heads for settings ``s``: unchanged for ``symmetries="none"``,
    else :class:`ViewMean` heads with the same parameters."""
    views = _views(s)
    if not views:
        return action_net, value_net
    moves = torch.as_tensor(np.stack([g.move for g in views]))
    out = []
    for head, m in ((action_net, moves), (value_net, None)):
        new = ViewMean(head.in_features, head.out_features, m, len(views))
        new.load_state_dict(head.state_dict())
        out.append(new)
    return out[0], out[1]


def set_symmetrise(module: nn.Module, on: bool) -> None:
    """Run a dihedral network (its :class:`SearchFeatures` and :class:`ViewMean` heads,
    anywhere inside ``module``) on all 8 frames (``on``) or on the single one; no effect
    on a network without symmetries."""
    for m in module.modules():
        if isinstance(m, SearchFeatures):
            m.symmetrise = bool(on and m.views)
        elif isinstance(m, ViewMean):
            m.symmetrise = bool(on)


def _mlp(n_in: int, widths: tuple[int, ...], activation: str) -> nn.Sequential:
    layers: list[nn.Module] = []
    for w in widths:
        layers += [nn.Linear(n_in, w), ACTIVATIONS[activation]()]
        n_in = w
    return nn.Sequential(*layers)


class _Holder(nn.Module):
    """Holds the features as ``.net`` (the layout of :mod:`agents.sb3_features`)."""

    def __init__(self, net: SearchFeatures) -> None:
        super().__init__()
        self.net = net

    def forward(self, obs: Mapping[str, torch.Tensor]) -> torch.Tensor:
        return self.net(obs)


class _Heads(nn.Module):
    """SB3's ``MlpExtractor`` layout (``policy_net``, ``value_net``), for its parameter names."""

    def __init__(self, n_in: int, s: NetworkSettings) -> None:
        super().__init__()
        self.policy_net = _mlp(n_in, s.pi_hidden, s.activation)
        self.value_net = _mlp(n_in, s.vf_hidden, s.activation)


class SearchActorCritic(nn.Module):
    """:class:`SearchFeatures` with the policy and value heads: ``forward(obs) -> (logits
    (N, n_actions), value (N,))``; :meth:`act` is the deterministic (argmax) action under an
    optional (N, n_actions) bool mask of allowed actions."""

    def __init__(self, settings: NetworkSettings) -> None:
        super().__init__()
        s = self.settings = settings
        self.features_extractor = _Holder(SearchFeatures(s))  # SB3's "features_extractor.net"
        self.mlp_extractor = _Heads(s.features_dim, s)
        self.action_net, self.value_net = symmetric_heads(
            s, nn.Linear(s.pi_hidden[-1] if s.pi_hidden else s.features_dim, s.n_actions),
            nn.Linear(s.vf_hidden[-1] if s.vf_hidden else s.features_dim, 1))

    def forward(self, obs: Mapping[str, torch.Tensor]):
        f = self.features_extractor(obs)
        logits = self.action_net(self.mlp_extractor.policy_net(f))
        value = self.value_net(self.mlp_extractor.value_net(f))[:, 0]
        return logits, value

    def logits(self, obs: Mapping[str, torch.Tensor]) -> torch.Tensor:
        f = self.features_extractor(obs)
        return self.action_net(self.mlp_extractor.policy_net(f))

    @torch.no_grad()
    def act(self, obs: Mapping[str, torch.Tensor], mask: torch.Tensor | None = None):
        """(N,) int64 argmax actions (masked-out actions never chosen)."""
        logits = self.logits(obs)
        if mask is not None:
            logits = logits.masked_fill(~mask.bool(), float("-inf"))
        return logits.argmax(dim=1)


def from_sb3_state_dict(state: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """The parameters of :class:`SearchActorCritic` from an SB3 ``ActorCriticPolicy`` state
    dict of our extractor: SB3 also lists the shared extractor as ``pi_features_extractor``
    and ``vf_features_extractor``; those aliases are dropped (without a shared extractor the
    policy's one is kept: the value head is then not meaningful, acting is)."""
    out: dict[str, torch.Tensor] = {}
    shared = any(k.startswith("features_extractor.") for k in state)
    for k, v in state.items():
        if k.startswith("vf_features_extractor."):
            continue
        if k.startswith("pi_features_extractor."):
            if shared:
                continue
            k = k[len("pi_"):]
        out[k] = v
    return out
