"""The losses against hand-computed values, masked sampling, and the direction of the gradients."""

from __future__ import annotations

import math

import pytest
import torch

from policies.losses import (
    LossConfig,
    a3c_loss,
    gae,
    greedy_actions,
    lambda_returns,
    masked_entropy,
    masked_logits,
    sample_actions,
    step_discounts,
    valid_loss,
)

# One environment, 3 steps; the episode ends (terminated) at step 1, a new one runs at step 2.
R = torch.tensor([[1.0], [2.0], [3.0]])
V = torch.tensor([[0.5], [1.0], [2.0]])
NV = torch.tensor([[1.0], [0.0], [4.0]])  # V(s1), 0 after termination, the bootstrap V(s3)
END = torch.tensor([[False], [True], [False]])


def test_lambda_returns_by_hand() -> None:
    g, lam = 0.9, 0.8
    g2 = 3.0 + g * 4.0  # last step: bootstrap
    g1 = 2.0 + g * 0.0  # terminated: no continuation
    g0 = 1.0 + g * ((1 - lam) * 1.0 + lam * g1)
    out = lambda_returns(R, NV, END, g, lam)
    assert torch.allclose(out[:, 0], torch.tensor([g0, g1, g2]))


def test_lambda_one_is_the_discounted_return_and_zero_is_td0() -> None:
    r, nv, end = torch.ones(4, 1), torch.full((4, 1), 2.0), torch.zeros(4, 1, dtype=torch.bool)
    mc = lambda_returns(r, nv, end, 0.5, 1.0)[0, 0]
    assert math.isclose(float(mc), 1 + 0.5 + 0.25 + 0.125 + 0.0625 * 2.0)
    td = lambda_returns(r, nv, end, 0.5, 0.0)[:, 0]
    assert torch.allclose(td, torch.full((4,), 2.0))


def test_gae_by_hand() -> None:
    g, lam = 0.9, 0.8
    d = [1.0 + g * 1.0 - 0.5, 2.0 + g * 0.0 - 1.0, 3.0 + g * 4.0 - 2.0]
    a2 = d[2]
    a1 = d[1]  # the episode ended: the recursion is cut
    a0 = d[0] + g * lam * a1
    assert torch.allclose(gae(R, V, NV, END, g, lam)[:, 0], torch.tensor([a0, a1, a2]))


def test_lambda_return_minus_value_is_gae() -> None:
    """With next_value_t = V(s_{t+1}) and one lambda, G^lambda_t - V(s_t) = A^GAE_t."""
    torch.manual_seed(0)
    T, N = 7, 3
    values = torch.randn(T + 1, N)
    rewards = torch.randn(T, N)
    ends = torch.zeros(T, N, dtype=torch.bool)
    nv = values[1:].clone()
    ends[3, 1] = True
    nv[3, 1] = 0.0
    G = lambda_returns(rewards, nv, ends, 0.9, 0.7)
    A = gae(rewards, values[:-1], nv, ends, 0.9, 0.7)
    assert torch.allclose(G - values[:-1], A, atol=1e-6)


def test_masked_sampling_never_picks_an_invalid_action() -> None:
    g = torch.Generator().manual_seed(0)
    logits = torch.randn(64, 80, generator=g) * 5.0
    mask = torch.rand(64, 80, generator=g) < 0.1
    mask[:, 7] = True
    logits[:, ~mask[0]] += 50.0  # invalid actions are the most attractive ones
    for _ in range(50):
        a = sample_actions(logits, mask, g)
        assert bool(mask[torch.arange(64), a].all())
    assert bool(mask[torch.arange(64), greedy_actions(logits, mask)].all())


def test_masking_a_row_without_valid_action_is_an_error() -> None:
    mask = torch.ones(2, 4, dtype=torch.bool)
    mask[1] = False
    with pytest.raises(ValueError, match="no valid action"):
        masked_logits(torch.zeros(2, 4), mask)
    with pytest.raises(ValueError, match="shape"):
        masked_logits(torch.zeros(2, 5), mask)


def test_masked_entropy_counts_valid_actions_only() -> None:
    mask = torch.tensor([[True, True, False, False], [True, False, False, False]])
    h = masked_entropy(torch.zeros(2, 4), mask)
    assert torch.allclose(h, torch.tensor([math.log(2.0), 0.0]))


def test_valid_loss_by_hand() -> None:
    x = torch.tensor([[0.0, 2.0]])
    y = torch.tensor([[True, False]])
    sig = 1 / (1 + math.exp(-2.0))
    want = -(0.001 * math.log(0.5) + 0.1 * math.log(1 - sig))
    assert math.isclose(float(valid_loss(x, y, 0.1, 0.001)), want, rel_tol=1e-6)


