"""Recording that survives (issue 5): read what a dead writer left, repair the bag, check the disk.

A recorder killed with SIGKILL leaves ``<bag>/<bag>_0.mcap`` without its summary section and
footer (and often no ``metadata.yaml``): the last chunk may be cut anywhere. Every complete
top-level MCAP record before that point is still good, and :mod:`mcap`'s records are framed
(opcode, length), so the readable part is exactly the records whose framing and content check
out:

* :func:`scan_mcap` walks the top-level records of the raw bytes, parses each with mcap's
  :class:`~mcap.stream_reader.StreamReader` (CRCs checked), opens chunks, and stops cleanly at the
  first record that is cut short; a chunk whose content is corrupt (CRC or decompression) is
  skipped - its framing still says where the next record starts - and reported with its offset.
* :func:`read_tolerant` yields every readable message and then raises :class:`BagDamaged`
  naming the file, the byte offset and what was wrong there.
* :func:`repair_bag` writes a complete MCAP (chunked, indexed, with summary and footer) from what
  survives, keeps the damaged file beside it, and rebuilds ``metadata.yaml`` (rosbag2 version 9)
  with :class:`rps3.bag.BagWriter`'s own metadata layout, the QoS profiles and type hashes taken
  from each channel's metadata so the two copies agree (rosbags matches them).
* :func:`repair_recording` does that for every segment of a recording (rps3.bag: a restarted
  recorder continues in ``<bag>.1``, ``<bag>.2``...) whose writer did not finish, and leaves the
  finished ones alone.
* :func:`check_writable` refuses, at the start, a bag directory that cannot be written or a disk
  with less free space than asked for.
"""
from __future__ import annotations

import io
import json
import os
import shutil
import struct
import tempfile
import types
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from .bag import BagError, BagWriter, _Topic

MAGIC = b"\x89MCAP0\r\n"
_RECORD_HEADER = 9            # opcode (1) + length (8)


class BagDamaged(BagError):
    """Part of a bag could not be read; ``path`` and ``offset`` say where, ``reason`` why."""

    def __init__(self, path, offset: int, reason: str, messages_read: int):
        super().__init__(f"{path}: {reason} at byte offset {offset} "
                         f"({messages_read} messages readable before and around it)")
        self.path = Path(path)
        self.offset = offset
        self.reason = reason
        self.messages_read = messages_read


@dataclass
class Damage:
    offset: int
    reason: str
    fatal: bool          # True: nothing after this offset could be read


@dataclass
class ScanResult:
    """What survives in one MCAP file."""
    path: Path
    size: int
    schemas: dict = field(default_factory=dict)      # id -> mcap Schema
    channels: dict = field(default_factory=dict)     # id -> mcap Channel
    messages: list = field(default_factory=list)     # mcap Message, in file order
    metadata: list = field(default_factory=list)     # mcap Metadata records
    readable_until: int = 0                          # end of the last good record (bytes)
    complete: bool = False                           # a footer was reached
    damage: list = field(default_factory=list)       # Damage, in file order

    @property
    def bytes_lost(self) -> int:
        """Bytes after the last readable record plus the skipped corrupt chunks."""
        return self.size - self.readable_until + sum(getattr(d, "length", 0) for d in self.damage)


@dataclass
class _SkippedChunk(Damage):
    length: int = 0


@dataclass
class RepairReport:
    path: Path
    repaired_file: Path
    damaged_file: Path | None
    messages: dict                 # topic -> messages recovered
    last_timestamp_ns: int | None
    bytes_lost: int
    damage: list

    @property
    def total_messages(self) -> int:
        return sum(self.messages.values())

    def summary(self) -> str:
        lines = [f"repaired {self.path}: {self.total_messages} messages on {len(self.messages)} topics, "
                 f"{self.bytes_lost} bytes lost"]
        lines += [f"  {topic}: {count}" for topic, count in self.messages.items()]
        if self.last_timestamp_ns is not None:
            lines.append(f"  last message at {self.last_timestamp_ns} ns")
        lines += [f"  at byte {d.offset}: {d.reason}" for d in self.damage]
        return "\n".join(lines)


def _opcode_name(opcode: int) -> str:
    from mcap.opcode import Opcode
    try:
        return Opcode(opcode).name
    except ValueError:
        return f"unknown opcode 0x{opcode:02x}"


def _parse_record(data: bytes):
    """One framed top-level record through mcap's StreamReader (CRCs validated)."""
    from mcap.stream_reader import StreamReader
    reader = StreamReader(io.BytesIO(data), skip_magic=True, emit_chunks=True, validate_crcs=True)
    return next(iter(reader.records), None)


