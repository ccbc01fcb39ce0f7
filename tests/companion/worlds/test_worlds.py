"""Worlds: generation with the paper's defaults, perturbation knobs, KL, and the file format."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from companion.configs import default_config_path
from companion.worlds import (
    WorldConfig,
    WorldFileError,
    generate_suite,
    generate_world,
    kl_histogram,
    load_world,
    prior_truth_kl,
    save_world,
    symmetric_kl,
    world_bytes,
)


def test_default_world_follows_the_paper() -> None:
    for w in generate_suite(20, 0):
        assert w.grid.shape == (30, 30) and w.grid.cell_m == 1.0
        assert 10 <= w.n_targets <= 29
        assert len({tuple(t) for t in w.targets}) == w.n_targets  # unique cells
        assert w.target_mask.sum() == w.n_targets
        assert w.truth_density.sum() == pytest.approx(1.0) and np.all(w.truth_density > 0)
        assert w.prior.min() >= 0.1 and w.prior.max() <= 0.9
        assert not w.no_fly.any() and 0 <= w.tau <= 1
        assert w.kl == pytest.approx(prior_truth_kl(w.truth_density, w.prior, w.config))


def test_suite_kl_distribution_matches_the_reference_figures() -> None:
    kls = np.array([w.kl for w in generate_suite(100, 0)])
    assert 0.6 <= kls.mean() <= 0.85  # notes: mean 0.72 over 300 maps
    assert 0.1 <= kls.min() <= 0.3 and 1.2 <= kls.max() <= 2.0  # notes: range 0.13-1.53
    taus = np.array([w.tau for w in generate_suite(100, 0)])
    assert 0.35 <= np.mean(taus == 0) <= 0.65  # about half the priors are pure noise


def test_same_seed_same_world_and_different_seed_different_world() -> None:
    assert world_bytes(generate_world(7)) == world_bytes(generate_world(7))
    assert world_bytes(generate_world(7)) != world_bytes(generate_world(8))


@pytest.mark.integration
def test_seeded_world_file_is_byte_identical_across_processes(tmp_path: Path) -> None:
    code = ("import sys; from pathlib import Path; from companion.worlds import generate_world, save_world; "
            "save_world(generate_world(11), Path(sys.argv[1]))")
    for name in ("a.npz", "b.npz"):
        subprocess.run([sys.executable, "-c", code, str(tmp_path / name)], check=True)
    save_world(generate_world(11), tmp_path / "c.npz")
    data = {(tmp_path / n).read_bytes() for n in ("a.npz", "b.npz", "c.npz")}
    assert len(data) == 1


def test_prior_knobs_do_not_change_ground_truth_or_targets() -> None:
    base = generate_world(5)
    shifted = generate_world(5, WorldConfig(centre_shift_std_cells=4.0, discrete_noise_scale=0.0))
    np.testing.assert_array_equal(base.truth_density, shifted.truth_density)
    np.testing.assert_array_equal(base.targets, shifted.targets)
    assert not np.array_equal(base.prior, shifted.prior)


def test_pure_gt_prior_is_close_and_knobs_move_kl() -> None:
    clean = WorldConfig(gt_weight_mean=1.0, gt_weight_std=0.0, discrete_noise_scale=0.0)
    kl_clean = np.mean([w.kl for w in generate_suite(10, 0, clean)])
    assert kl_clean < 1e-9  # prior == clipped GT exactly
    shift = dataclasses.replace(clean, centre_shift_std_cells=6.0)
    kl_shift = np.mean([w.kl for w in generate_suite(10, 0, shift)])
    assert kl_shift > 0.05
    raw = np.mean([w.kl for w in generate_suite(10, 0, WorldConfig(kl_truth_map="density"))])
    assert raw > np.mean([w.kl for w in generate_suite(10, 0)])


def test_no_fly_rectangles_and_start_cell() -> None:
    cfg = WorldConfig(no_fly_rects=((0, 0, 30, 10),), random_no_fly=3, targets_avoid_no_fly=True)
    for w in generate_suite(10, 0, cfg):
        assert w.no_fly[:, :10].all() and w.no_fly.sum() > 300
        assert not w.no_fly[w.start_cell]
        assert not (w.target_mask & w.no_fly).any()
    belief = w.new_belief()
    np.testing.assert_array_equal(belief.obstacles, w.no_fly)
    np.testing.assert_allclose(belief.prob, w.prior)
    with pytest.raises(ValueError, match="no start cell"):
        generate_world(0, WorldConfig(no_fly_rects=((0, 0, 30, 30),)))


@settings(max_examples=40, deadline=None)
@given(hnp.arrays(np.float64, (4, 5), elements=st.floats(1e-6, 1e3)))
def test_kl_of_a_map_with_itself_is_zero(p: np.ndarray) -> None:
    assert symmetric_kl(p, p) == 0.0
    assert symmetric_kl(p, 3.0 * p) == pytest.approx(0.0, abs=1e-12)  # maps are normalised first


@settings(max_examples=40, deadline=None)
@given(hnp.arrays(np.float64, (2, 4, 5), elements=st.floats(1e-3, 1.0)))
def test_kl_is_symmetric_and_non_negative(pq: np.ndarray) -> None:
    a, b = symmetric_kl(pq[0], pq[1]), symmetric_kl(pq[1], pq[0])
    assert a >= 0 and a == pytest.approx(b)
    batch = np.asarray(symmetric_kl(pq, pq[::-1]))
    assert batch.shape == (2,)


def test_kl_rejects_bad_maps_and_handles_zeros() -> None:
    p = np.ones((3, 3))
    q = p.copy()
    q[0, 0] = 0.0
    assert symmetric_kl(p, q) == float("inf")
    bad_maps = ((-p, ">= 0"), (np.full((3, 3), np.nan), "finite"), (np.zeros((3, 3)), "positive sum"),
                (np.ones(3), "map"), (np.ones((3, 4)), "same shape"))
    for bad, match in bad_maps:
        with pytest.raises(ValueError, match=match):
            symmetric_kl(p, bad)


def test_kl_histogram_uses_the_papers_right_closed_bins() -> None:
    h = kl_histogram([0.0, 0.3, 0.31, 0.6, 0.9, 1.2, 1.5, 1.51, 7.0])
    assert h.counts == (2, 2, 1, 1, 1) and h.overflow == 2
    assert h.edges == (0.0, 0.3, 0.6, 0.9, 1.2, 1.5)
    assert "(1.2, 1.5]" in h.format() and "> 1.5" in h.format()
    with pytest.raises(ValueError, match="finite"):
        kl_histogram([0.1, float("nan")])


@pytest.mark.parametrize(
    ("data", "match"),
    [({"rowz": 3}, "'rowz'"), ({"rows": 2.5}, "rows"), ({"targets_min": 5, "targets_max": 4}, "targets_max"),
     ({"cov_offdiag_max_cells2": 35.0}, "cov_offdiag_max_cells2"), ({"prior_min": 0.0}, "prior_min"),
     ({"no_fly_rects": [[0, 0, 40, 3]]}, "no_fly_rects\\[0\\]"),
     ({"no_fly_rects": [[0, 0, 1]]}, r"no_fly_rects\[0\]: must have 4 values, got 3"),
     ({"kl_truth_map": "raw"}, "kl_truth_map"), ({"targets_avoid_no_fly": 1}, "true or false")],
)
def test_world_config_rejects_bad_values(data: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        WorldConfig.from_dict(data)


def test_shipped_yaml_is_the_default_and_bad_seeds_are_rejected() -> None:
    assert WorldConfig.from_yaml(default_config_path("worlds")) == WorldConfig()
    for seed in (-1, 1.5, True):
        with pytest.raises(ValueError, match="seed"):
            generate_world(seed)  # type: ignore[arg-type]


def test_save_load_round_trip(tmp_path: Path) -> None:
    cfg = WorldConfig(rows=20, cols=25, cell_m=2.0, origin_n_m=-5.0, no_fly_rects=((1, 1, 4, 6),))
    w = generate_world(3, cfg)
    path = save_world(w, tmp_path / "sub" / "w.npz")
    r = load_world(path)
    assert r.grid == w.grid and r.config == cfg and r.seed == 3
    assert r.kl == w.kl and r.start_cell == w.start_cell
    for name in ("truth_density", "prior", "targets", "target_mask", "no_fly"):
        np.testing.assert_array_equal(getattr(r, name), getattr(w, name))
    assert set(np.load(path).keys()) >= {"prior", "truth_density", "targets", "no_fly"}
    with pytest.raises(ValueError):
        r.prior[0, 0] = 0.5  # read-only


def _tamper(src: Path, dst: Path, name: str, data: bytes | None) -> Path:
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.namelist():
            if item != name:
                zout.writestr(item, zin.read(item))
        if data is not None:
            zout.writestr(name, data)
    return dst


def _npy(arr: np.ndarray) -> bytes:
    import io

    buf = io.BytesIO()
    np.save(buf, arr)
    return buf.getvalue()


def _header_with(path: Path, **changes: object) -> bytes:
    with zipfile.ZipFile(path) as z:
        header = json.loads(z.read("header.json"))
    header.update(changes)
    return json.dumps(header).encode()


def test_load_rejects_bad_files_naming_the_field(tmp_path: Path) -> None:
    good = save_world(generate_world(1), tmp_path / "good.npz")
    w = load_world(good)
    dup = w.targets.copy()
    dup[1] = dup[0]
    cfg = w.config.to_dict() | {"bogus": 1}
    counter = iter(range(100))

    def bad(entry: str, data: bytes | None) -> Path:
        return _tamper(good, tmp_path / f"bad{next(counter)}.npz", entry, data)

    def header(**changes: object) -> Path:
        return bad("header.json", _header_with(good, **changes))

    cases = {
        "missing prior": (bad("prior.npy", None), "'prior' is missing"),
        "bad dtype": (bad("no_fly.npy", _npy(np.zeros((30, 30)))), "'no_fly'"),
        "bad shape": (bad("prior.npy", _npy(np.full((30, 29), 0.5))), "'prior'"),
        "prior out of range": (bad("prior.npy", _npy(np.ones((30, 30)))), "prior"),
        "dup targets": (bad("targets.npy", _npy(dup)), "distinct"),
        "format": (header(format="x"), "'format'"),
        "version": (header(version=9), "'version'"),
        "kl": (header(kl=w.kl + 0.1), "'kl'"),
        "config key": (header(config=cfg), "'bogus'"),
        "seed": (header(seed="one"), "'seed'"),
        "no header": (bad("header.json", None), "header.json"),
    }
    for label, (path, match) in cases.items():
        with pytest.raises(WorldFileError, match=match) as info:
            load_world(path)
        assert str(path) in str(info.value), label
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(WorldFileError, match="not a zip"):
        load_world(tmp_path / "junk.npz")
    with pytest.raises(WorldFileError, match="no such"):
        load_world(tmp_path / "missing.npz")
