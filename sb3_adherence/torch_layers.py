"""Features extractors for the lane-change observation: ego-attention, and the situation relative to the ego.

:class:`EgoAttentionExtractor` is the ego-attention network of Leurent & Mercat 2019 ("Social Attention for
Autonomous Decision-Making in Dense Traffic"; highway-env's rl-agents ``EgoAttentionNetwork``) as an SB3 features
extractor: the ego queries the surrounding vehicles, so its output does not depend on the order in which they are
listed, and a vehicle that is not there takes no part in it. Use it through ``policy_kwargs``::

    AdherenceDQN("MlpPolicy", env, policy_kwargs=dict(
        features_extractor_class=EgoAttentionExtractor,
        features_extractor_kwargs=dict(embedding_size=64, n_heads=2),
        net_arch=[64, 64],
    ))
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import torch as th
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, create_mlp
from torch import nn

from sb3_adherence.envs.lane_change.kinematics import KEY_VEHICLE_NAMES, OBSERVATION_FIELDS
from sb3_adherence.envs.lane_change.logic import lane_changes_to_destination, observation_fields

#: The ego's own fields: its entity features are taken relative to them.
EGO_POSITION, EGO_SPEED, EGO_LANE = "ego_position", "ego_speed", "ego_lane"
#: The quantities of each key vehicle, in the order of its fields' suffixes.
VEHICLE_QUANTITIES = ("position", "speed", "lane")
#: How close to the virtual vehicle's encoding a key vehicle must be to count as missing (observation units).
VIRTUAL_VEHICLE_TOLERANCE = 1e-6


@dataclass(frozen=True)
class ObservationLayout:
    """Where the ego, the key vehicles and the context are in a flat observation.

    :param vehicles: per key vehicle, the indices of its (position, speed, lane) fields
    :param ego: the indices of the ego's (position, speed, lane) fields
    :param context: the indices of every field that is not a key vehicle's (the ego's too): what the ego knows
    """

    vehicles: tuple[tuple[int, int, int], ...]
    ego: tuple[int, int, int]
    context: tuple[int, ...]


def observation_layout(size: int, observation_fields: Sequence[str] | None = None) -> ObservationLayout:
    """The layout of an observation of ``size`` entries named ``observation_fields``, found by the fields' names.

    A key vehicle's fields are ``<name>_position``, ``<name>_speed``, ``<name>_lane`` for a name of
    ``KEY_VEHICLE_NAMES``; every other field (the ego's, its lateral offset, the solid-zone distance and any field a
    scenario appends) is context.

    :param size: the observation's length
    :param observation_fields: the name of each entry; None: LaneChange-v0's ``OBSERVATION_FIELDS``, followed by
        unnamed context fields where the observation is longer (a scenario appends its fields after them)
    :return: the layout
    :raises ValueError: the names do not fit the observation, or a key vehicle or the ego lacks one of its fields
    """
    if observation_fields is None:
        if size < len(OBSERVATION_FIELDS):
            raise ValueError(
                f"observation_space: an observation of {size} entries is shorter than LaneChange-v0's "
                f"{len(OBSERVATION_FIELDS)} fields (OBSERVATION_FIELDS): pass features_extractor_kwargs="
                "dict(observation_fields=[...]) naming each entry."
            )
        fields = [*OBSERVATION_FIELDS, *(f"appended_{index}" for index in range(size - len(OBSERVATION_FIELDS)))]
    else:
        fields = list(observation_fields)
        if len(fields) != size:
            raise ValueError(
                f"observation_fields names {len(fields)} entries but the observation has {size}: name every entry."
            )
        if len(set(fields)) != len(fields):
            twice = sorted({name for name in fields if fields.count(name) > 1})
            raise ValueError(f"observation_fields names an entry twice: {twice}.")
    index = {name: position for position, name in enumerate(fields)}

    def indices(prefix: str) -> tuple[int, int, int] | None:
        names = [f"{prefix}_{quantity}" for quantity in VEHICLE_QUANTITIES]
        present = [name in index for name in names]
        if any(present) and not all(present):
            missing = [name for name, there in zip(names, present, strict=True) if not there]
            raise ValueError(f"observation_fields has some of {prefix}'s fields, not {missing}: name all of {names}.")
        return tuple(index[name] for name in names) if all(present) else None  # type: ignore[return-value]

    ego = indices("ego")
    vehicles = tuple(found for name in KEY_VEHICLE_NAMES if (found := indices(name)) is not None)
    if ego is None or not vehicles:
        raise ValueError(
            "observation_fields must name the ego's fields (ego_position, ego_speed, ego_lane) and those of at least "
            f"one key vehicle (<name>_position, <name>_speed, <name>_lane with a name of {KEY_VEHICLE_NAMES})."
        )
    in_vehicles = {position for vehicle in vehicles for position in vehicle}
    return ObservationLayout(vehicles, ego, tuple(p for p in range(size) if p not in in_vehicles))


def embedding(n_inputs: int, embedding_size: int, embedding_layers: int) -> nn.Sequential:
    """An MLP of ``embedding_layers`` ReLU layers of ``embedding_size`` (rl-agents' embeddings are such MLPs)."""
    return nn.Sequential(*create_mlp(n_inputs, embedding_size, [embedding_size] * (embedding_layers - 1),
                                     squash_output=False), nn.ReLU())  # fmt: skip


class EgoAttention(nn.Module):
    """One multi-head attention of the ego's token over the tokens of [ego, vehicles], absent vehicles left out.

    :param embedding_size: size of every token (a multiple of ``n_heads``)
    :param n_heads: attention heads
    """

    def __init__(self, embedding_size: int, n_heads: int) -> None:
        super().__init__()
        self.n_heads = n_heads
        # No biases on the projections, as in rl-agents' EgoAttention.
        self.query = nn.Linear(embedding_size, embedding_size, bias=False)
        self.key = nn.Linear(embedding_size, embedding_size, bias=False)
        self.value = nn.Linear(embedding_size, embedding_size, bias=False)
        self.combine = nn.Linear(embedding_size, embedding_size, bias=False)

    def forward(self, ego: th.Tensor, tokens: th.Tensor, absent: th.Tensor) -> th.Tensor:
        """The attended value of the ego.

        :param ego: (batch, embedding) the ego's token, the query
        :param tokens: (batch, tokens, embedding) the tokens attended to
        :param absent: (batch, tokens) True where a token takes no part (never all of a row)
        :return: (batch, embedding)
        """
        batch, n_tokens, size = tokens.shape
        per_head = size // self.n_heads
        query = self.query(ego).view(batch, self.n_heads, per_head)
        keys = self.key(tokens).view(batch, n_tokens, self.n_heads, per_head)
        values = self.value(tokens).view(batch, n_tokens, self.n_heads, per_head)
        scores = th.einsum("bhd,bthd->bht", query, keys) / math.sqrt(per_head)
        weights = th.softmax(scores.masked_fill(absent[:, None, :], -math.inf), dim=-1)
        return self.combine(th.einsum("bht,bthd->bhd", weights, values).reshape(batch, size))


class EgoAttentionExtractor(BaseFeaturesExtractor):
    """Ego-attention over the key vehicles of a flat lane-change observation (Leurent & Mercat 2019).

    The observation is split by its fields' names (:func:`observation_layout`):

    - each key vehicle is an entity of five features: its three fields (position relative to the ego, speed, lane)
      and its speed and lane relative to the ego's. Attention sees a set, not the slots, so where a vehicle is
      relative to the ego must be in its own features. One embedding serves every vehicle;
    - every other field (the ego's, the lateral offset, the solid-zone distance and any appended field, such as a
      destination) is the ego's context: embedded, it is the ego's token, which queries [ego, vehicles] (so that
      the context decides which vehicles matter).

    A key vehicle that is not there is the paper's virtual vehicle: at exactly one virtual distance ahead or behind
    (relative position +-1) at the ego's speed. It is masked out of the attention, as rl-agents masks by its
    presence flag; the ego's own token is never masked. With ``attention_layers`` > 1 the ego's token is updated by
    each attention (residual) and queries again. The features are the last attention's output concatenated with
    the context's embedding (``2 * embedding_size``); ``net_arch`` of ``policy_kwargs`` is the head on them.

    :param observation_space: a flat Box observation space
    :param embedding_size: size of the embeddings and of the attention (a multiple of ``n_heads``)
    :param n_heads: attention heads
    :param embedding_layers: ReLU layers of the context's and of the vehicles' embedding MLPs
    :param attention_layers: ego-attention layers, one after the other
    :param observation_fields: the name of each observation entry (None: LaneChange-v0's ``OBSERVATION_FIELDS``,
        then context fields where the observation is longer)
    :raises ValueError: naming the argument: a space that is not a flat Box, sizes that do not fit, or fields that do
        not name the ego and at least one key vehicle
    """

    def __init__(
        self,
        observation_space: spaces.Box,
        embedding_size: int = 64,
        n_heads: int = 2,
        embedding_layers: int = 2,
        attention_layers: int = 1,
        observation_fields: Sequence[str] | None = None,
    ) -> None:
        if not isinstance(observation_space, spaces.Box) or len(observation_space.shape) != 1:
            raise ValueError(
                f"observation_space: EgoAttentionExtractor reads a flat Box observation, got {observation_space}."
            )
        sizes = {"embedding_size": embedding_size, "n_heads": n_heads, "embedding_layers": embedding_layers,
                 "attention_layers": attention_layers}  # fmt: skip
        for name, value in sizes.items():
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}.")
        if embedding_size % n_heads:
            raise ValueError(f"embedding_size ({embedding_size}) must be a multiple of n_heads ({n_heads}).")
        super().__init__(observation_space, features_dim=2 * embedding_size)
        layout = observation_layout(observation_space.shape[0], observation_fields)
        self.register_buffer("vehicle_fields", th.tensor(layout.vehicles), persistent=False)
        self.register_buffer("ego_fields", th.tensor(layout.ego), persistent=False)
        self.register_buffer("context_fields", th.tensor(layout.context), persistent=False)
        self.context_embedding = embedding(len(layout.context), embedding_size, embedding_layers)
        self.vehicle_embedding = embedding(len(VEHICLE_QUANTITIES) + 2, embedding_size, embedding_layers)
        self.attention = nn.ModuleList(EgoAttention(embedding_size, n_heads) for _ in range(attention_layers))

    def vehicles(self, observations: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """The key vehicles' entity features (batch, vehicles, 5) and where they are absent (batch, vehicles)."""
        vehicles = observations[:, self.vehicle_fields]  # (batch, vehicles, [position, speed, lane])
        ego = observations[:, self.ego_fields]
        relative_speed = vehicles[..., 1] - ego[:, None, 1]
        relative_lane = vehicles[..., 2] - ego[:, None, 2]
        absent = ((vehicles[..., 0].abs() - 1.0).abs() < VIRTUAL_VEHICLE_TOLERANCE) & (
            relative_speed.abs() < VIRTUAL_VEHICLE_TOLERANCE
        )
        return th.cat([vehicles, relative_speed[..., None], relative_lane[..., None]], dim=-1), absent

    def forward(self, observations: th.Tensor) -> th.Tensor:
        """The features: (batch, 2 * embedding_size)."""
        entities, absent = self.vehicles(observations)
        context = self.context_embedding(observations[:, self.context_fields])
        tokens = th.cat([context[:, None, :], self.vehicle_embedding(entities)], dim=1)
        absent = th.cat([th.zeros_like(absent[:, :1]), absent], dim=1)  # the ego is always there
        ego = context
        for attention in self.attention[:-1]:
            ego = ego + attention(ego, tokens, absent)
        return th.cat([self.attention[-1](ego, tokens, absent), context], dim=1)


class SituationFeaturesExtractor(BaseFeaturesExtractor):
    """A LaneChangeSituations-v0 observation with its situation also said relative to the ego's lane.

    The observation gives the ego's lane, its destination and the stopped vehicle's lane as separate numbers; what
    advice depends on is how they compare (is the ego in a lane of its destination, is the stopped vehicle ahead in
    its own lane), which an MLP must learn as a non-linear function of them. Two features say it directly, after the
    observation's own entries: the lane changes still to make to reach the destination's nearest lane (signed,
    negative to the left) and the stopped vehicle's lane minus the ego's while it is ahead (2, off the range of any
    lane difference, where there is none), both divided by ``n_lanes - 1`` as the observation's lanes are. Use it
    through ``policy_kwargs`` (``features_extractor_class=SituationFeaturesExtractor``; ``net_arch`` is the MLP on
    the features).

    :param observation_space: LaneChangeSituations-v0's observation space (``situation_observation``)
    :param n_lanes: the freeway's lanes (config ``lanes_count``)
    :param right_turn_lanes: the right-turn lanes (config ``right_turn_lanes``)
    :raises ValueError: the space is not a flat Box of the situations' observation size
    """

    def __init__(self, observation_space: spaces.Box, n_lanes: int = 4, right_turn_lanes: int = 2) -> None:
        fields = observation_fields(True)
        if not isinstance(observation_space, spaces.Box) or observation_space.shape != (len(fields),):
            raise ValueError(
                f"observation_space: SituationFeaturesExtractor reads LaneChangeSituations-v0's flat observation of "
                f"{len(fields)} entries (situation_observation True), got {observation_space}."
            )
        if not 0 < right_turn_lanes < n_lanes:
            raise ValueError(f"right_turn_lanes ({right_turn_lanes}) must be in 1..n_lanes - 1 ({n_lanes - 1}).")
        super().__init__(observation_space, features_dim=len(fields) + 2)
        self.n_lanes, self.right_turn_lanes, self.lane_scale = n_lanes, right_turn_lanes, float(n_lanes - 1)
        self.lane, self.destination, self.blocked = (fields.index(name) for name in (
            EGO_LANE, "ego_destination", "blocked_lane"))  # fmt: skip

    def forward(self, observations: th.Tensor) -> th.Tensor:
        """The features: the observation, then the changes to the destination and the stopped vehicle's offset."""
        lane = th.round(observations[:, self.lane] * self.lane_scale)
        turns = (observations[:, self.destination] > 0.5).to(lane.dtype)
        changes = lane_changes_to_destination(lane, turns, self.n_lanes, self.right_turn_lanes)
        blocked = observations[:, self.blocked]
        offset = th.where(blocked >= 0, blocked - lane / self.lane_scale, th.full_like(blocked, 2.0))
        return th.cat([observations, (changes / self.lane_scale)[:, None], offset[:, None]], dim=1)

