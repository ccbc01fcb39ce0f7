"""Tests of the learned planner: networks, losses, A3C training, export and the flight-side planner."""
