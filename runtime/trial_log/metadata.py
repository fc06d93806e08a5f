"""Names of the log's metadata records and attachments, and the rosbag2 metadata record.

A trial log carries (MCAP metadata records, each a ``str → str`` map):

* ``cautery.trial`` — written when the log is opened: the caller's metadata (trial id, cell, seed, software
  version, ...) and the writer's settings. Present in a killed log.
* ``cautery.attachment`` — one per attachment, right after it: name, media type, size, sha256.
* ``cautery.models`` — ``{role: sha256}`` of the model stack (when the caller logs it).
* ``cautery.trial_end`` — written by ``close()``: outcome, message counts per topic, drops. Absent in a killed
  log (the reader then reports ``closed_cleanly=False``).
* ``rosbag2`` — key ``serialized_metadata``: the YAML rosbag2 keeps in ``metadata.yaml``
  (``rosbag2_bagfile_information``, version 8, storage ``mcap``), so rosbag2 tools that read a lone ``.mcap``
  (Jazzy's storage plugin) or a bag directory rebuilt from it find topics, types, QoS and counts.
"""

from __future__ import annotations

from collections.abc import Mapping
from enum import Enum

import yaml

__all__ = [
    "LOG_FORMAT",
    "PROFILE",
    "MetadataName",
    "AttachmentName",
    "ROSBAG2_METADATA_KEY",
    "ROSBAG2_VERSION",
    "rosbag2_metadata_yaml",
]

LOG_FORMAT = "cautery-trial-log/1"
"""Value of ``log_format`` in ``cautery.trial``; bumped when the layout of the log changes."""

PROFILE = "ros2"
"""MCAP profile (rosbag2 and ``rosbags`` require it)."""

ROSBAG2_METADATA_KEY = "serialized_metadata"
ROSBAG2_VERSION = 8


class MetadataName(str, Enum):
    """Names of the log's metadata records."""

    TRIAL = "cautery.trial"
    ATTACHMENT = "cautery.attachment"
    MODELS = "cautery.models"
    TRIAL_END = "cautery.trial_end"
    RECOVERED = "cautery.recovered"
    ROSBAG2 = "rosbag2"


class AttachmentName(str, Enum):
    """Conventional names of the log's attachments."""

    CELL_CONFIG = "cell_config.yaml"
    CALIBRATION = "calibration.json"
    MODEL_MANIFEST = "model_manifest.json"


def rosbag2_metadata_yaml(
    file_name: str,
    start_ns: int,
    end_ns: int,
    topics: Mapping[str, tuple[str, str, str, int]],
    custom_data: Mapping[str, str] | None = None,
) -> str:
    """rosbag2's ``metadata.yaml`` text for a one-file MCAP bag.

    Args:
        file_name: the ``.mcap`` file's name (relative path inside the bag).
        start_ns, end_ns: first and last message log time [ns since the epoch].
        topics: ``{topic: (ROS type, offered_qos_profiles YAML, type hash, message count)}``.
        custom_data: free ``str → str`` entries (rosbag2 >= v6 ``custom_data``).
    """
    count = sum(t[3] for t in topics.values())
    duration = max(0, end_ns - start_ns) if count else 0
    start = start_ns if count else 0
    info = {
        "version": ROSBAG2_VERSION,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": count,
        "topics_with_message_count": [
            {
                "topic_metadata": {
                    "name": name,
                    "type": msg_type,
                    "serialization_format": "cdr",
                    "offered_qos_profiles": qos,
                    "type_description_hash": type_hash,
                },
                "message_count": n,
            }
            for name, (msg_type, qos, type_hash, n) in topics.items()
        ],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [file_name],
        "files": [
            {
                "path": file_name,
                "starting_time": {"nanoseconds_since_epoch": start},
                "duration": {"nanoseconds": duration},
                "message_count": count,
            }
        ],
        "custom_data": dict(custom_data or {}),
        "ros_distro": "",
    }
    return str(yaml.safe_dump({"rosbag2_bagfile_information": info}, sort_keys=False))