def _loss_inputs(advantage_sign: float) -> dict[str, torch.Tensor]:
    T, N, A = 1, 1, 3
    return {"logits": torch.zeros(T, N, A, requires_grad=True),
            "valid_logits": torch.zeros(T, N, A, requires_grad=True),
            "values": torch.zeros(T, N, requires_grad=True), "masks": torch.tensor([[[True, True, False]]]),
            "actions": torch.tensor([[1]]), "rewards": torch.tensor([[advantage_sign]]),
            "next_values": torch.zeros(T, N), "ends": torch.tensor([[True]])}


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_gradients_push_the_right_way(sign: float) -> None:
    """A positive advantage raises the taken action's logit (a negative one lowers it); the critic
    moves toward the return; the valid head moves toward the mask."""
    x = _loss_inputs(sign)
    terms = a3c_loss(LossConfig(entropy_coef=0.0), **x)
    terms.total.backward()
    step = -x["logits"].grad[0, 0]  # gradient descent direction
    assert float(step[1]) * sign > 0
    assert float(-x["values"].grad[0, 0]) * sign > 0
    vstep = -x["valid_logits"].grad[0, 0]
    assert float(vstep[0]) > 0 and float(vstep[2]) < 0
    assert float(x["logits"].grad[0, 0, 2]) == 0.0  # an invalid action's logit gets no gradient


def test_entropy_bonus_flattens_the_policy() -> None:
    x = _loss_inputs(0.0)
    with torch.no_grad():
        x["logits"][0, 0, 0] = 2.0
    terms = a3c_loss(LossConfig(entropy_coef=1.0, value_coef=0.0), **x)
    terms.total.backward()
    assert float(x["logits"].grad[0, 0, 0]) > 0  # descent lowers the dominant logit


@pytest.mark.parametrize(("data", "match"), [
    ({"gamma": 1.5}, "gamma"), ({"value_lambda": -0.1}, "value_lambda"),
    ({"entropy_coef": -1.0}, "entropy_coef"), ({"gama": 0.9}, "gama"),
    ({"discount_energy_j": 0.0}, "discount_energy_j"), ({"discount_energy_j": "900"}, "discount_energy_j"),
])
def test_loss_config_rejects_bad_values(data: dict[str, float], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        LossConfig.from_dict(data)


def test_shapes_are_checked() -> None:
    with pytest.raises(ValueError, match=r"\(T, N\)"):
        lambda_returns(torch.zeros(3, 2), torch.zeros(3, 1), torch.zeros(3, 2), 0.9, 0.8)


def test_energy_discount_by_hand() -> None:
    """gamma per E joules: a step of 2E joules discounts by gamma**2, one of 0 J not at all."""
    cfg = LossConfig(gamma=0.9, discount_energy_j=500.0)
    energy = torch.tensor([[1000.0], [250.0], [0.0]])
    g = step_discounts(cfg, energy, R)
    assert torch.allclose(g[:, 0], torch.tensor([0.81, 0.9**0.5, 1.0]))
    lam = 0.8
    g2 = 3.0 + 1.0 * 4.0
    g1 = 2.0 + 0.9**0.5 * 0.0
    g0 = 1.0 + 0.81 * ((1 - lam) * 1.0 + lam * g1)
    assert torch.allclose(lambda_returns(R, NV, END, g, lam)[:, 0], torch.tensor([g0, g1, g2]))
    d = [1.0 + 0.81 * 1.0 - 0.5, 2.0 - 1.0, 3.0 + 4.0 - 2.0]
    want = torch.tensor([d[0] + 0.81 * lam * d[1], d[1], d[2]])
    assert torch.allclose(gae(R, V, NV, END, g, lam)[:, 0], want)


def test_energy_discount_of_e_joules_per_step_is_the_per_decision_loss() -> None:
    x = _loss_inputs(1.0)
    x["next_values"] = torch.tensor([[0.7]])
    x["ends"] = torch.tensor([[False]])
    per_decision = a3c_loss(LossConfig(gamma=0.8), **x)
    per_joule = LossConfig(gamma=0.8, discount_energy_j=900.0)
    same = a3c_loss(per_joule, **x, energy_j=torch.tensor([[900.0]]))
    assert torch.allclose(per_decision.total, same.total)
    longer = a3c_loss(per_joule, **x, energy_j=torch.tensor([[1800.0]]))
    assert not torch.allclose(per_decision.total, longer.total)


def test_energy_discount_needs_sane_energies() -> None:
    cfg = LossConfig(discount_energy_j=900.0)
    x = _loss_inputs(1.0)
    with pytest.raises(ValueError, match="energy_j"):
        a3c_loss(cfg, **x)
    with pytest.raises(ValueError, match="energy_j has shape"):
        a3c_loss(cfg, **x, energy_j=torch.zeros(2, 1))
    with pytest.raises(ValueError, match="finite and >= 0"):
        a3c_loss(cfg, **x, energy_j=torch.tensor([[-1.0]]))
    with pytest.raises(ValueError, match="per-step gamma"):
        gae(R, V, NV, END, torch.ones(2, 1), 0.8)
