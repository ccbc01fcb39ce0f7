"""The companion-computer runtime: belief map, sensor model, planners and the mission daemon.

The flight path (``companion run``) imports only ``companion`` and ``primitives``; training
(``policies``) and simulation (``sitl_stub``) code is imported lazily by the umbrella CLI's
other subcommands.
"""

__version__ = "0.1.0"
