"""Runs after the fact: the tick schema, the MCAP writer and reader, info, replay, compare, export
and the figures computed from a log.

Logging is a listener: the loop hands ticks and frames to a sink defined here and never waits for
the disk. Import rule: ``logs`` may import ``config``, ``wire``, ``laws`` and ``host``; it imports
none of ``loop``, ``study`` or ``cli``.
"""
