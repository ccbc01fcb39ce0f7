"""The edge-conditioned action head: its action features match the search core's sensing rule, it
scores actions by what they do, and it exports and reloads like the index head."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from companion.configs import load_config
from companion.core.frames import GridSpec
from companion.core.observation import ObservationConfig, observation_layout
from companion.core.search import sample_cells
from policies.action_features import REACH_CELLS, STATIC_FEATURES, edge_geometry
from policies.env_config import EnvConfig
from policies.export import script_policy
from policies.networks import NetworkConfig, PolicyNet

TABLE = EnvConfig().edge_table()
LATTICE = TABLE.lattice
LAYOUT = observation_layout(ObservationConfig(), LATTICE.max_edges_per_vertex, LATTICE.n_vertices)
W, R = 16, 2


@pytest.fixture(scope="module")
def geometry():
    return edge_geometry(TABLE, W, R, 1.0)


def _sensed_window(edge: int) -> np.ndarray:
    """Cells of the 16 x 16 window that the footprint covers when `edge` is flown from the centre
    of cell (20, 20) of a large grid, by the search core's own sampling rule."""
    grid = GridSpec((40, 40), 1.0, (0.0, 0.0))
    flat, _ = sample_cells(TABLE, grid, np.array([edge]), np.array([[20.5, 20.5]]))
    centres = flat[0][flat[0] >= 0]
    out = np.zeros((W, W), dtype=bool)
    for cell in centres:
        r, c = divmod(int(cell), 40)
        for dr in range(-R, R + 1):
            for dc in range(-R, R + 1):
                wr, wc = r + dr - 20 + W // 2, c + dc - 20 + W // 2
                if 0 <= wr < W and 0 <= wc < W:
                    out[wr, wc] = True
    return out


def test_sweeps_are_the_cells_the_sensing_rule_covers(geometry) -> None:
    rng = np.random.default_rng(0)
    vertices = rng.integers(0, LATTICE.n_vertices, size=12)
    for v in vertices:
        edges = LATTICE.edges_from(int(v))
        for a in rng.choice(edges.size, size=min(5, edges.size), replace=False):
            got = geometry.sweep[v, a].reshape(W, W) > 0.5
            want = _sensed_window(int(edges[a]))
            np.testing.assert_array_equal(got, want, err_msg=f"vertex {v} action {a}")


