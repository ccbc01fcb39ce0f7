"""Offline dispersion-minimizing motion primitive lattices for a quadrotor (LQMT edges)."""
