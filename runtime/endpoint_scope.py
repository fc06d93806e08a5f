"""Whether a zenoh endpoint stays on this machine (dependency-free: the cell config and the CLI's motion gate
use it without importing zenoh).

A cell reaches the arm, the cautery and the e-stop over these endpoints; one that leaves the machine is a
network anyone on it may speak on: a real cell then needs mutual TLS (:mod:`runtime.cell_config`), and
``--yes`` is refused (:mod:`runtime.cli.motion_gate`).
"""

from __future__ import annotations

import ipaddress
from collections.abc import Iterable

__all__ = ["is_loopback_endpoint", "non_loopback_endpoints"]


def is_loopback_endpoint(endpoint: str) -> bool:
    """True when a zenoh endpoint (``tcp/127.0.0.1:7447``, ``tcp/[::1]:7447``, ``unixsock-stream//tmp/s``)
    stays on this machine. Host names other than ``localhost`` count as leaving it (fail closed)."""
    proto, sep, rest = endpoint.partition("/")
    if not sep:
        return False
    if proto.startswith("unixsock"):
        return True
    address = rest.split("#", 1)[0].split("?", 1)[0]
    host = address.rsplit(":", 1)[0] if ":" in address else address
    host = host.strip("[]")
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def non_loopback_endpoints(endpoints: Iterable[str]) -> list[str]:
    """The endpoints of ``endpoints`` that leave this machine (see :func:`is_loopback_endpoint`)."""
    return [e for e in endpoints if not is_loopback_endpoint(e)]
