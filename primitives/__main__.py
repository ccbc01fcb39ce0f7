"""Entry point of `python -m primitives` (see primitives.cli)."""

from primitives.cli import main

raise SystemExit(main())
