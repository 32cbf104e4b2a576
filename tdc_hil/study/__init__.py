"""Studies over many runs and how they are shown: case naming, sweeps, reports, figures and the
terminal tables of every command.

Import rule: ``study`` may import every package but ``cli``; nothing below it imports ``study``.
"""
