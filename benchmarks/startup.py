"""Start-up cost of the flight path: wall time of fresh interpreters, median of N runs.

    python -m benchmarks.startup [--python PY ...] [--repeat 5]

Each ``--python`` is an interpreter of an install to compare (default: this one), e.g. fresh
venvs of ``pip install .`` and ``pip install '.[learned]'`` and one of an older tree. Every case
runs in a fresh process started in a scratch folder (so the install's own code is imported, not
the checkout's):

* ``import``: ``import companion.cli.run`` (what ``companion run`` imports before it parses flags;
  ``companion.run_cli`` in a tree from before the role layout);
* ``import_daemon``: that and ``companion.mission.runtime.daemon`` (what ``companion run`` imports to
  fly; ``companion.mission.daemon`` before the role layout);
* ``help``: ``companion run --help``;
* ``validate``: ``companion validate`` of the shipped mission with the ``greedy`` baseline;
* ``daemon_load``: what the daemon's process loads before it connects for the shipped mission
  (``ours-lstm``, ``planner.isolate: true``): ``run_cli.load(..., for_flight=True)`` where the
  install has it, else ``run_cli.load`` (an older tree loaded the policy here);

and also reports whether torch ended up imported in that process. Prints a markdown table.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

_MISSION = "from companion.configs import default_config_path; p = default_config_path('mission')"
_GREEDY = (_MISSION + "; import re, sys; t = p.read_text(); "
           "open(sys.argv[1], 'w').write(re.sub(r'(?m)^  name: .*$', '  name: greedy', t, count=1))")
# the module names of the role layout, else of the flat layout before it (issue #22), so that
# an older tree's install is measured by the same cases
_RUN = ("import importlib, sys\ntry:\n    run = importlib.import_module('companion.cli.run')\n"
        "except ModuleNotFoundError:\n    run = importlib.import_module('companion.run_cli')\n")
_DAEMON = ("try:\n    importlib.import_module('companion.mission.runtime.daemon')\n"
           "except ModuleNotFoundError:\n    importlib.import_module('companion.mission.daemon')\n")
_CASES: dict[str, str] = {
    "import": _RUN,
    "import_daemon": _RUN + _DAEMON,
    "help": ("import sys; from companion.cli import main\ntry:\n    main(['run', '--help'])\n"
             "except SystemExit:\n    pass"),
    "validate": "import sys; from companion.cli import main; assert main(['validate', 'greedy.yaml']) == 0",
    "daemon_load": (_MISSION + "\n" + _RUN + "import inspect\n"
                    "kw = {'for_flight': True} if 'for_flight' in inspect.signature(run.load).parameters"
                    " else {}\n"
                    "run.load(p, **kw)"),
}
_TORCH = "\nprint('torch' in sys.modules)"


def _time_case(python: str, code: str, cwd: Path) -> tuple[float, bool]:
    t0 = time.perf_counter()
    proc = subprocess.run([python, "-c", code + _TORCH], cwd=cwd, capture_output=True, text=True, check=False)
    wall_s = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"{python}: {code!r} failed: {proc.stderr.strip().splitlines()[-1:]}")
    return wall_s, proc.stdout.strip().splitlines()[-1] == "True"


def measure(python: str, repeat: int) -> dict[str, tuple[float, bool] | None]:
    """Median wall seconds and whether torch was imported, per case (None: the case failed here)."""
    out: dict[str, tuple[float, bool] | None] = {}
    with tempfile.TemporaryDirectory() as tmp:
        cwd = Path(tmp)
        subprocess.run([python, "-c", _GREEDY, "greedy.yaml"], cwd=cwd, check=True)
        for name, code in _CASES.items():
            try:
                runs = [_time_case(python, code, cwd) for _ in range(repeat)]
            except RuntimeError as exc:
                print(f"{name}: {exc}", file=sys.stderr)
                out[name] = None
                continue
            out[name] = (statistics.median(r[0] for r in runs), runs[-1][1])
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.startup", description=__doc__.splitlines()[0])
    parser.add_argument("--python", action="append", help="interpreter of an install (repeatable)")
    parser.add_argument("--repeat", type=int, default=5, help="runs per case, median (default: %(default)s)")
    args = parser.parse_args(argv)
    pythons = args.python or [sys.executable]
    print("| python | " + " | ".join(f"{c} (s, torch?)" for c in _CASES) + " |")
    print("| --- |" + " --- |" * len(_CASES))
    for python in pythons:
        res = measure(python, args.repeat)
        cells = ["failed" if r is None else f"{r[0]:.2f}{' torch' if r[1] else ''}" for r in res.values()]
        print(f"| {python} | " + " | ".join(cells) + " |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
