"""The lean flight install: what the core install holds and what the flight path imports.

The flight path (``companion run`` / ``validate`` / ``demo`` with a baseline planner, ``python -m
sitl_stub``) must not import torch or training code; with ``planner.isolate`` a learned policy is
checked in the daemon's process without torch and loaded only in the planner process; a learned
planner chosen where torch is missing is one line naming the extra. Each check runs in a fresh
interpreter (a subprocess), so what it reports is what that interpreter really imported.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
import tomllib
from pathlib import Path
from typing import Any

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
TRAINING_MODULES = ("torch", "gymnasium", "tensorboard", "mavsdk", "ray")
SHIPPED_MISSION = ROOT / "companion" / "configs" / "mission.yaml"


def _python(code: str, *, block_torch: bool = False, block: str | None = None, report: bool = False,
            timeout_s: float = 120.0) -> subprocess.CompletedProcess[str]:
    """Run code in a fresh interpreter from the repository root. block_torch: as if torch were not
    installed (a first meta-path finder refuses it: ``import torch`` and ``find_spec`` fail);
    block: the same for another package; report: print the training modules it imported, as JSON,
    last."""
    blocked = "torch" if block_torch else block
    prelude = "import sys\n" + (_BLOCK.replace("BLOCKED", blocked) if blocked else "")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    source = prelude + textwrap.dedent(code) + (_LOADED if report else "")
    return subprocess.run([sys.executable, "-c", source], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=timeout_s)


def _mission(tmp_path: Path, name: str, planner: dict[str, Any], **overrides: Any) -> Path:
    """The shipped mission with another planner section (and top-level overrides) in tmp_path."""
    data = yaml.safe_load(SHIPPED_MISSION.read_text())
    data["planner"] = planner
    data["log_dir"] = str(tmp_path / "run")
    data.update(overrides)
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


_BLOCK = """
class _Refuse:
    @staticmethod
    def find_spec(name, path=None, target=None):
        if name == "BLOCKED" or name.startswith("BLOCKED."):
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        return None
sys.meta_path.insert(0, _Refuse)
"""
_LOADED = f"""
import json
print(json.dumps(sorted(m for m in {TRAINING_MODULES!r} if m in sys.modules)))
"""


def test_flight_path_with_a_baseline_imports_no_training_code(tmp_path: Path) -> None:
    greedy = _mission(tmp_path, "greedy", {"name": "greedy", "params": {}, "isolate": False})
    proc = _python(f"""
        import sys
        from pathlib import Path
        import companion.cli.run, companion.cli.demo, companion.mission.runtime.daemon, sitl_stub.__main__
        from companion.cli import main
        assert main(["validate", {str(greedy)!r}]) == 0
        assets, planner = companion.cli.run.load(Path({str(greedy)!r}), for_flight=True)
        assert planner is not None and planner.name == "greedy", planner
        assert "cma" not in sys.modules  # only the cmaes planner pays for cma's import (seconds)
    """, report=True)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout.splitlines()[-1]) == []


def test_isolated_learned_policy_is_checked_without_torch_in_the_daemon_process(tmp_path: Path) -> None:
    lstm = _mission(tmp_path, "lstm", {"name": "ours-lstm", "params": {}, "isolate": True})
    proc = _python(f"""
        import sys
        from pathlib import Path
        from companion.cli.run import load
        assets, planner = load(Path({str(lstm)!r}), for_flight=True)
        assert planner is None, planner
    """, report=True)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout.splitlines()[-1]) == []


def test_isolated_preflight_refuses_a_bad_policy_without_torch(tmp_path: Path) -> None:
    policy = tmp_path / "policy"
    shutil.copytree(ROOT / "policies" / "ours-lstm", policy)
    module = policy / "policy.pt"
    data = bytearray(module.read_bytes())
    data[len(data) // 2] ^= 0xFF
    module.write_bytes(bytes(data))
    corrupt = _mission(tmp_path, "corrupt", {"name": "learned", "params": {"policy": str(policy)}})
    hostile = tmp_path / "hostile"
    shutil.copytree(ROOT / "policies" / "ours-lstm", hostile)
    manifest = json.loads((hostile / "manifest.json").read_text())
    (hostile / "manifest.json").write_text(json.dumps({**manifest, "files": ["policy.pt"]}))
    hostile_files = _mission(tmp_path, "hostile", {"name": "learned", "params": {"policy": str(hostile)}})
    # the agile lattice on 1 m cells: 10 cells per tile where the policy was trained on 3
    wrong_cells = _mission(tmp_path, "cells", {"name": "ours-lstm", "params": {}},
                           area={"origin_ne_m": [-10.0, -10.0], "size_cells": [40, 40], "cell_m": 1.0})
    proc = _python(f"""
        import sys
        from pathlib import Path
        from companion.cli import UsageError
        from companion.cli.run import load
        for path in ({str(corrupt)!r}, {str(wrong_cells)!r}, {str(hostile_files)!r}):
            try:
                load(Path(path), for_flight=True)
            except UsageError as exc:
                print("refused:", exc)
            else:
                print("accepted:", path)
    """, report=True)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert "SHA-256 differs" in lines[0] and "planner" in lines[0], lines[0]
    assert "cells per tile" in lines[1], lines[1]
    assert "SHA-256 differs" in lines[2] and "hostile" in lines[2], lines[2]
    assert json.loads(lines[-1]) == []


@pytest.mark.parametrize("command", ["validate", "run"])
def test_a_learned_planner_without_torch_is_one_line_naming_the_extra(tmp_path: Path, command: str) -> None:
    lstm = _mission(tmp_path, "lstm", {"name": "ours-lstm", "params": {}, "isolate": True})
    argv = [command, str(lstm)] if command == "validate" else [
        command, "--connection", "udpin:127.0.0.1:1", "--config", str(lstm)]
    proc = _python(f"""
        from companion.cli import main
        sys.exit(main({argv!r}))
    """, block_torch=True)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    err = proc.stderr.strip()
    assert len(err.splitlines()) == 1, err
    assert "needs torch" in err and "pip install '.[learned]'" in err and "ours-lstm" in err


@pytest.mark.parametrize(("argv", "blocked", "extra"), [
    (["train", "train_ff"], "gymnasium", "train"),
    (["export", "no-such.pt", "-o", "no-such-dir"], "torch", "train"),
])
def test_training_without_its_extra_is_one_line_naming_it(argv: list[str], blocked: str, extra: str) -> None:
    proc = _python(f"""
        from companion.cli import main
        sys.exit(main({argv!r}))
    """, block=blocked)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    err = proc.stderr.strip()
    assert len(err.splitlines()) == 1, err
    assert f"needs {blocked}" in err and f"pip install '.[{extra}]'" in err, err


def test_a_baseline_flies_without_torch(tmp_path: Path) -> None:
    greedy = _mission(tmp_path, "greedy", {"name": "greedy", "params": {}, "isolate": False})
    proc = _python(f"""
        from companion.cli import main
        sys.exit(main(["validate", {str(greedy)!r}]))
    """, block_torch=True)
    assert proc.returncode == 0, proc.stderr
    assert f"{greedy}: ok" in proc.stdout


@pytest.mark.slow
@pytest.mark.integration
def test_isolated_learned_policy_loads_only_in_the_planner_process(tmp_path: Path) -> None:
    pytest.importorskip("torch")
    lstm = _mission(tmp_path, "lstm", {"name": "ours-lstm", "params": {}, "isolate": True})
    proc = _python(f"""
        import sys
        from pathlib import Path
        from companion.mission.runtime.planner_worker import PlannerWorker
        from companion.cli.run import load
        assets, planner = load(Path({str(lstm)!r}), for_flight=True)
        worker = PlannerWorker(assets.config)
        try:
            worker.start()
        finally:
            worker.close()
        print("worker ready")
    """, report=True, timeout_s=240.0)
    assert proc.returncode == 0, proc.stderr
    assert "worker ready" in proc.stdout
    assert json.loads(proc.stdout.splitlines()[-1]) == []


def _pyproject() -> dict[str, Any]:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())


def test_core_install_holds_no_training_or_test_code() -> None:
    project = _pyproject()["project"]
    core = {dep.split(">")[0].split("=")[0].split("[")[0].strip() for dep in project["dependencies"]}
    assert not core & {"torch", "gymnasium", "tensorboard", "mavsdk", "ray", "pytest"}, core
    extras = project["optional-dependencies"]
    assert any(d.startswith("torch") for d in extras["learned"])
    assert "uav-active-search[learned]" in extras["train"]
    assert {"gymnasium", "tensorboard"} <= {d.split(">")[0] for d in extras["train"]}
    assert "uav-active-search[train]" in extras["ray"] and any(d.startswith("ray") for d in extras["ray"])
    assert "uav-active-search[ray]" in extras["dev"]  # every test runs, the Ray trainer's included
    assert {"mavsdk", "pytest"} <= {d.split(">")[0] for d in extras["dev"]}
    include = _pyproject()["tool"]["setuptools"]["packages"]["find"]["include"]
    assert not any(p.startswith("tests") for p in include), include
