"""rosbag2-compatible bags without ROS: MCAP writing (mcap) and reading (rosbags), metadata.yaml v9.

A bag is a directory ``<name>/`` holding ``<name>_0.mcap`` and ``metadata.yaml`` (rosbag2
format version 9), so ``ros2 bag info``, rosbags and Foxglove open it:

* MCAP profile ``ros2``; one schema per message type, encoding ``ros2msg``: the type's ``.msg``
  text followed by every dependency as ``=====...\\nMSG: pkg/Type\\n<text>`` (rosbag2's own layout),
  read from ``<prefix>/share/<pkg>/msg/<Type>.msg`` of the ROS packages installed in this Python
  environment; messages are CDR (as rclpy serialises them);
* each channel's metadata carries ``offered_qos_profiles`` (YAML) and ``topic_type_hash``
  (RIHS01, from the type's ``.json`` type description) exactly as metadata.yaml lists them
  (rosbags refuses a bag whose two copies differ);
* chunks of about 1 MB, zstd-compressed: a writer that dies loses at most the open chunk; every
  chunk carries its CRC and the data section one too (rps3.bag_repair.check_bag verifies both);
* ``custom_data`` in metadata.yaml (and an MCAP metadata record ``rps3``) carries the run's
  configuration, so ``rps3 analyze`` needs nothing but the bag.

Segments (issue 5): a recorder restarted after its predecessor died finds the bag directory taken
and continues the recording in a new bag beside it, ``<bag>.1``, then ``<bag>.2``...
(:func:`next_segment`); each segment is a complete rosbag2 bag of its own (its own
metadata.yaml and run configuration), the dead writer's one once ``rps3 faults repair`` has
rebuilt it. :func:`recording_segments` lists them in order and :func:`read_recording` reads them
one after the other as one recording.

No rclpy import here: the recorder node feeds :class:`BagWriter` with serialised messages.
"""
from __future__ import annotations

import json
import os
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path

import yaml

SEPARATOR = "=" * 80
INFINITE = {"sec": 9223372036, "nsec": 854775807}      # RMW_DURATION_INFINITE as rosbag2 writes it
CHANNEL_METADATA = "rps3_channel"     # MCAP metadata record repeating one channel's definition
ROS_DISTRO = "jazzy"
BUILTIN_TYPES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
                 "int32", "uint32", "int64", "uint64", "string", "wstring"}


class BagError(ValueError):
    """A bag could not be written or read; the message says which file and why."""


# ---- message definitions ------------------------------------------------------------------------
def share_directories() -> list[Path]:
    """Where ROS packages' share/ directories live: AMENT_PREFIX_PATH, then this Python's prefix."""
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes += [sys.prefix, os.environ.get("VIRTUAL_ENV", "")]
    out, seen = [], set()
    for prefix in prefixes:
        share = Path(prefix) / "share"
        if prefix and share.is_dir() and share not in seen:
            seen.add(share)
            out.append(share)
    return out


def _interface_file(type_name: str, suffix: str) -> Path:
    package, _, name = type_name.partition("/msg/")
    if not name:
        raise BagError(f"message type {type_name!r}: expected 'package/msg/Type'")
    for share in share_directories():
        path = share / package / "msg" / f"{name}{suffix}"
        if path.is_file():
            return path
    raise BagError(f"message type {type_name}: no {name}{suffix} under share/{package}/msg/ in "
                   f"{', '.join(map(str, share_directories())) or 'no share directory'}")


def _dependencies(text: str, package: str) -> list[str]:
    deps = []
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        field_type = line.split()[0]
        base = re.sub(r"\[.*?\]$", "", field_type)
        base = re.sub(r"<=\d+$", "", base)
        if base in BUILTIN_TYPES or base.startswith(("string<", "wstring<")):
            continue
        if "/" in base:
            pkg, name = base.split("/")[0], base.split("/")[-1]
        else:
            pkg, name = package, base
        deps.append(f"{pkg}/msg/{name}")
    return deps


def message_definition(type_name: str) -> str:
    """rosbag2's ros2msg schema text: the type's .msg, then each dependency once, depth first."""
    main = _interface_file(type_name, ".msg").read_text()
    parts, seen = [main], {type_name}
    stack = list(reversed(_dependencies(main, type_name.split("/")[0])))
    while stack:
        dep = stack.pop()
        if dep in seen:
            continue
        seen.add(dep)
        text = _interface_file(dep, ".msg").read_text()
        parts.append(f"{SEPARATOR}\nMSG: {dep.replace('/msg/', '/')}\n{text}")
        stack.extend(reversed(_dependencies(text, dep.split("/")[0])))
    return "\n".join(p.rstrip("\n") for p in parts) + "\n"


