"""Repository contracts: the README's set-up commands and CI agree."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _readme_commands() -> list[str]:
    text = (ROOT / "README.md").read_text()
    return re.findall(r"```bash\n(.+?)\n```", text)


def test_readme_opens_with_two_setup_commands() -> None:
    cmds = _readme_commands()
    assert len(cmds) >= 2
    main_job, tests = cmds[0], cmds[1]
    for cmd in (main_job, tests):
        assert "pip install torch==2.13.0" in cmd
        assert "\n" not in cmd
    assert "pytest" in tests
    assert "companion" in main_job
    # the main job's demo flies the shipped learned planner: its install needs the torch extra;
    # the test command needs every test's tools (tests/test_install.py checks what each extra holds)
    assert "'.[learned]'" in main_job
    assert "'.[dev]'" in tests


def test_ci_runs_the_readme_test_command_and_fails_on_no_tests() -> None:
    ci = (ROOT / ".ci" / "run").read_text()
    test_cmd = _readme_commands()[1]
    m = re.search(r'^TEST_CMD="(.+)"$', ci, flags=re.M)
    assert m is not None, ".ci/run must define TEST_CMD"
    assert m.group(1) == test_cmd
    assert '"$rc" -eq 5' in ci


def test_companion_cli_help_lists_subcommands() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "companion", "--help"], capture_output=True, text=True, check=True
    ).stdout
    assert "demo" in out


def test_companion_cli_unknown_subcommand_is_a_usage_error() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "companion", "fly-to-the-moon"], capture_output=True, text=True
    )
    assert proc.returncode == 2
    assert "fly-to-the-moon" in proc.stderr
