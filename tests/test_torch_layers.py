"""EgoAttentionExtractor: the layout by field names, invariance to the vehicles' order, masking of absent vehicles."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3 import DQN

import sb3_adherence  # noqa: F401  (registers LaneChange-v0)
from sb3_adherence import AdherenceDQN, EgoAttentionExtractor
from sb3_adherence.envs.lane_change.kinematics import KEY_VEHICLE_NAMES, OBSERVATION_FIELDS
from sb3_adherence.torch_layers import observation_layout

pytestmark = pytest.mark.usefixtures("one_torch_thread")
N_FIELDS = len(OBSERVATION_FIELDS)


def box(size):
    return spaces.Box(-2.0, 2.0, shape=(size,), dtype=np.float32)


def extractor(size=N_FIELDS, **kwargs):
    th.manual_seed(0)
    return EgoAttentionExtractor(box(size), **kwargs)


@pytest.fixture(scope="module")
def observations():
    """Observations of LaneChange-v0 along random drives: real and virtual key vehicles, every lane."""
    env = gym.make("LaneChange-v0")
    rows = []
    for seed in range(3):
        observation, _ = env.reset(seed=seed)
        env.action_space.seed(seed)
        for _ in range(30):
            rows.append(observation)
            observation, _, terminated, truncated, _ = env.step(env.action_space.sample())
            if terminated or truncated:
                break
    return th.as_tensor(np.stack(rows))


def field(name):
    return OBSERVATION_FIELDS.index(name)


def vehicle_columns(name):
    return [field(f"{name}_{quantity}") for quantity in ("position", "speed", "lane")]


def test_the_layout_is_read_from_the_field_names():
    layout = observation_layout(N_FIELDS)
    assert layout.vehicles == tuple(tuple(vehicle_columns(name)) for name in KEY_VEHICLE_NAMES)
    assert layout.ego == (field("ego_position"), field("ego_speed"), field("ego_lane"))
    assert [OBSERVATION_FIELDS[i] for i in layout.context] == [
        "ego_position", "ego_speed", "ego_lane", "lateral_offset", "solid_zone_distance",
    ]  # fmt: skip
    # Fields a scenario appends after LaneChange-v0's are context.
    assert observation_layout(N_FIELDS + 3).context[-3:] == (N_FIELDS, N_FIELDS + 1, N_FIELDS + 2)


def test_the_output_does_not_depend_on_the_order_of_the_vehicles(observations):
    model = extractor()
    order = [3, 0, 4, 2, 1]
    columns = [column for row in order for column in vehicle_columns(KEY_VEHICLE_NAMES[row])]
    all_vehicle_columns = [column for name in KEY_VEHICLE_NAMES for column in vehicle_columns(name)]
    permuted = observations.clone()
    permuted[:, all_vehicle_columns] = observations[:, columns]
    assert not th.equal(permuted, observations)
    with th.no_grad():
        th.testing.assert_close(model(permuted), model(observations), atol=1e-5, rtol=1e-5)


def test_named_fields_in_another_order_give_the_same_features(observations):
    # The vehicles' fields moved after the context's, reversed (the context keeps its order: its embedding's input).
    vehicles = [column for name in KEY_VEHICLE_NAMES for column in vehicle_columns(name)]
    order = [i for i in range(N_FIELDS) if i not in vehicles] + vehicles[::-1]
    shuffled = extractor(observation_fields=[OBSERVATION_FIELDS[i] for i in order])
    with th.no_grad():
        th.testing.assert_close(shuffled(observations[:, order]), extractor()(observations), atol=1e-5, rtol=1e-5)


def test_virtual_vehicles_are_found_as_the_env_encodes_them(observations):
    _, absent = extractor().vehicles(observations)
    # Where the ego is in lane 0 there is no left lane: both left key vehicles are the paper's virtual vehicles.
    in_leftmost_lane = observations[:, field("ego_lane")] == 0
    assert in_leftmost_lane.any() and (~in_leftmost_lane).any()
    assert absent[in_leftmost_lane][:, [1, 2]].all()
    # Real vehicles are found too (the drives have traffic), and a virtual one sits at +-1 at the ego's speed.
    assert (~absent).any()
    positions = observations[:, [vehicle_columns(name)[0] for name in KEY_VEHICLE_NAMES]]
    assert th.equal(positions[absent].abs(), th.ones(int(absent.sum())))


def test_an_absent_vehicle_takes_no_part_and_a_present_one_does(observations):
    model = extractor()
    _, absent = model.vehicles(observations)
    sample = int(th.nonzero(absent[:, 1])[0, 0])  # a state without a left leader
    observation = observations[sample : sample + 1].clone()
    lane = vehicle_columns("left_leader")[2]
    other_lane = observation.clone()
    other_lane[0, lane] += 0.5  # still the virtual encoding (+-1, the ego's speed): still absent
    present = observation.clone()
    present[0, vehicle_columns("left_leader")[0]] = 0.5  # a real vehicle 50 m ahead
    with th.no_grad():
        th.testing.assert_close(model(other_lane), model(observation))
        assert not th.allclose(model(present), model(observation))


def test_masking_is_the_same_as_leaving_the_absent_vehicles_out(observations):
    model = extractor()
    with th.no_grad():
        entities, absent = model.vehicles(observations)
        for row in range(len(observations)):
            context = model.context_embedding(observations[row : row + 1, model.context_fields])
            present = model.vehicle_embedding(entities[row : row + 1][:, ~absent[row]])
            tokens = th.cat([context[:, None], present], dim=1)
            attended = model.attention[0](context, tokens, th.zeros(tokens.shape[:2], dtype=th.bool))
            th.testing.assert_close(model(observations[row : row + 1]), th.cat([attended, context], dim=1))


def test_appended_fields_are_context_that_changes_the_features(observations):
    model = extractor(N_FIELDS + 2, attention_layers=2)
    assert model.features_dim == 128
    extended = th.cat([observations, th.zeros(len(observations), 2)], dim=1)
    changed = extended.clone()
    changed[:, -1] = 1.0
    with th.no_grad():
        assert not th.allclose(model(changed), model(extended))
    assert th.equal(model.vehicles(changed)[1], model.vehicles(extended)[1])


@pytest.mark.parametrize(
    ("space", "kwargs", "message"),
    [
        (box(N_FIELDS - 1), {}, "observation_fields"),
        (spaces.Discrete(3), {}, "flat Box"),
        (box(4), {"observation_fields": ["ego_position", "ego_speed", "ego_lane", "leader_position"]}, "leader"),
        (box(3), {"observation_fields": ["ego_position", "ego_speed", "ego_lane"]}, "at least one key vehicle"),
        (box(N_FIELDS), {"observation_fields": OBSERVATION_FIELDS[:-1]}, "names 19 entries"),
        (box(N_FIELDS), {"observation_fields": [*OBSERVATION_FIELDS[:-1], "ego_lane"]}, "twice"),
        (box(N_FIELDS), {"embedding_size": 30, "n_heads": 4}, "multiple of n_heads"),
        (box(N_FIELDS), {"n_heads": 0}, "n_heads"),
    ],
)  # fmt: skip
def test_bad_arguments_are_refused_with_what_to_do(space, kwargs, message):
    with pytest.raises(ValueError, match=message):
        EgoAttentionExtractor(space, **kwargs)


@pytest.mark.parametrize("algorithm", [AdherenceDQN, DQN])
def test_the_learners_train_and_reload_with_it_through_policy_kwargs(algorithm, tmp_path):
    policy_kwargs = dict(features_extractor_class=EgoAttentionExtractor,
                         features_extractor_kwargs=dict(embedding_size=16, n_heads=2), net_arch=[16])  # fmt: skip
    model = algorithm("MlpPolicy", gym.make("LaneChange-v0"), policy_kwargs=policy_kwargs, learning_starts=20,
                      buffer_size=500, seed=0, device="cpu")  # fmt: skip
    before = [parameter.clone() for parameter in model.q_net.features_extractor.parameters()]
    model.learn(60)
    assert isinstance(model.q_net.features_extractor, EgoAttentionExtractor)
    after = list(model.q_net.features_extractor.parameters())
    assert any(not th.equal(b, a) for b, a in zip(before, after, strict=True))  # the TD loss reaches the attention
    observation, _ = gym.make("LaneChange-v0").reset(seed=5)
    model.save(tmp_path / "model")
    loaded = algorithm.load(tmp_path / "model", device="cpu")
    q = model.q_net(th.as_tensor(observation)[None])
    th.testing.assert_close(loaded.q_net(th.as_tensor(observation)[None]), q)