def type_hash(type_name: str) -> str:
    """RIHS01 hash of a message type (from its generated type-description JSON)."""
    data = json.loads(_interface_file(type_name, ".json").read_text())
    for entry in data.get("type_hashes", []):
        if entry.get("type_name") == type_name:
            return entry["hash_string"]
    raise BagError(f"message type {type_name}: no type hash in its .json description")


def qos_profile_dict(reliability: str, durability: str, depth: int) -> dict:
    """One offered QoS profile as metadata.yaml v9 lists it."""
    return {"history": "keep_last", "depth": int(depth), "reliability": reliability,
            "durability": durability, "deadline": dict(INFINITE), "lifespan": dict(INFINITE),
            "liveliness": "automatic", "liveliness_lease_duration": dict(INFINITE),
            "avoid_ros_namespace_conventions": False}


# ---- writing -------------------------------------------------------------------------------------
@dataclass
class _Topic:
    name: str
    type: str
    qos: list
    type_hash: str
    channel: int
    count: int = 0


@dataclass
class BagWriter:
    """Writes one rosbag2 bag directory; :meth:`close` writes metadata.yaml (call it even on error).

    ``write`` takes the CDR bytes and the receive time (ns since the epoch, rosbag2's log time).
    """
    path: Path
    chunk_size: int = 1 << 20
    custom_data: dict = field(default_factory=dict)

    def __post_init__(self):
        from mcap.writer import CompressionType, Writer
        self.path = Path(self.path)
        if self.path.exists():
            raise BagError(f"bag {self.path}: already exists (choose another name)")
        try:
            self.path.mkdir(parents=True)
            self.file_name = f"{self.path.name}_0.mcap"
            self._stream = open(self.path / self.file_name, "wb")
        except OSError as exc:
            raise BagError(f"bag {self.path}: cannot be written ({exc.strerror})") from None
        # data-section CRC on: a flipped bit outside the chunks (metadata, indexes) is found too
        self._writer = Writer(self._stream, chunk_size=self.chunk_size,
                              compression=CompressionType.ZSTD, enable_data_crcs=True)
        self._writer.start(profile="ros2", library="rps3")
        self._schemas: dict[str, int] = {}
        self._topics: dict[str, _Topic] = {}
        self._first = None
        self._last = None
        self._closed = False

    def add_topic(self, name: str, type_name: str, qos: list[dict]) -> None:
        if name in self._topics:
            return
        definition = message_definition(type_name)
        if type_name not in self._schemas:
            self._schemas[type_name] = self._writer.register_schema(
                name=type_name, encoding="ros2msg", data=definition.encode())
        digest = type_hash(type_name)
        qos_text = yaml.safe_dump(qos, default_flow_style=False, sort_keys=False).strip()
        channel_metadata = {"offered_qos_profiles": qos_text, "topic_type_hash": digest}
        channel = self._writer.register_channel(
            topic=name, message_encoding="cdr", schema_id=self._schemas[type_name], metadata=channel_metadata)
        # the Schema and Channel records go into the open chunk; this copy, a top-level record written
        # now, lets a bag without its summary (a writer that died) decode a channel whose first chunk
        # is corrupt (rps3.bag_repair)
        self._writer.add_metadata(CHANNEL_METADATA, {
            "id": str(channel), "topic": name, "message_encoding": "cdr",
            "metadata": json.dumps(channel_metadata), "schema_id": str(self._schemas[type_name]),
            "schema_name": type_name, "schema_encoding": "ros2msg", "schema_data": definition})
        self._topics[name] = _Topic(name, type_name, qos, digest, channel)

    def write(self, topic: str, log_time_ns: int, data: bytes) -> None:
        entry = self._topics[topic]
        self._writer.add_message(entry.channel, log_time=log_time_ns, data=data,
                                 publish_time=log_time_ns, sequence=entry.count)
        entry.count += 1
        if self._first is None:
            self._first = log_time_ns
        self._last = log_time_ns if self._last is None else max(self._last, log_time_ns)

    def record_custom_data(self) -> None:
        """Write ``custom_data`` into the file now (an MCAP metadata record ``rps3``), not only at
        :meth:`close`: a writer killed later leaves it for the repair (rps3.bag_repair), which
        takes the last such record; the summary at close repeats it."""
        self._writer.add_metadata("rps3", {k: json.dumps(v) for k, v in self.custom_data.items()})

    @property
    def counts(self) -> dict[str, int]:
        return {name: t.count for name, t in self._topics.items()}

    def close(self) -> Path:
        if self._closed:
            return self.path
        self._closed = True
        metadata = self.metadata()
        self._writer.add_metadata("rps3", {k: json.dumps(v) for k, v in self.custom_data.items()})
        self._writer.finish()
        self._stream.close()
        (self.path / "metadata.yaml").write_text(yaml.safe_dump(metadata, sort_keys=False))
        return self.path

    def metadata(self) -> dict:
        first = self._first or 0
        duration = (self._last - first) if self._last is not None else 0
        total = sum(t.count for t in self._topics.values())
        return {"rosbag2_bagfile_information": {
            "version": 9,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": first},
            "message_count": total,
            "topics_with_message_count": [
                {"topic_metadata": {"name": t.name, "type": t.type, "serialization_format": "cdr",
                                    "offered_qos_profiles": t.qos, "type_description_hash": t.type_hash},
                 "message_count": t.count}
                for t in self._topics.values()],
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [self.file_name],
            "files": [{"path": self.file_name, "starting_time": {"nanoseconds_since_epoch": first},
                       "duration": {"nanoseconds": duration}, "message_count": total}],
            "custom_data": {k: json.dumps(v, sort_keys=True) for k, v in self.custom_data.items()},
            "ros_distro": ROS_DISTRO,
        }}


