"""The QoS profile a topic is recorded with, serialised as rosbag2 writes ``offered_qos_profiles``.

rosbag2 (``rosbag2_storage_mcap``) stores, in the ``offered_qos_profiles`` entry of each MCAP channel's
metadata, a YAML list of the publishers' QoS profiles. We write one profile per topic in the integer-enum
form of rosbag2 metadata version <= 8 (Humble), which every rosbag2 reader and ``rosbags`` parse:
history 1 KEEP_LAST, reliability 1 RELIABLE / 2 BEST_EFFORT, durability 1 TRANSIENT_LOCAL / 2 VOLATILE,
liveliness 1 AUTOMATIC, and rmw's "infinite" durations (2^63 - 1 ns, written as sec 9223372036,
nsec 854775807).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import yaml

from runtime.trial_log.errors import InvalidLogInput

__all__ = ["Reliability", "Durability", "QosProfile", "INFINITE_SEC", "INFINITE_NSEC"]

INFINITE_SEC = 9_223_372_036
"""rmw's infinite duration, seconds part (``RMW_DURATION_INFINITE`` = 2^63 - 1 ns)."""
INFINITE_NSEC = 854_775_807
"""rmw's infinite duration, nanoseconds part."""

_KEEP_LAST = 1
_LIVELINESS_AUTOMATIC = 1


class Reliability(IntEnum):
    """rmw reliability policy (values as rosbag2 writes them)."""

    RELIABLE = 1
    BEST_EFFORT = 2


class Durability(IntEnum):
    """rmw durability policy (values as rosbag2 writes them)."""

    TRANSIENT_LOCAL = 1
    VOLATILE = 2


@dataclass(frozen=True)
class QosProfile:
    """QoS of one recorded topic.

    Attributes:
        depth: history depth (KEEP_LAST), >= 1.
        reliability: reliable or best effort.
        durability: volatile, or transient local (latched, e.g. ``/tf_static``).
    """

    depth: int = 10
    reliability: Reliability = Reliability.RELIABLE
    durability: Durability = Durability.VOLATILE

    def __post_init__(self) -> None:
        if isinstance(self.depth, bool) or not isinstance(self.depth, int) or not 1 <= self.depth <= 100_000:
            raise InvalidLogInput("qos.depth", repr(self.depth), "an int within [1, 100000]")
        if not isinstance(self.reliability, Reliability):
            raise InvalidLogInput("qos.reliability", repr(self.reliability), f"one of {list(Reliability)}")
        if not isinstance(self.durability, Durability):
            raise InvalidLogInput("qos.durability", repr(self.durability), f"one of {list(Durability)}")

    def as_dict(self) -> dict[str, object]:
        """The profile as one entry of rosbag2's ``offered_qos_profiles`` list."""
        infinite = {"sec": INFINITE_SEC, "nsec": INFINITE_NSEC}
        return {
            "history": _KEEP_LAST,
            "depth": self.depth,
            "reliability": int(self.reliability),
            "durability": int(self.durability),
            "deadline": dict(infinite),
            "lifespan": dict(infinite),
            "liveliness": _LIVELINESS_AUTOMATIC,
            "liveliness_lease_duration": dict(infinite),
            "avoid_ros_namespace_conventions": False,
        }

    def offered_qos_profiles(self) -> str:
        """The YAML text rosbag2 stores in a channel's ``offered_qos_profiles`` metadata entry."""
        return str(yaml.safe_dump([self.as_dict()], sort_keys=False)).strip()