def test_static_features_describe_the_edge_and_empty_slots_are_zero(geometry) -> None:
    actions = LATTICE.action_table
    exists = STATIC_FEATURES.index("exists")
    np.testing.assert_array_equal(geometry.static[..., exists] > 0.5, actions >= 0)
    assert not geometry.static[actions < 0].any() and not geometry.sweep[actions < 0].any()
    v, a = 0, 0
    e = int(actions[v, a])
    disp = TABLE.displacement_m[e] / 8.0
    np.testing.assert_allclose(geometry.static[v, a, 1:3], disp, rtol=1e-6)
    # every sweep contains the footprint around the start cell
    start = np.zeros((W, W), dtype=bool)
    start[W // 2 - R: W // 2 + R + 1, W // 2 - R: W // 2 + R + 1] = True
    assert np.all(geometry.sweep[actions >= 0].reshape(-1, W, W)[:, start] > 0.5)


def test_reach_is_the_block_around_the_cell_each_edge_ends_in(geometry) -> None:
    actions = LATTICE.action_table
    assert not geometry.reach[actions < 0].any()
    k = REACH_CELLS
    for v, a in np.argwhere(actions >= 0)[::97]:
        end = np.floor(W // 2 + 0.5 + TABLE.displacement_m[actions[v, a]]).astype(int)
        want = np.zeros((W + 2 * k, W + 2 * k), dtype=bool)
        want[end[0]: end[0] + 2 * k + 1, end[1]: end[1] + 2 * k + 1] = True  # padded by k
        np.testing.assert_array_equal(geometry.reach[v, a].reshape(W, W) > 0.5, want[k: k + W, k: k + W])


def test_bad_geometry_arguments_are_refused() -> None:
    with pytest.raises(ValueError, match="radius_cells"):
        edge_geometry(TABLE, W, -1, 1.0)
    with pytest.raises(ValueError, match="edge table"):
        PolicyNet.for_layout(NetworkConfig(action_head="edge"), LAYOUT)
    with pytest.raises(ValueError, match="action_head"):
        NetworkConfig(action_head="attention")
    no_coverage = observation_layout(ObservationConfig(channels=("belief", "obstacle")),
                                     LATTICE.max_edges_per_vertex, LATTICE.n_vertices)
    with pytest.raises(ValueError, match="coverage@1x"):
        PolicyNet.for_layout(NetworkConfig(action_head="edge"), no_coverage, TABLE)
    with pytest.raises(ValueError, match="edge_seen_features needs action_head 'edge'"):
        NetworkConfig(edge_seen_features=True)
    with pytest.raises(ValueError, match="edge_seen_features: must be true or false, got 'yes'"):
        load_config(NetworkConfig, {"action_head": "edge", "edge_seen_features": "yes"})


def _obs(vertex: int, seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    vert = torch.zeros(1, LATTICE.n_vertices)
    vert[0, vertex] = 1.0
    maps = torch.rand(1, 9, W, W, generator=g)
    maps[:, 1::3] = 0.0  # no obstacles
    maps[:, 2::3] = (maps[:, 2::3] > 0.5).float()  # coverage seen / unseen
    return {"maps": maps, "position": torch.rand(1, 2, generator=g),
            "previous_action": torch.zeros(1, LATTICE.max_edges_per_vertex), "vertex": vert}


def test_unseen_counts_follow_the_coverage_channel() -> None:
    torch.manual_seed(0)
    net = PolicyNet.for_layout(NetworkConfig(action_head="edge"), LAYOUT, TABLE)
    obs = _obs(0)
    feats = net.edge_head.action_features(obs["maps"], obs["vertex"])
    n_static = len(STATIC_FEATURES)
    unseen = (1.0 - obs["maps"][0, 2]).flatten()
    sweep = net.edge_head.sweep[0]
    np.testing.assert_allclose(feats[0, :, n_static].numpy(), (sweep @ unseen / 25.0).numpy(), rtol=1e-5)
    # covering the whole window leaves nothing unseen under any action
    obs["maps"][:, 2] = 1.0
    feats = net.edge_head.action_features(obs["maps"], obs["vertex"])
    assert float(feats[0, :, n_static].abs().max()) == 0.0


def test_seen_features_sum_the_uncertainty_of_seen_cells_under_each_sweep() -> None:
    net = PolicyNet.for_layout(NetworkConfig(action_head="edge", edge_seen_features=True), LAYOUT, TABLE)
    assert float(net.edge_head.seen_in.weight.detach().abs().max()) == 0.0, "starts as the head without them"
    obs = _obs(3, seed=4)
    got = net.edge_head.seen_features(obs["maps"], obs["vertex"])[0].numpy()
    b = obs["maps"][0, 0].numpy().astype(np.float64).ravel()
    seen = obs["maps"][0, 2].numpy().ravel() > 0
    h = -(b * np.log2(b) + (1 - b) * np.log2(1 - b)) * seen
    sweep = net.edge_head.sweep[3].numpy()
    np.testing.assert_allclose(got[:, 0], sweep @ h / 25.0, rtol=1e-4)
    np.testing.assert_allclose(got[:, 1], sweep @ (b * h) / 25.0, rtol=1e-4)
    reach = net.edge_head.reach[3].numpy()
    unseen = ~seen
    for k, per_cell in enumerate((h, b * h, unseen, unseen * b)):
        np.testing.assert_allclose(got[:, 2 + k], reach @ per_cell / 25.0, rtol=1e-4, atol=1e-7)
    # a found target (belief ~1) and a cleared cell (~0) add almost nothing; a half-confirmed one does
    maps = obs["maps"].clone()
    maps[0, 2] = 1.0
    maps[0, 0] = 0.999
    maps[0, 0, W // 2, W // 2] = 0.74
    n = LATTICE.edges_from(3).size
    one = net.edge_head.seen_features(maps, obs["vertex"])[0, :n]
    maps[0, 0, W // 2, W // 2] = 0.999
    none = net.edge_head.seen_features(maps, obs["vertex"])[0, :n]
    assert float(none.max()) < 0.04  # found cells: ~0.011 bits each, up to ~80 under a sweep, over 25
    h74 = -(0.74 * np.log2(0.74) + 0.26 * np.log2(0.26))
    # every sweep holds the start cell
    np.testing.assert_allclose((one - none)[:, 1].numpy(), (0.74 * h74 - 0.999 * 0.0114) / 25.0, atol=2e-4)


@pytest.mark.parametrize(("core", "seen"),
                         [("ff", False), ("gru", False), ("ff_gru", False), ("ff_gru", True)])
def test_edge_head_scripts_and_reloads_with_identical_actions(core: str, seen: bool, tmp_path) -> None:
    torch.manual_seed(1)
    config = NetworkConfig(core=core, action_head="edge", edge_seen_features=seen)
    net = PolicyNet.for_layout(config, LAYOUT, TABLE).eval()
    with torch.no_grad():
        for p in net.edge_head.policy_out.parameters():
            p.normal_(0.0, 1.0)  # make the edge term matter
        if seen:
            net.edge_head.seen_in.weight.normal_(0.0, 1.0)
    scripted = script_policy(net)
    path = tmp_path / "policy.pt"
    scripted.save(str(path))
    loaded = torch.jit.load(str(path))
    for vertex in (0, 3, 11):
        obs = _obs(vertex, seed=vertex)
        mask = torch.ones(1, LATTICE.max_edges_per_vertex)
        mask[0, LATTICE.edges_from(vertex).size:] = 0.0
        state = net.initial_state(1)
        with torch.no_grad():
            want = net.forward_obs(obs, state).logits.masked_fill(mask < 0.5, -1e9).argmax(1)
        got = loaded(obs, mask) if core == "ff" else loaded(obs, mask, state)[0]
        assert int(got[0]) == int(want[0])


def test_index_head_state_dict_has_no_edge_weights() -> None:
    net = PolicyNet.for_layout(NetworkConfig(), LAYOUT)
    assert not any(k.startswith("edge_head") for k in net.state_dict())
    edge = PolicyNet.for_layout(NetworkConfig(action_head="edge"), LAYOUT, TABLE)
    assert {"edge_head.static", "edge_head.sweep"} <= set(edge.state_dict())
