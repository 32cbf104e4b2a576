"""``--live [HOST:PORT]``: where the live view listens."""

from __future__ import annotations

from tdc_hil.errors import UserError

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
DEFAULT = f"{DEFAULT_HOST}:{DEFAULT_PORT}"


class LiveAddressError(UserError, ValueError):
    """``--live`` names an address that does not parse, or one the server cannot listen on (a port in
    use, a host that is not this machine's). One line, exit status 2."""


def parse_address(text: str) -> tuple[str, int]:
    """``HOST:PORT`` (``[::1]:PORT`` for IPv6; port 0 = any free port) as ``(host, port)``."""
    raw = text.strip()
    host, sep, port_text = raw.rpartition(":")
    if not sep or not host or not port_text:
        raise LiveAddressError(f"--live {text!r}: expected HOST:PORT, e.g. {DEFAULT}")
    if host.startswith("["):
        if not host.endswith("]") or len(host) < 3:
            raise LiveAddressError(f"--live {text!r}: an IPv6 host is written [ADDRESS]:PORT")
        host = host[1:-1]
    elif ":" in host:
        raise LiveAddressError(f"--live {text!r}: write an IPv6 host in brackets, [ADDRESS]:PORT")
    if not port_text.isdigit() or not 0 <= int(port_text) <= 65535:
        raise LiveAddressError(f"--live {text!r}: port {port_text!r} is not a number from 0 to 65535")
    if any(c.isspace() for c in host):
        raise LiveAddressError(f"--live {text!r}: bad host {host!r}")
    return host, int(port_text)


def url(host: str, port: int) -> str:
    """The ``ws://`` address a Foxglove client opens."""
    return f"ws://[{host}]:{port}" if ":" in host else f"ws://{host}:{port}"


def bind_problem(host: str, port: int, error: BaseException) -> LiveAddressError:
    """foxglove-sdk's bind failure (``FoxgloveError: Failed to bind port: Address already in use (os
    error 98)``) as one line naming the address."""
    text = str(error)
    reason = text.split("Failed to bind port:", 1)[-1].strip() if "Failed to bind port" in text else text
    return LiveAddressError(f"--live {host}:{port}: cannot listen there ({reason})")
