"""Studies over many runs and how they are shown: case naming, sweeps, reports, figures and the
terminal tables of every command.

Import rule: ``study`` may import ``errors``, ``config``, ``wire``, ``laws``, ``host``, ``logs``, ``loop``
and ``version``; not ``firmware_sim`` (a study runs drives through ``loop``), ``api`` or ``cli``, and
nothing below it imports ``study``.
"""
