"""The package's version, at the bottom of the import graph (every layer may say which version wrote a log)."""

__version__ = "0.1.0"
