"""Tests of the belief map, sensor model, worlds and metrics."""
