"""Worlds: seeded ground truth, prior and no-fly map of a search area (``world``) and their files (``files``).

The package is the public face: ``from companion.worlds import World, generate_world, save_world``.
``world`` holds the model and generator (pure); ``files`` reads and writes world files and
depends on ``world``, never the other way.
"""

from companion.worlds.files import WorldFileError, load_world, save_world, world_bytes
from companion.worlds.world import (
    KL_BIN_EDGES,
    KL_TRUTH_MAPS,
    KLHistogram,
    World,
    WorldConfig,
    WorldPool,
    check_world,
    generate_suite,
    generate_world,
    gmm_density,
    kl_histogram,
    prior_truth_kl,
    symmetric_kl,
)

__all__ = [
    "KL_BIN_EDGES", "KL_TRUTH_MAPS", "KLHistogram", "World", "WorldConfig", "WorldFileError", "WorldPool",
    "check_world", "generate_suite", "generate_world", "gmm_density", "kl_histogram", "load_world",
    "prior_truth_kl", "save_world", "symmetric_kl", "world_bytes",
]