def scan_mcap(path: str | Path) -> ScanResult:
    """Every record of ``path`` that survives (see the module docstring)."""
    from mcap.records import Attachment, Channel, Chunk, DataEnd, Footer, Message, Metadata, Schema
    from mcap.stream_reader import breakup_chunk

    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise BagError(f"{path}: cannot be read ({exc.strerror})") from None
    result = ScanResult(path, len(data))
    if data[:len(MAGIC)] != MAGIC:
        result.damage.append(Damage(0, "not an MCAP file (no magic bytes)", True))
        return result
    pos = result.readable_until = len(MAGIC)

    def take(record):
        if isinstance(record, Schema):
            result.schemas[record.id] = record
        elif isinstance(record, Channel):
            result.channels[record.id] = record
        elif isinstance(record, Message):
            result.messages.append(record)

    while pos < len(data):
        if pos + _RECORD_HEADER > len(data):
            result.damage.append(Damage(pos, f"file ends inside a record header "
                                             f"({len(data) - pos} of {_RECORD_HEADER} bytes)", True))
            break
        opcode, length = struct.unpack_from("<BQ", data, pos)
        end = pos + _RECORD_HEADER + length
        if end > len(data):
            result.damage.append(Damage(
                pos, f"{_opcode_name(opcode)} record cut short: declares {length} bytes, "
                     f"{len(data) - pos - _RECORD_HEADER} present (truncated file or corrupt length)",
                True))
            break
        try:
            record = _parse_record(data[pos:end])
        except Exception as exc:    # mcap raises struct.error, ValueError, its own errors...
            record = exc
        if isinstance(record, Exception):
            if opcode == 0x06:      # a chunk: its framing is sound, skip to the next record
                result.damage.append(_SkippedChunk(pos, f"corrupt Chunk ({record})", False,
                                                   end - pos))
                pos = result.readable_until = end
                continue
            result.damage.append(Damage(pos, f"corrupt {_opcode_name(opcode)} record ({record})", True))
            break
        if isinstance(record, Chunk):
            try:
                inner = breakup_chunk(record, validate_crc=True)
            except Exception as exc:
                result.damage.append(_SkippedChunk(pos, f"corrupt Chunk content ({exc})", False, end - pos))
                pos = result.readable_until = end
                continue
            for item in inner:
                take(item)
        elif isinstance(record, Metadata):
            result.metadata.append(record)
        elif isinstance(record, Footer):
            result.complete = True
            result.readable_until = end
            break
        elif isinstance(record, (Attachment, DataEnd)):
            pass
        else:
            take(record)
        pos = result.readable_until = end
    return result


def _bag_files(path: Path) -> list[Path]:
    if path.is_file():
        return [path]
    if not path.is_dir():
        raise BagError(f"bag {path}: no such file or directory")
    meta = path / "metadata.yaml"
    if meta.is_file():
        try:
            info = yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]
            files = [path / Path(p).name for p in info["relative_file_paths"]]
            if all(f.is_file() for f in files):
                return files
        except (yaml.YAMLError, KeyError, TypeError):
            pass                 # a half-written metadata.yaml: fall back to the files present
    files = sorted(path.glob("*.mcap"))
    if not files:
        raise BagError(f"bag {path}: no .mcap file in it")
    return files


def read_tolerant(path: str | Path):
    """Yield ``(topic, log_time_ns, data, channel, schema)`` for every readable message of a bag
    directory or .mcap file, in file order; then raise :class:`BagDamaged` (file, offset, reason)
    if anything could not be read."""
    first_damage = None
    count = 0
    for file in _bag_files(Path(path)):
        scan = scan_mcap(file)
        for message in scan.messages:
            channel = scan.channels.get(message.channel_id)
            if channel is None:
                continue
            count += 1
            yield (channel.topic, message.log_time, message.data, channel,
                   scan.schemas.get(channel.schema_id))
        if not scan.complete and not scan.damage:
            scan.damage.append(Damage(scan.readable_until, "file ends without its summary and footer "
                                                           "(the writer did not finish)", True))
        if scan.damage and first_damage is None:
            first_damage = (file, scan.damage[0])
    if first_damage is not None:
        file, damage = first_damage
        raise BagDamaged(file, damage.offset, damage.reason, count)


# ---- repair ---------------------------------------------------------------------------------------

def _qos_of(channel) -> list:
    text = channel.metadata.get("offered_qos_profiles", "")
    if not text:
        return []
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError:
        return []
    return value if isinstance(value, list) else []


def _custom_data(metadata_records) -> dict:
    out = {}
    for record in metadata_records:
        if record.name != "rps3":
            continue
        for key, value in record.metadata.items():
            try:
                out[key] = json.loads(value)
            except json.JSONDecodeError:
                out[key] = value
    return out


