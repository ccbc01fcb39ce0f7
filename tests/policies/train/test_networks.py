"""The actor-critic network: shapes of both variants, the carried state, the config's checks."""

from __future__ import annotations

import pytest
import torch

from companion.core.observation import ObservationConfig, observation_layout
from policies.env import SearchEnv
from policies.networks import NetworkConfig, PolicyNet, count_parameters, obs_to_tensors

LAYOUT = observation_layout(ObservationConfig(), n_actions=80, n_vertices=20)


def _batch(b: int) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(0)
    return {"maps": torch.rand(b, 9, 16, 16, generator=g), "position": torch.rand(b, 2, generator=g),
            "previous_action": torch.zeros(b, 80), "vertex": torch.zeros(b, 20)}


@pytest.mark.parametrize(("core", "state_size"), [("ff", 0), ("gru", 128), ("lstm", 256), ("ff_gru", 128),
                                                   ("ff_lstm", 256)])
def test_output_shapes_of_every_variant(core: str, state_size: int) -> None:
    net = PolicyNet.for_layout(NetworkConfig(core=core), LAYOUT)
    state = net.initial_state(5)
    assert state.shape == (5, state_size) and not state.any()
    out = net.forward_obs(_batch(5), state)
    assert out.logits.shape == (5, 80) and out.valid_logits.shape == (5, 80)
    assert out.value.shape == (5,) and out.state.shape == (5, state_size)
    assert net.config.recurrent == (core != "ff")


def test_default_network_is_the_reference_size() -> None:
    """MLP 2304 -> 256 -> 128 -> 64 -> 64 plus small encoders and heads: ~0.7 M parameters."""
    n = count_parameters(PolicyNet.for_layout(NetworkConfig(core="gru"), LAYOUT))
    assert 600_000 < n < 900_000


def test_recurrent_state_carries_information_and_ff_ignores_it() -> None:
    x = _batch(2)
    gru = PolicyNet.for_layout(NetworkConfig(core="gru"), LAYOUT)
    s1 = gru.forward_obs(x, gru.initial_state(2)).state
    a = gru.forward_obs(x, gru.initial_state(2)).logits
    b = gru.forward_obs(x, s1).logits
    assert not torch.allclose(a, b), "the GRU's output must depend on its state"
    ff = PolicyNet.for_layout(NetworkConfig(core="ff"), LAYOUT)
    out = ff.forward_obs(x, ff.initial_state(2))
    assert out.state.shape == (2, 0)


def test_initial_policy_is_near_uniform() -> None:
    net = PolicyNet.for_layout(NetworkConfig(), LAYOUT)
    with torch.no_grad():
        probs = torch.softmax(net.forward_obs(_batch(4), net.initial_state(4)).logits, dim=1)
    assert float(probs.max()) < 2.0 / 80


def test_takes_the_environments_observation() -> None:
    env = SearchEnv()
    obs, _ = env.reset(seed=3)
    net = PolicyNet.for_layout(NetworkConfig(core="lstm"), env.layout)
    x = obs_to_tensors({k: v[None] for k, v in obs.items()})
    out = net.forward_obs(x, net.initial_state(1))
    assert out.logits.shape == (1, env.layout.n_actions)
    assert torch.equal(x["action_mask"][0].bool(), torch.from_numpy(env.action_masks()))


def test_obs_to_tensors_names_missing_keys() -> None:
    with pytest.raises(ValueError, match="vertex"):
        obs_to_tensors({"maps": torch.zeros(1).numpy(), "position": torch.zeros(1).numpy()})


@pytest.mark.parametrize(("data", "match"), [
    ({"core": "transformer"}, "core: must be one of 'ff'"),
    ({"map_hidden": []}, "map_hidden"),
    ({"map_hidden": [64, 0]}, "map_hidden"),
    ({"core_size": 0}, "core_size"),
    ({"aux_hiden": 3}, "aux_hiden"),
])
def test_config_rejects_bad_values_naming_the_key(data: dict[str, object], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        NetworkConfig.from_dict(data)


def test_config_round_trips() -> None:
    c = NetworkConfig(core="lstm", map_hidden=(32, 16), aux_hidden=8, core_size=24)
    assert NetworkConfig.from_dict(c.to_dict()) == c
    assert c.state_size == 48
