"""The zenoh session settings each program derives from a cell's ``zenoh`` section, in one place.

Three programs reach a cell: the runtime (the cell's own mode and endpoints), the one-shot clients of the
command line (``cautery estop``, ``cautery sim rearm``: a client connected to the cell's connect endpoints)
and the mock KUKA (a peer listening where the runtime connects). Each takes the cell's TLS files through
:meth:`runtime.cell_config.TlsConfig.session_files`, so no session made from a cell talks in plain text to a
TLS cell. None of them scouts by multicast unless the cell says so (the clients never do).
"""

from __future__ import annotations

import re

from hardware.zenoh_session import ZenohEndpoints, ZenohMode
from runtime.cell_config import ZenohConfig

__all__ = ["ADDRESS_IN_USE", "client_endpoints", "mock_endpoints", "runtime_endpoints"]

ADDRESS_IN_USE = re.compile(r"Address already in use|AddrInUse|os error 98", re.IGNORECASE)
"""Zenoh's words when a listen endpoint is taken (its error text: there is no error type for it)."""


def runtime_endpoints(z: ZenohConfig) -> ZenohEndpoints:
    """The runtime's zenoh session settings from the cell's ``zenoh`` section (explicit, no multicast)."""
    return ZenohEndpoints(
        mode=ZenohMode(z.mode),
        connect=tuple(z.connect),
        listen=tuple(z.listen),
        multicast_scouting=z.multicast_scouting,
        **z.tls.session_files(),
    )


def client_endpoints(z: ZenohConfig) -> ZenohEndpoints:
    """A one-shot command's session (``cautery estop``, ``cautery sim rearm``): a zenoh *client* of the cell's
    connect endpoints — what it publishes is forwarded by the node it connects to, a peer's would not be —
    listening nowhere, with the cell's TLS files.

    Raises:
        HardwareError: the cell has no connect endpoint (a listen-only cell: nothing to reach from here), or a
            TLS file named by the cell is gone.
    """
    return ZenohEndpoints(mode=ZenohMode.CLIENT, connect=tuple(z.connect), **z.tls.session_files())


def mock_endpoints(z: ZenohConfig, listen: list[str] | None = None) -> ZenohEndpoints:
    """The mock KUKA's session settings for a cell's ``zenoh`` section.

    ``listen`` (``cautery sim kuka --listen``) wins; else the cell's listen endpoints; else its connect
    endpoints (the ones the runtime will dial). The mock is a peer with no connect endpoints of its own; TLS
    files are taken from the cell.
    """
    eps = tuple(listen) if listen else (z.listen or z.connect)
    return ZenohEndpoints(
        mode=ZenohMode.PEER,
        connect=(),
        listen=tuple(eps),
        multicast_scouting=z.multicast_scouting,
        **z.tls.session_files(),
    )