def repair_bag(path: str | Path, chunk_size: int = 1 << 20) -> RepairReport:
    """Rebuild a bag whose writer died: a complete .mcap from what survives, and metadata.yaml.

    ``path`` is the bag directory (or a lone .mcap, which then gets a directory's metadata.yaml
    beside it). The damaged file is kept as ``<name>.damaged``; the repaired one takes its name.
    Messages whose channel record was lost are dropped (they cannot be decoded).
    """
    from mcap.writer import CompressionType, Writer

    path = Path(path)
    files = _bag_files(path)
    if len(files) != 1:
        raise BagError(f"bag {path}: {len(files)} .mcap files; repair handles one-file bags")
    source = files[0]
    directory = source.parent
    scan = scan_mcap(source)
    if scan.damage and scan.damage[0].offset == 0:
        raise BagDamaged(source, 0, scan.damage[0].reason, 0)

    tmp = source.with_name(source.name + ".repairing")
    counts: dict[str, int] = {channel.topic: 0 for channel in scan.channels.values()}
    first = last = None
    topics: dict[str, _Topic] = {}
    with open(tmp, "wb") as stream:
        writer = Writer(stream, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        writer.start(profile="ros2", library="rps3 bag_repair")
        schema_ids, channel_ids = {}, {}
        for schema in scan.schemas.values():
            schema_ids[schema.id] = writer.register_schema(schema.name, schema.encoding, schema.data)
        for channel in scan.channels.values():
            channel_ids[channel.id] = writer.register_channel(
                channel.topic, channel.message_encoding, schema_id=schema_ids.get(channel.schema_id, 0),
                metadata=dict(channel.metadata))
            schema = scan.schemas.get(channel.schema_id)
            if channel.topic not in topics:
                topics[channel.topic] = _Topic(
                    channel.topic, schema.name if schema is not None else "", _qos_of(channel),
                    channel.metadata.get("topic_type_hash", ""), channel_ids[channel.id])
        for message in scan.messages:
            channel = scan.channels.get(message.channel_id)
            if channel is None:
                continue
            writer.add_message(channel_ids[channel.id], log_time=message.log_time, data=message.data,
                               publish_time=message.publish_time, sequence=message.sequence)
            topics[channel.topic].count += 1
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            first = message.log_time if first is None else min(first, message.log_time)
            last = message.log_time if last is None else max(last, message.log_time)
        for record in scan.metadata:
            writer.add_metadata(record.name, dict(record.metadata))
        writer.finish()

    damaged = None
    if not scan.complete or scan.damage:
        damaged = source.with_name(source.name + ".damaged")
        os.replace(source, damaged)
    os.replace(tmp, source)
    metadata_file = directory / "metadata.yaml"
    if metadata_file.exists():
        os.replace(metadata_file, directory / "metadata.yaml.orig")
    # BagWriter.metadata is the recorder's own metadata.yaml layout; it reads only these fields.
    carrier = types.SimpleNamespace(_first=first, _last=last, _topics=topics, file_name=source.name,
                                    custom_data=_custom_data(scan.metadata))
    metadata = BagWriter.metadata(carrier)
    metadata_file.write_text(yaml.safe_dump(metadata, sort_keys=False))
    return RepairReport(directory, source, damaged, counts, last, scan.bytes_lost, scan.damage)


def writer_finished(path: str | Path) -> bool:
    """True when the bag's writer closed it: metadata.yaml present and every .mcap file ends with
    the MCAP magic (the footer's last bytes), so there is nothing to repair."""
    path = Path(path)
    if not (path / "metadata.yaml").is_file():
        return False
    try:
        files = _bag_files(path)
    except BagError:
        return False
    for file in files:
        with open(file, "rb") as stream:
            stream.seek(0, os.SEEK_END)
            if stream.tell() < 2 * len(MAGIC):
                return False
            stream.seek(-len(MAGIC), os.SEEK_END)
            if stream.read() != MAGIC:
                return False
    return True


def repair_recording(path: str | Path, chunk_size: int = 1 << 20) -> list[RepairReport]:
    """:func:`repair_bag` on every segment of the recording started at ``path`` whose writer died
    (:func:`writer_finished` is False); returns their reports, in segment order."""
    from .bag import recording_segments
    segments = recording_segments(Path(path))
    if not segments:
        raise BagError(f"bag {path}: no such file or directory")
    return [repair_bag(segment, chunk_size) for segment in segments if not writer_finished(segment)]


# ---- disk checks -----------------------------------------------------------------------------------

def check_writable(directory: str | Path, min_free_bytes: int) -> int:
    """Refuse, before recording starts, a bag directory that cannot be written or a nearly full disk.

    The directory (or, if it does not exist yet, the nearest existing parent, where it would be
    created) must accept a file, and its file system must have ``min_free_bytes`` free. Returns the
    free bytes; raises :class:`rps3.bag.BagError` naming the path and the limit otherwise.
    """
    directory = Path(directory)
    probe_dir = directory
    while not probe_dir.exists():
        if probe_dir.parent == probe_dir:
            break
        probe_dir = probe_dir.parent
    if not probe_dir.is_dir():
        raise BagError(f"bag directory {directory}: {probe_dir} is not a directory, so it cannot be created")
    try:
        with tempfile.NamedTemporaryFile(dir=probe_dir, prefix=".rps3-write-probe-"):
            pass
    except OSError as exc:
        raise BagError(f"bag directory {directory}: cannot write in {probe_dir} ({exc.strerror})") from None
    free = shutil.disk_usage(probe_dir).free
    if free < min_free_bytes:
        raise BagError(f"bag directory {directory}: only {free / 1e6:.1f} MB free on its disk, "
                       f"the recording needs at least {min_free_bytes / 1e6:.1f} MB")
    return free
