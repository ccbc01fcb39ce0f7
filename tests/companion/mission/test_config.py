"""Mission files: typed sections, defaults, and an error naming the key or path for every bad input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from companion.configs import default_config_path
from companion.mission.config.mission_config import (
    SHIPPED_LATTICES,
    MissionConfigError,
    load_mission,
    mission_from_mapping,
)
from tests.companion.mission.mission_helpers import SMALL_AREA, write_mission


def test_small_mission_loads_with_defaults(tmp_path: Path) -> None:
    c = load_mission(write_mission(tmp_path))
    assert c.grid.shape == (12, 12) and c.grid.origin_ne_m == (-5.0, -5.0)
    assert c.lattice == SHIPPED_LATTICES / "agile.json"
    assert c.stream.rate_hz == 50.0 and c.planner.name == "greedy"
    assert c.detections_key == "uav/uav1/detections" and c.status_key == "uav/uav1/mission/status"
    assert c.source == tmp_path / "mission.yaml"


def test_shipped_default_mission_loads() -> None:
    c = load_mission(default_config_path("mission"))
    assert c.altitude_m == 30.0 and c.grid.shape == (30, 30)
    assert c.sensor_config().ref_altitude_m == 30.0
    assert c.planner.name == "ours-lstm" and c.planner.isolate  # the shipped mission flies the learned policy


def test_relative_input_paths_are_from_the_mission_folder(tmp_path: Path) -> None:
    np.save(tmp_path / "prior.npy", np.full((12, 12), 0.2))
    c = load_mission(write_mission(tmp_path, prior={"map": "prior.npy", "uniform": None}, log_dir="out/x"))
    assert c.prior.map == tmp_path / "prior.npy"
    assert c.log_dir == Path("out/x")  # outputs stay relative to the current folder


@pytest.mark.parametrize(
    ("overrides", "needle"),
    [
        ({"altitud_m": 3}, "'altitud_m'"),
        ({"area": {**SMALL_AREA, "orgin_ne_m": [0, 0]}}, "'area.orgin_ne_m'"),
        ({"energy": {"budget_j": 1000, "reserv_j": 5}}, "'energy.reserv_j'"),
        ({"energy": {"power": {"hover": 1}}}, "'energy.power.hover'"),
        ({"stream": {"rate_hz": "fast"}}, "stream.rate_hz"),
        ({"area": {**SMALL_AREA, "size_cells": [12]}}, "area.size_cells"),
        ({"altitude_m": None}, "'altitude_m'"),
        ({"prior": {"uniform": 0.3, "map": "x.npy"}}, "prior"),
        ({"prior": {"uniform": 1.5}}, "uniform"),
        ({"lattice": "no_such_lattice"}, "no shipped lattice named 'no_such_lattice'"),
        ({"sensor": {"ref_altitud_m": 3}}, "ref_altitud_m"),
        ({"altitude_m": 500.0}, "altitude_m 500.0 is outside the sensor model's range"),
        ({"vehicle_id": "bad id!"}, "vehicle_id"),
        ({"zenoh": {"listen": ["tcp/127.0.0.1:notaport"]}}, "notaport"),
        ({"stream": {"yaw": "sideways"}}, "yaw"),
        ({"energy": {"reserve_j": 40000.0}}, "reserve_j"),
        ({"source": "x"}, "'source'"),
    ],
)
def test_bad_values_name_the_key(tmp_path: Path, overrides: dict[str, object], needle: str) -> None:
    with pytest.raises(MissionConfigError, match=None) as info:
        load_mission(write_mission(tmp_path, **overrides))
    assert needle in str(info.value)
    assert str(tmp_path / "mission.yaml") in str(info.value)


@pytest.mark.parametrize("key", ["world", "map"])
def test_missing_prior_file_names_key_and_path(tmp_path: Path, key: str) -> None:
    with pytest.raises(MissionConfigError) as info:
        load_mission(write_mission(tmp_path, prior={key: "nowhere.npz", "uniform": None}))
    assert f"prior.{key}" in str(info.value) and str(tmp_path / "nowhere.npz") in str(info.value)


def test_missing_lattice_file_names_the_path(tmp_path: Path) -> None:
    with pytest.raises(MissionConfigError, match=r"lattice: no such file: .*nope\.json"):
        load_mission(write_mission(tmp_path, lattice="lib/nope.json"))


def test_missing_mission_file_and_bad_yaml(tmp_path: Path) -> None:
    with pytest.raises(MissionConfigError, match="no such file"):
        load_mission(tmp_path / "absent.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("area: [unclosed\n")
    with pytest.raises(MissionConfigError, match="not valid YAML"):
        load_mission(bad)
    bad.write_text(yaml.safe_dump([1, 2]))
    with pytest.raises(MissionConfigError, match="mapping"):
        load_mission(bad)


def test_mapping_without_a_file() -> None:
    c = mission_from_mapping({"area": SMALL_AREA, "altitude_m": 10.0, "prior": {"uniform": 0.5}})
    assert c.source is None and c.grid.n_cells == 144


# --- zenoh security keys (issue 21) --------------------------------------------------------
def _tls_mission(tmp_path: Path, **tls: str) -> dict[str, object]:
    from companion.net.keys import init_keys

    keys = tmp_path / "keys"
    if not (keys / "ca.pem").exists():
        init_keys(keys, "uav1")
    files = {
        "ca_certificate": "keys/ca.pem",
        "certificate": "keys/daemon.pem",
        "private_key": "keys/daemon-key.pem",
    }
    return {"zenoh": {"listen": ["tls/127.0.0.1:17001"], "tls": {**files, **tls}}}


def test_zenoh_tls_keys_load_relative_to_the_mission_and_make_the_acl(tmp_path: Path) -> None:
    config = load_mission(write_mission(tmp_path, **_tls_mission(tmp_path)))
    assert config.zenoh.tls is not None and config.zenoh.tls.certificate == tmp_path / "keys" / "daemon.pem"
    security = config.zenoh_security()
    assert security is not None
    acl = security.acl_json()
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    put_in = [r for r in acl["rules"] if r["messages"] == ["put"] and r["flows"] == ["ingress"]]
    assert [r["key_exprs"] for r in put_in] == [["uav/uav1/detections"]]
    subjects = {s["id"]: s["cert_common_names"] for s in acl["subjects"]}
    who = {p["rules"][0]: subjects[p["subjects"][0]] for p in acl["policies"]}
    assert who[put_in[0]["id"]] == ["uav1-camera"]
    assert load_mission(write_mission(tmp_path)).zenoh_security() is None  # no tls: plaintext


@pytest.mark.parametrize(
    ("tls", "needle"),
    [
        ({"certificate": "keys/nope.pem"}, r"zenoh\.tls\.certificate: no such file: .*keys/nope\.pem"),
        ({"private_key": "keys/daemon.pem"}, r"zenoh\.tls: private_key .*daemon\.pem: not a PEM private key"),
        ({"ca_certificate": "keys/daemon-key.pem"}, r"ca_certificate .*-key\.pem: not a PEM certificate"),
        ({"ca_certificate": "keys"}, r"zenoh\.tls\.ca_certificate: not a readable file: .*keys$"),
    ],
)
def test_zenoh_tls_file_problems_name_the_key_and_path(
    tmp_path: Path, tls: dict[str, str], needle: str
) -> None:
    with pytest.raises(MissionConfigError, match=needle) as info:
        load_mission(write_mission(tmp_path, **_tls_mission(tmp_path, **tls)))
    assert "\n" not in str(info.value)


def test_zenoh_tls_needs_tls_endpoints_and_sane_names(tmp_path: Path) -> None:
    data = _tls_mission(tmp_path)
    data["zenoh"]["listen"] = ["tcp/127.0.0.1:17001"]  # type: ignore[index]
    with pytest.raises(MissionConfigError, match="every endpoint must be tls/"):
        load_mission(write_mission(tmp_path, **data))
    data = _tls_mission(tmp_path)
    data["zenoh"]["camera_common_names"] = [" x"]  # type: ignore[index]
    with pytest.raises(MissionConfigError, match="camera_common_names"):
        load_mission(write_mission(tmp_path, **data))


def test_camera_ids_and_a_sensor_too_sure_of_itself(tmp_path: Path) -> None:
    config = load_mission(write_mission(tmp_path, detections={"camera_ids": ["down0", "down1"]}))
    assert config.detections.camera_ids == ("down0", "down1")
    with pytest.raises(MissionConfigError, match="log-odds limit"):
        load_mission(write_mission(tmp_path, sensor={"min_error_rate": 1e-9}))
