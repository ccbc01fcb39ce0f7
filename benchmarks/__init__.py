"""Speed benchmarks (scripts, not tests). Run each from the repository root as a module,
``.venv/bin/python -m benchmarks.NAME``, so that ``primitives`` is the package, not
``benchmarks/primitives.py``."""
