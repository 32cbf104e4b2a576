"""Configuration: experiment, plant and drive files (YAML) -> frozen, validated objects.

``schema`` validates plain mappings into the dataclasses of ``experiment``; ``paths`` is the one
walker of dotted ``--set`` paths. Import rule: ``config`` imports nothing of tdc_hil but
``errors``; every other package may import it.
"""