# ---- segments ------------------------------------------------------------------------------------
def segment_path(path: Path, index: int) -> Path:
    """Segment ``index`` of the recording started at ``path``: ``path`` itself for 0, else
    ``<path>.<index>`` beside it."""
    path = Path(path)
    return path if index == 0 else path.with_name(f"{path.name}.{index}")


def recording_segments(path: Path) -> list[Path]:
    """``path`` and the segments that continue it, in order, up to the first one missing."""
    out = []
    while segment_path(path, len(out)).exists():
        out.append(segment_path(path, len(out)))
    return out


def next_segment(path: Path) -> tuple[Path, int]:
    """(directory, index) where a recorder asked for ``path`` writes: ``path`` if it is free, else
    the first free segment after the ones already there."""
    index = len(recording_segments(path))
    return segment_path(path, index), index


def read_recording(path: Path, topics=None):
    """:func:`read_messages` over every segment of the recording started at ``path``, in order."""
    segments = recording_segments(path)
    if not segments:
        raise BagError(f"bag {path}: no such directory")
    for segment in segments:
        yield from read_messages(segment, topics)


# ---- reading -------------------------------------------------------------------------------------
def read_metadata(path: Path) -> dict:
    path = Path(path)
    meta = path / "metadata.yaml"
    if not meta.is_file():
        raise BagError(f"bag {path}: no metadata.yaml (not a rosbag2 directory, or its writer died "
                       f"before closing it)")
    try:
        info = yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]
    except (yaml.YAMLError, KeyError, TypeError) as exc:
        raise BagError(f"bag {path}: metadata.yaml is not rosbag2 metadata ({exc})") from None
    return info


def custom_data(path: Path) -> dict:
    """The run configuration the recorder embedded (values decoded from JSON)."""
    raw = read_metadata(path).get("custom_data") or {}
    return {k: json.loads(v) for k, v in raw.items()}


def read_messages(path: Path, topics=None):
    """Yield (topic, log_time_ns, message) for every message (decoded by rosbags, no ROS needed).

    Message objects have the ROS field names (``msg.header.stamp.sec``, ``msg.position``...), so
    rps3_msgs_py.convert reads them as it reads rclpy messages.
    """
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    path = Path(path)
    read_metadata(path)
    try:
        with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
            connections = [x for x in reader.connections if topics is None or x.topic in topics]
            for connection, timestamp, raw in reader.messages(connections=connections):
                yield connection.topic, timestamp, reader.deserialize(raw, connection.msgtype)
    except Exception as exc:
        if isinstance(exc, BagError):
            raise
        raise BagError(f"bag {path}: {type(exc).__name__}: {exc}") from exc
