"""Every planner by name: ``make_planner(name, params) -> Planner``.

Built-in names are ``PLANNER_NAMES`` (the paper's five baselines, then the lawnmower and random
references; ``all`` in the benchmark), plus ``REFERENCE_PLANNERS``: ``oracle``, which cheats (it
plans on the ground truth, ``companion.planners.oracle``) and is named only on purpose. A
planner that lives elsewhere (the learned policy, a team's own heuristic) plugs
into the benchmark by naming its factory as ``package.module:callable``; the callable takes the
parameter mapping (or None) and returns a ``Planner``.

The learned planners need torch (the ``learned`` extra); nothing here imports it until one is
made, and making one without torch installed is a ValueError naming the extra. ``preflight``
checks a planner that another process will make (``planner.isolate``) without making it.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any

from companion.core.frames import GridSpec
from companion.planners.base import Planner
from companion.planners.config import PARAM_TYPES, PlannersConfig
from companion.planners.policy_files import preflight as policy_preflight
from companion.planners.policy_files import require_torch
from primitives.lattice import Lattice

PLANNER_NAMES: tuple[str, ...] = ("greedy", "dp", "cmaes", "coverage", "prioritised_coverage", "lawnmower",
                                  "random")

DISPLAY_NAMES: dict[str, str] = {
    "greedy": "Greedy", "dp": "DP (receding horizon)", "cmaes": "CMA-ES", "coverage": "Coverage",
    "prioritised_coverage": "Prioritised coverage", "lawnmower": "Lawnmower", "random": "Random",
    "ours-nolstm": "Ours-noLSTM", "ours-lstm": "Ours-LSTM", "learned": "Learned",
    "oracle": "Oracle (cheats: knows the targets)",
}

# Upper references, not competitors: never in "all"; the benchmark hands them the ground truth.
REFERENCE_PLANNERS: dict[str, str] = {"oracle": "companion.planners.oracle:oracle_planner"}

# Exported policies (companion.planners.learned): the shipped ones by name, any folder as
# ``learned`` with params {policy: DIR}. Plug-ins under a short name; they take their own params.
LEARNED_PLANNERS: dict[str, str] = {"ours-nolstm": "companion.planners.learned:ours_nolstm",
                                    "ours-lstm": "companion.planners.learned:ours_lstm",
                                    "learned": "companion.planners.learned:learned_planner"}
_DEFAULT_POLICY: dict[str, str | None] = {"ours-nolstm": "ours-nolstm", "ours-lstm": "ours-lstm",
                                          "learned": None}


def _build(name: str, params: Any) -> Planner:
    """A built-in planner, importing only its own module (cmaes pulls in cma, and with it
    scipy.stats and matplotlib: seconds of start-up every other planner need not pay)."""
    if name == "cmaes":
        from companion.planners.cmaes import CMAESPlanner

        return CMAESPlanner(params)
    if name in ("lawnmower", "random"):
        from companion.planners.lawnmower import LawnmowerPlanner, RandomPlanner

        return LawnmowerPlanner(params) if name == "lawnmower" else RandomPlanner(params)
    from companion.planners.horizon import coverage_planner, dp_planner, greedy_planner

    factories: dict[str, Callable[[Any], Planner]] = {
        "greedy": greedy_planner, "dp": dp_planner,
        "coverage": lambda p: coverage_planner(p, prioritised=False),
        "prioritised_coverage": lambda p: coverage_planner(p, prioritised=True),
    }
    return factories[name](params)


def is_plugin(name: str) -> bool:
    """Whether ``name`` names an external factory (``package.module:callable``)."""
    return ":" in name


def check_planner_name(name: str) -> None:
    """Raise ValueError naming the known planners if ``name`` is neither built in nor a plug-in
    (a learned planner's name is known without importing torch)."""
    if name in PLANNER_NAMES or name in LEARNED_PLANNERS or name in REFERENCE_PLANNERS:
        return
    if is_plugin(name):
        _plugin_factory(name)
        return
    known = ", ".join((*PLANNER_NAMES, *LEARNED_PLANNERS, *REFERENCE_PLANNERS))
    raise ValueError(f"unknown planner {name!r}; known planners: {known} "
                     "(or package.module:factory for an external one)")


def _plugin_factory(name: str) -> Callable[[Any], Planner]:
    module_name, _, attr = name.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise ValueError(f"planner {name!r}: cannot import module {module_name!r}: {exc}") from None
    factory = getattr(module, attr, None)
    if not callable(factory):
        raise ValueError(f"planner {name!r}: module {module_name!r} has no callable {attr!r}")
    return factory


def make_planner(name: str, params: Any = None) -> Planner:
    """A fresh planner.

    Args:
        name: one of PLANNER_NAMES, or ``package.module:factory``.
        params: for a built-in planner its parameter dataclass (companion.planners.config), a
            mapping of its keys (checked like the YAML file), a whole PlannersConfig, or None
            (the defaults, which companion/configs/planners.yaml documents); for a plug-in,
            whatever its factory takes.
    """
    check_planner_name(name)
    if name in LEARNED_PLANNERS:
        require_torch(f"planner {name!r}")
        name, params = LEARNED_PLANNERS[name], None if isinstance(params, PlannersConfig) else params
    elif name in REFERENCE_PLANNERS:
        name, params = REFERENCE_PLANNERS[name], None if isinstance(params, PlannersConfig) else params
    planner = _plugin_factory(name)(params) if is_plugin(name) else _build(name, _params_for(name, params))
    if not isinstance(planner, Planner):
        raise ValueError(f"planner {name!r}: factory returned {type(planner).__name__}, not a Planner")
    return planner


def preflight(name: str, params: Any, lattice: Lattice, grid: GridSpec) -> None:
    """Check a planner that another process will make (``planner.isolate``), as far as that can be
    done here without torch: a learned planner's params, policy folder, manifest, file hashes and
    fit to the lattice and map (``policy_files.preflight``), torch being installed; any other
    planner is made and checked against the mission as ``make_planner`` would, then dropped.
    ValueError naming the problem."""
    check_planner_name(name)
    if name in LEARNED_PLANNERS:
        require_torch(f"planner {name!r}")
        policy_preflight(None if isinstance(params, PlannersConfig) else params, _DEFAULT_POLICY[name],
                         lattice, grid)
        return
    planner = make_planner(name, params)
    check = getattr(planner, "check_compatible", None)
    if check is not None:
        check(lattice, grid)


def _params_for(name: str, params: Any) -> Any:
    cls = PARAM_TYPES[name]
    if params is None:
        return cls()
    if isinstance(params, PlannersConfig):
        return params.for_planner(name)
    if isinstance(params, cls):
        return params
    if isinstance(params, Mapping):
        return PlannersConfig.from_dict({name: params}).for_planner(name)
    raise ValueError(f"planner {name!r} takes {cls.__name__}, a mapping or a PlannersConfig, "
                     f"got {type(params).__name__}")


def is_reference(name: str) -> bool:
    """Whether ``name`` is an upper reference that cheats (``REFERENCE_PLANNERS``), not a competitor."""
    return name in REFERENCE_PLANNERS


def display_name(name: str) -> str:
    """Human-readable planner name for tables and figures (a plug-in: its factory's name)."""
    return DISPLAY_NAMES.get(name, name.rpartition(":")[2])
