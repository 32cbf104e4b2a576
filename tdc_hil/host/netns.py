"""Private network namespaces for udp_multicast buses.

python-can's ``udp_multicast`` interface gives two processes a virtual CAN bus over IP multicast.
Multicast must not leave the machine, so it is run inside a private network namespace whose only
link is loopback with a multicast route on it::

    unshare -n sh -c 'ip link set lo up && ip route add 239.0.0.0/8 dev lo && exec CMD'

``run_isolated`` does exactly that (as root, or with an unprivileged user namespace where the
kernel allows one). ``make test`` runs the whole test suite this way.
"""

from __future__ import annotations

import os
import shutil
import subprocess

from tdc_hil.errors import UserError


def namespace_is_isolated() -> bool:
    """True when this network namespace has no interface but loopback (multicast cannot leave)."""
    import socket

    try:
        names = [name for _, name in socket.if_nameindex()]  # this namespace's links (sysfs may not be)
    except OSError:
        return False
    return all(n == "lo" for n in names)


SETUP = "ip link set lo up && ip route add 239.0.0.0/8 dev lo && exec \"$@\""


def isolated_command(argv: list[str], fresh: bool = False) -> list[str]:
    """``argv`` wrapped so that it runs in a fresh loopback-only namespace (unchanged if already in one,
    unless ``fresh``: a namespace of its own, e.g. for a command that sets its loopback down)."""
    if namespace_is_isolated() and not fresh:
        return list(argv)
    unshare = shutil.which("unshare")
    if unshare is None:
        raise UserError("netns: `unshare` (util-linux) is not installed")
    flags = ["-n"] if os.geteuid() == 0 else ["-r", "-n"]
    return [unshare, *flags, "sh", "-c", SETUP, "sh", *argv]


def run_isolated(argv: list[str]) -> int:
    cmd = isolated_command(argv)
    try:
        return subprocess.call(cmd)
    except OSError as exc:
        raise UserError(f"netns: cannot run {argv[0]!r}: {exc}") from exc
