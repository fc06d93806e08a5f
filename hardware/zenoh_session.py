"""Explicitly configured zenoh sessions: fixed endpoints, no scouting, optional mutual TLS.

Zenoh's defaults scout by UDP multicast, learn further peers by gossip from the ones they reach (and connect
to them), and listen on every interface; a cell must not rely on any of it: a session reaches exactly the
endpoints it is given. (Measured with gossip on: a session told to connect to ``tcp/127.0.0.1`` only also
connected, in plain text, to a peer that listened on another address and was connected to the same node.) The
config is built from an empty ``zenoh.Config`` by inserting, key by key: ``mode``, ``connect/endpoints``,
``listen/endpoints`` (an explicit empty list disables the default ``tcp/[::]:0`` listener of a peer),
``scouting/multicast/enabled``, ``scouting/gossip/enabled`` (false: always), and, with TLS,
``transport/link/tls/*`` with ``enable_mtls`` true, so that both sides authenticate with certificates signed
by the cell's CA. The mock listens; the runtime connects.

Two transmission settings are set on every session, for the 1 kHz control loop (whose thread calls ``put``):

* ``transport/link/tx/queue/size/real_time`` = :data:`TX_QUEUE_REAL_TIME` (zenoh's default: 2). Zenoh hands
  each message to its one ``tx`` thread, at the default scheduling; when that thread is not run for a while
  (a loaded machine), the real-time queue fills and the next ``put`` waits. With 8 entries an express
  1 kHz stream rides out an 8 ms stall of that thread without the control thread waiting at all.
* ``transport/link/tx/queue/congestion_control/drop/wait_before_drop`` = :data:`DROP_WAIT_US` [µs] (zenoh's
  default: 1000). A ``DROP`` publisher (the joint commands, the arm state) whose queue is full waits this
  long, then drops the message. The default 1 ms is a whole control period: measured on the 2-core CI
  machine, the command ``put`` took up to 1.03–1.05 ms in 5 of 7 runs of 30 s, a late cycle each time. A command
  dropped after 100 µs is one the arm never sees: it holds the last one it got (lbr_fri_ros2_stack's
  position controller re-applies it), and the next cycle's follows; the arm-side command watchdog and the
  loop's state watchdog stop the arm when that lasts. Messages that must not be dropped at the sender
  (e-stop, cautery commands) are sent with ``BLOCK``, which this setting does not touch: they wait for room
  in the queue (zenoh closes the link after ``block/wait_before_close``, 5 s by default). ``BLOCK`` is about
  the local queue only; it does not confirm delivery.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from enum import Enum
from pathlib import Path

import zenoh

from hardware.errors import HardwareError
from hardware.value_checks import enum_member, safe_repr

__all__ = [
    "DROP_WAIT_US",
    "TX_QUEUE_REAL_TIME",
    "ZenohMode",
    "ZenohEndpoints",
    "endpoint_set_problem",
    "zenoh_config",
    "open_session",
    "put_blocking",
]

TX_QUEUE_REAL_TIME = 8
"""Entries of each link's real-time transmission queue (zenoh's default 2; see the module docstring)."""

DROP_WAIT_US = 100
"""[µs] a full queue holds a ``DROP`` publisher's ``put`` this long before dropping (zenoh's default 1000)."""

_ENDPOINT = re.compile(r"(tcp|udp|tls|quic|unixsock-stream)/\S+")  # fullmatch: no spaces, no newline
_SECURE = ("tls/", "quic/")


class ZenohMode(str, Enum):
    """Zenoh session mode (a router is never started by this project)."""

    PEER = "peer"
    CLIENT = "client"


@dataclass(frozen=True)
class ZenohEndpoints:
    """The endpoints and security of one zenoh session.

    Attributes:
        mode: ``peer`` or ``client``.
        connect: endpoints to connect to, e.g. ``("tcp/127.0.0.1:7447",)``.
        listen: endpoints to listen on (the mock KUKA listens; the runtime usually does not).
        multicast_scouting: UDP multicast discovery; keep False on a cell.
        tls_root_ca, tls_cert, tls_key: PEM files for mutual TLS (all three or none). With TLS every endpoint
            must be ``tls/`` or ``quic/``; without it ``tls/``/``quic/`` endpoints are refused.
    """

    mode: ZenohMode = ZenohMode.PEER
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    multicast_scouting: bool = False
    tls_root_ca: Path | None = None
    tls_cert: Path | None = None
    tls_key: Path | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "mode", enum_member("zenoh mode", self.mode, ZenohMode))
        for name in ("connect", "listen"):
            value = getattr(self, name)
            if isinstance(value, (str, bytes)):
                raise HardwareError(f"zenoh {name} must be a tuple of endpoints, got the string {value!r}")
            try:
                eps = tuple(value)
            except TypeError:
                raise HardwareError(
                    f"zenoh {name} must be a tuple of endpoint strings, got {safe_repr(value)}"
                ) from None
            for ep in eps:
                if not isinstance(ep, str) or not _ENDPOINT.fullmatch(ep):
                    raise HardwareError(
                        f"zenoh {name} endpoint {ep!r} is not valid; expected <proto>/<address>, "
                        "proto one of tcp, udp, tls, quic, unixsock-stream (e.g. 'tcp/127.0.0.1:7447')"
                    )
            object.__setattr__(self, name, eps)
        if not isinstance(self.multicast_scouting, bool):
            raise HardwareError(f"multicast_scouting must be a bool, got {self.multicast_scouting!r}")
        tls = {"tls_root_ca": self.tls_root_ca, "tls_cert": self.tls_cert, "tls_key": self.tls_key}
        given = {k: v for k, v in tls.items() if v is not None}
        if given and len(given) != 3:
            missing = sorted(set(tls) - set(given))
            raise HardwareError(f"mutual TLS needs root CA, certificate and key; missing {missing}")
        for k, v in given.items():
            if not isinstance(v, (str, Path)):
                raise HardwareError(f"zenoh {k} must be a path to a PEM file, got {safe_repr(v)}")
            p = Path(v)
            if not p.is_file():
                raise HardwareError(f"zenoh {k}: file {str(p)!r} does not exist")
            object.__setattr__(self, k, p)
        problem = endpoint_set_problem(self.mode, self.connect, self.listen, tls=bool(given))
        if problem is not None:
            raise HardwareError(f"zenoh endpoints: {problem}")

    @property
    def tls(self) -> bool:
        """True when mutual TLS is configured."""
        return self.tls_root_ca is not None


def endpoint_set_problem(
    mode: ZenohMode | str, connect: tuple[str, ...], listen: tuple[str, ...], tls: bool
) -> str | None:
    """What is wrong with a session's set of endpoints (syntax checked already), or None.

    The rules a session is opened under, kept in one place for :class:`ZenohEndpoints` and the cell
    configuration's ``zenoh`` section (which refuses a file at load, before any device is touched): at least
    one endpoint (there is no scouting to find a peer); a client connects somewhere; with mutual TLS every
    endpoint is ``tls/`` or ``quic/`` (a ``tcp/`` one would carry commands in plain text beside the secured
    ones); without it none is (they cannot be opened without the certificates).

    Args:
        mode: ``peer`` or ``client``.
        connect, listen: endpoint strings, e.g. ``("tcp/127.0.0.1:7447",)``.
        tls: mutual TLS is configured.
    """
    if not connect and not listen:
        return (
            "neither connect nor listen given; without multicast scouting the session would reach nobody "
            "(give e.g. connect=('tcp/127.0.0.1:7447',))"
        )
    if str(getattr(mode, "value", mode)) == ZenohMode.CLIENT.value and not connect:
        return "client mode needs at least one connect endpoint, got none"
    endpoints = tuple(connect) + tuple(listen)
    if tls:
        plain = [e for e in endpoints if not e.startswith(_SECURE)]
        if plain:
            return f"TLS is configured but endpoints {plain} are not tls/ or quic/ (they would be plain text)"
    else:
        secure = [e for e in endpoints if e.startswith(_SECURE)]
        if secure:
            return f"endpoints {secure} need TLS but its root CA, certificate and key are not given"
    return None


def zenoh_config(ep: ZenohEndpoints) -> zenoh.Config:
    """The explicit ``zenoh.Config`` of ``ep`` (see the module docstring for the keys set)."""
    inserts: list[tuple[str, object]] = [
        ("mode", ep.mode.value),
        ("connect/endpoints", list(ep.connect)),
        ("listen/endpoints", list(ep.listen)),
        ("scouting/multicast/enabled", ep.multicast_scouting),
        ("scouting/gossip/enabled", False),
        ("transport/link/tx/queue/size/real_time", TX_QUEUE_REAL_TIME),
        ("transport/link/tx/queue/congestion_control/drop/wait_before_drop", DROP_WAIT_US),
    ]
    if ep.tls:
        ca, cert, key = str(ep.tls_root_ca), str(ep.tls_cert), str(ep.tls_key)
        inserts += [
            ("transport/link/tls/root_ca_certificate", ca),
            ("transport/link/tls/enable_mtls", True),
            ("transport/link/tls/listen_certificate", cert),
            ("transport/link/tls/listen_private_key", key),
            ("transport/link/tls/connect_certificate", cert),
            ("transport/link/tls/connect_private_key", key),
            ("transport/link/tls/verify_name_on_connect", True),
        ]
    config = zenoh.Config()
    for key_path, value in inserts:
        try:
            config.insert_json5(key_path, json.dumps(value))
        except Exception as e:  # zenoh.ZError
            raise HardwareError(f"zenoh config: cannot set {key_path} = {value!r}: {e}") from e
    return config


def open_session(ep: ZenohEndpoints) -> zenoh.Session:
    """Open a zenoh session configured exactly by ``ep``.

    Raises ``HardwareError`` when zenoh refuses (e.g. the listen port is taken, or a client cannot reach any
    connect endpoint). A peer whose connect endpoints are not up yet opens and keeps retrying in the
    background.
    """
    config = zenoh_config(ep)
    try:
        return zenoh.open(config)
    except Exception as e:  # zenoh.ZError
        raise HardwareError(
            f"zenoh session ({ep.mode.value}, connect={list(ep.connect)}, listen={list(ep.listen)}) "
            f"failed to open: {e}"
        ) from e


def put_blocking(session: zenoh.Session, key: str, payload: bytes) -> None:
    """One ``put`` that a congested link does not drop at the sender: ``BLOCK`` congestion control (it waits
    for room in the queue instead of giving up after :data:`DROP_WAIT_US`), real-time priority, express (not
    batched). Not a delivery confirmation.

    For rare messages that must arrive (the e-stop); never for a stream sent from the control loop.

    Raises:
        HardwareError: zenoh refused the put (naming the key).
    """
    try:
        session.put(
            key,
            payload,
            congestion_control=zenoh.CongestionControl.BLOCK,
            priority=zenoh.Priority.REAL_TIME,
            express=True,
        )
    except Exception as e:  # zenoh.ZError
        raise HardwareError(f"zenoh put on {key!r} failed: {e}") from e
