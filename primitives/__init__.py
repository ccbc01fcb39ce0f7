"""Offline dispersion-minimizing motion primitive lattices for a quadrotor (LQMT edges).

Modules: :mod:`primitives.lqmt` (closed-form edges, exact limit checks), :mod:`primitives.dispersion`
(greedy dispersion over a Sobol set, tiling, edge pruning), :mod:`primitives.lattice` (the runtime
API), :mod:`primitives.fileformat` / :mod:`primitives.validate` (file format v1, see FORMAT.md),
:mod:`primitives.build` and ``python -m primitives build|info|plot``.
"""

from primitives.lattice import EdgeEval, Lattice, load_lattice

__all__ = ["EdgeEval", "Lattice", "load_lattice"]
