"""Runs after the fact: the tick schema, the MCAP writer and reader, info, replay, compare, export
and the figures computed from a log.

Logging is a listener: the loop hands ticks and frames to a sink defined here and never waits for
the disk. Import rule: ``logs`` may import ``errors``, ``config``, ``wire``, ``laws``, ``host``
and ``version``; it imports none of ``loop``, ``study`` or ``cli``.
"""
