"""``companion validate`` and ``companion run``'s checks before flying: clear errors, exit status 2."""

from __future__ import annotations

from pathlib import Path

import pytest

from companion.cli import main
from companion.configs import default_config_path
from tests.companion.mission.mission_helpers import write_mission


def test_validate_prints_the_mission_facts(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["validate", str(write_mission(tmp_path))]) == 0
    out = capsys.readouterr().out
    assert "ok" in out and "12 x 12 cells" in out and "planner: greedy" in out and "budget 30000 J" in out


def test_validate_the_shipped_mission(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["validate", str(default_config_path("mission"))]) == 0
    out = capsys.readouterr().out  # validate loads the shipped policy and checks it fits lattice and map
    assert "footprint 5 x 5 cells, error rate 0.010..0.210" in out and "planner: ours-lstm" in out


@pytest.mark.parametrize(
    ("overrides", "needle"),
    [
        ({"energy": {"budget_j": 30000.0, "reserv_j": 1.0}}, "'energy.reserv_j'"),
        ({"prior": {"world": "gone.npz", "uniform": None}}, "gone.npz"),
        ({"planner": {"name": "ouija"}}, "ouija"),
        ({"energy": {"budget_j": 900.0, "reserve_j": 100.0}}, "energy.budget_j 900 J cannot cover"),
    ],
)
def test_validate_errors_exit_2_naming_the_problem(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], overrides: dict[str, object], needle: str
) -> None:
    assert main(["validate", str(write_mission(tmp_path, **overrides))]) == 2
    err = capsys.readouterr().err
    assert err.startswith("companion validate: error:") and needle in err


def test_run_checks_before_connecting(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    mission = str(write_mission(tmp_path))
    assert (
        main(
            [
                "run",
                "--connection",
                "udpin:127.0.0.1:14999",
                "--config",
                mission,
                "--resume",
                "--log-dir",
                str(tmp_path / "empty"),
            ]
        )
        == 2
    )
    assert "no checkpoint" in capsys.readouterr().err
    assert main(["run", "--connection", "udpin:127.0.0.1:notaport", "--config", mission]) == 2
    assert "notaport" in capsys.readouterr().err
    assert (
        main(["run", "--connection", "udpin:127.0.0.1:14999", "--config", str(tmp_path / "none.yaml")]) == 2
    )
    assert "none.yaml" in capsys.readouterr().err


def test_help_lists_run_and_validate(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    assert "run " in out and "validate" in out


def test_the_flight_path_imports_no_training_or_simulation_code() -> None:
    import subprocess
    import sys

    code = (
        "import sys, companion.cli.run as r\n"
        "from companion.configs import default_config_path\n"
        "from companion.mission.runtime import daemon, planner_worker\n"
        "from companion.mission.flight import controller\n"
        "r.load(default_config_path('mission'))\n"
        "print(sorted({m.split('.')[0] for m in sys.modules} & {'policies', 'sitl_stub', 'gymnasium'}))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         timeout=120)
    assert out.stdout.strip() == "[]"
