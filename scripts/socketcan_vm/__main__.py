"""``python3 -m socketcan_vm`` (with ``scripts/`` on the path): the same as ``scripts/socketcan_runner.py``."""

from .cli import main

raise SystemExit(main())
