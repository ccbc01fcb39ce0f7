"""Function-preserving widening: a trained network's tensors inside a larger one (pure).

``TrainConfig.init_widen`` warm-starts a network with a larger ``core_size`` and/or
``action_hidden`` from a trained one: each of the source's tensors goes into the top-left
corner of the new network's tensor of that name, and

* the old units never read the new ones (their weights from new inputs are zero),
* the new units read everything (they keep their fresh initialisation),
* layers whose outputs keep their size (the policy, valid and value heads, the edge head's
  outputs) read the new units with zero weight,

so that the widened network computes exactly what the source does -- every output and the
old part of the recurrent state -- until training moves the zeros. A recurrent cell's weights
stack its gates along their first axis (a ``GRUCell`` 3, an ``LSTMCell`` 4); each gate's block
is embedded on its own.
"""

from __future__ import annotations

from collections.abc import Mapping

from torch import Tensor

CELL = "core.cell."  # the recurrent cell's tensors in a PolicyNet state dict


def cell_gates(state: Mapping[str, Tensor]) -> int:
    """Gates stacked in the recurrent cell's tensors of a network's state dict (a ``GRUCell`` 3,
    an ``LSTMCell`` 4: weight_hh is (gates * hidden, hidden)); 0 for a network without a cell."""
    hh = state.get(CELL + "weight_hh")
    return 0 if hh is None else int(hh.shape[0] // hh.shape[1])


def fits_inside(old: tuple[int, ...], new: tuple[int, ...]) -> bool:
    """Whether a tensor of shape ``old`` can be embedded in one of shape ``new``."""
    return len(old) == len(new) and all(o <= n for o, n in zip(old, new, strict=True))


def embed(name: str, old: Tensor, fresh: Tensor, cell_gates: int = 0) -> Tensor:
    """``fresh`` (the new network's initialised tensor ``name``) with ``old`` embedded (module
    docstring); ``cell_gates``: the gates stacked in the core's ``core.cell.*`` tensors
    (``cell_gates``). ValueError when ``old`` does not fit inside ``fresh``."""
    if not fits_inside(tuple(old.shape), tuple(fresh.shape)):
        raise ValueError(f"{name}: {tuple(old.shape)} does not fit inside {tuple(fresh.shape)}")
    out = fresh.detach().clone()
    if name.startswith(CELL) and cell_gates:
        if old.shape[0] % cell_gates or fresh.shape[0] % cell_gates:
            raise ValueError(f"{name}: the first axis must stack {cell_gates} gates")
        ho, hn = old.shape[0] // cell_gates, fresh.shape[0] // cell_gates
        for g in range(cell_gates):
            _embed_block(out[g * hn:(g + 1) * hn], old[g * ho:(g + 1) * ho])
    else:
        _embed_block(out, old)
    return out


def _embed_block(out: Tensor, old: Tensor) -> None:
    if out.dim() == 2:
        out[: old.shape[0]] = 0.0  # the old units' weights from the new inputs
    out[tuple(slice(0, s) for s in old.shape)] = old
