"""The benchmark suite: ``python -m benchmarks [--quick] [--json FILE]``. Figures, not tests."""
