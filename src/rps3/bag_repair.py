"""Recording that survives (issue 5) and bags that are checked (issue 13): verify, read what a
damaged or unfinished bag still holds, repair it, check the disk.

A recorder killed with SIGKILL leaves ``<bag>/<bag>_0.mcap`` without its summary section and
footer (and often no ``metadata.yaml``): the last chunk may be cut anywhere. A disk or a copy can
also flip bits anywhere in a finished file. MCAP's records are framed (opcode, length), chunks
carry a CRC of their content, the data section and the summary a CRC each, and the writer follows
every chunk with a message index (log time and offset of each of its messages, per channel), so:

* :func:`scan_mcap` walks the top-level records of the raw bytes, parses each with mcap's
  :class:`~mcap.stream_reader.StreamReader` (CRCs checked) and opens chunks. A chunk whose
  content is corrupt (CRC or decompression) is skipped - its framing still says where the next
  record starts - and recorded as :class:`Damage` with its offset and, from its message index,
  the messages it held per topic and their log-time range. When a length field itself is corrupt,
  reading resumes at the next chunk the summary's chunk index lists (or, without a summary, at the
  first place a whole chunk checks out). A file cut short ends the scan there (fatal damage). It
  also checks the data section's and the summary's CRCs and the summary's statistics.
* :func:`check_bag` does that for a bag directory and compares metadata.yaml with the files:
  ``rps3 bag info`` prints it.
* :func:`read_tolerant` yields every readable message and then raises :class:`BagDamaged`
  naming the file, the byte offset and what was wrong there; :func:`read_recording_checked`
  yields the readable messages of every segment and hands back each segment's check
  (``rps3 analyze`` names what it could not read).
* :func:`repair_bag` writes a complete MCAP (chunked, indexed, with summary and footer) from every
  readable message when the file is damaged, keeping the original beside it as
  ``<name>.mcap.orig``, and rebuilds ``metadata.yaml`` (rosbag2 version 9) when it is missing or
  wrong, keeping an old one as ``metadata.yaml.orig``, with :class:`rps3.bag.BagWriter`'s own
  metadata layout, the QoS profiles and type hashes taken from each channel's metadata so the two
  copies agree (rosbags matches them). An intact file is never rewritten, and nothing is ever
  overwritten: a repair that would is refused.
* :func:`repair_recording` does that for every segment of a recording (rps3.bag: a restarted
  recorder continues in ``<bag>.1``, ``<bag>.2``...) that :func:`check_bag` finds damaged, and
  leaves the intact ones alone.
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
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from .bag import CHANNEL_METADATA, BagError, BagWriter, _Topic

MAGIC = b"\x89MCAP0\r\n"
_RECORD_HEADER = 9            # opcode (1) + length (8)
# opcodes (mcap.opcode.Opcode): records 0x01 (Header) to 0x0F (DataEnd) exist
_FIRST_OPCODE, _LAST_OPCODE = 0x01, 0x0F
_FOOTER, _SCHEMA, _CHANNEL, _CHUNK, _MESSAGE_INDEX, _CHUNK_INDEX, _STATISTICS = 0x02, 0x03, 0x04, 0x06, 0x07, 0x08, 0x0B
_METADATA, _DATA_END = 0x0C, 0x0F
_FOOTER_LENGTH = _RECORD_HEADER + 8 + 8 + 4          # summary start, summary offset start, summary CRC
_DATA_END_LENGTH = _RECORD_HEADER + 4                # data section CRC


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
    """One damaged place of an MCAP file.

    ``offset`` is where it starts (bytes), ``length`` how many bytes were skipped there (a corrupt
    chunk's whole record, or the stretch up to where reading could resume); ``fatal``: nothing
    after ``offset`` could be read. ``lost`` counts, per topic, the messages that the file's own
    index says were in the damaged bytes (the message index records written after each chunk, or
    the summary's chunk index), ``first_ns``/``last_ns`` their log-time range; both stay empty when
    no index of those bytes survived (a truncated file has none for what is missing).
    """
    offset: int
    reason: str
    fatal: bool
    length: int = 0
    lost: dict = field(default_factory=dict)
    first_ns: int | None = None
    last_ns: int | None = None
    indexed: dict = field(default_factory=dict, repr=False)   # channel id -> [count, first, last]

    def describe(self, origin_ns: int | None = None) -> str:
        """One line: where, what, and which messages it cost (log times from ``origin_ns`` if given)."""
        text = f"byte {self.offset}: {self.reason}"
        if self.lost:
            text += "; lost " + ", ".join(f"{n} on {topic}" for topic, n in sorted(self.lost.items()))
        if self.first_ns is not None:
            if origin_ns is None:
                text += f" (log time {self.first_ns} to {self.last_ns} ns)"
            else:
                text += (f" (log time {(self.first_ns - origin_ns) / 1e9:.3f} s to "
                         f"{(self.last_ns - origin_ns) / 1e9:.3f} s into the bag)")
        return text


@dataclass
class ChunkInfo:
    """One Chunk record of the data section: where it is and whether its content was read."""
    offset: int
    length: int
    readable: bool


@dataclass
class ScanResult:
    """What survives in one MCAP file, and where it is damaged."""
    path: Path
    size: int
    schemas: dict = field(default_factory=dict)      # id -> mcap Schema
    channels: dict = field(default_factory=dict)     # id -> mcap Channel
    messages: list = field(default_factory=list)     # mcap Message, in file order (scan_mcap keeps them)
    metadata: list = field(default_factory=list)     # mcap Metadata records
    readable_until: int = 0                          # end of the last good record (bytes)
    complete: bool = False                           # a footer was reached
    damage: list = field(default_factory=list)       # Damage, in file order
    chunks: list = field(default_factory=list)       # ChunkInfo, in file order
    channel_counts: dict = field(default_factory=dict)   # channel id -> messages read
    channel_times: dict = field(default_factory=dict)    # channel id -> [first, last] log time read
    statistics: object = None                        # the summary's Statistics (None: no sound summary)

    @property
    def bytes_lost(self) -> int:
        """Bytes after the last readable record plus the skipped corrupt stretches."""
        return self.size - self.readable_until + sum(d.length for d in self.damage if not d.fatal)

    @property
    def counts(self) -> dict[str, int]:
        """Messages read per topic (channels whose Channel record survived)."""
        out: dict[str, int] = {}
        for channel_id, n in self.channel_counts.items():
            if channel_id in self.channels:
                topic = self.channels[channel_id].topic
                out[topic] = out.get(topic, 0) + n
        return out

    @property
    def lost(self) -> dict[str, int]:
        """Messages per topic that the file's index says were in damaged bytes."""
        out: dict[str, int] = {}
        for damage in self.damage:
            for topic, n in damage.lost.items():
                out[topic] = out.get(topic, 0) + n
        return out

    @property
    def time_range(self) -> tuple[int, int] | None:
        """(first, last) log time of the messages read."""
        if not self.channel_times:
            return None
        return (min(t[0] for t in self.channel_times.values()), max(t[1] for t in self.channel_times.values()))


def _opcode_name(opcode: int) -> str:
    from mcap.opcode import Opcode
    try:
        return Opcode(opcode).name
    except ValueError:
        return f"unknown opcode 0x{opcode:02x}"


def _parse_record(data) -> object:
    """One framed top-level record through mcap's StreamReader (CRCs validated); raises on a
    record it cannot parse (an unknown opcode included)."""
    from mcap.stream_reader import StreamReader
    reader = StreamReader(io.BytesIO(data), skip_magic=True, emit_chunks=True, validate_crcs=True)
    record = next(iter(reader.records), None)
    if record is None:
        raise ValueError("no record parsed")
    return record


def _explain(exc: Exception) -> str:
    return str(exc) or type(exc).__name__


def _record_length(record) -> int:
    """Bytes the parsed ``record`` takes when written again (header included): what its length
    field must say."""
    from mcap.data_stream import RecordBuilder
    builder = RecordBuilder()
    record.write(builder)
    return len(builder.end())


def _plausible_record(data: bytes, pos: int, limit: int) -> bool:
    """A record could start at ``pos``: ``pos`` is ``limit``, or a known opcode whose declared
    length fits before ``limit`` (how a skip checks that the framing after it still holds)."""
    if pos == limit:
        return True
    if pos + _RECORD_HEADER > limit:
        return False
    opcode, length = struct.unpack_from("<BQ", data, pos)
    return _FIRST_OPCODE <= opcode <= _LAST_OPCODE and pos + _RECORD_HEADER + length <= limit


def _chunk_checks_out(data: bytes, pos: int, limit: int) -> bool:
    """A whole Chunk record starts at ``pos`` and its content passes its CRC."""
    from mcap.records import Chunk
    from mcap.stream_reader import breakup_chunk
    if data[pos] != _CHUNK or not _plausible_record(data, pos, limit):
        return False
    end = pos + _RECORD_HEADER + struct.unpack_from("<Q", data, pos + 1)[0]
    if not _plausible_record(data, end, limit):
        return False
    try:
        record = _parse_record(data[pos:end])
        return isinstance(record, Chunk) and breakup_chunk(record, validate_crc=True) is not None
    except Exception:
        return False


def _message_index_at(data: bytes, offset: int):
    """The MessageIndex record at ``offset``, or None if none parses there."""
    from mcap.records import MessageIndex
    if offset <= 0 or not _plausible_record(data, offset, len(data)) or data[offset] != _MESSAGE_INDEX:
        return None
    end = offset + _RECORD_HEADER + struct.unpack_from("<Q", data, offset + 1)[0]
    try:
        record = _parse_record(data[offset:end])
    except Exception:
        return None
    return record if isinstance(record, MessageIndex) else None


@dataclass
class _Summary:
    start: int                  # where the summary section starts: the data section ends here
    chunk_indexes: list
    statistics: object
    schemas: dict
    channels: dict


def _read_summary(data: bytes, result: ScanResult) -> _Summary | None:
    """The summary section and footer at the end of ``data`` if they are there and check out (the
    summary CRC); a corrupt one is recorded as damage (the data section does not depend on it)."""
    from mcap.records import Channel, ChunkIndex, Schema, Statistics
    footer_at = len(data) - len(MAGIC) - _FOOTER_LENGTH
    if (footer_at < len(MAGIC) or data[-len(MAGIC):] != MAGIC or data[footer_at] != _FOOTER
            or struct.unpack_from("<Q", data, footer_at + 1)[0] != _FOOTER_LENGTH - _RECORD_HEADER):
        return None
    summary_start, _, summary_crc = struct.unpack_from("<QQI", data, footer_at + _RECORD_HEADER)
    start = summary_start or footer_at
    if not len(MAGIC) <= start <= footer_at:
        result.damage.append(Damage(footer_at, f"corrupt Footer (summary start {summary_start} lies "
                                               f"outside the file); its summary is not used", False))
        return None
    if summary_crc and zlib.crc32(memoryview(data)[start:footer_at + _RECORD_HEADER + 16]) != summary_crc:
        result.damage.append(Damage(start, f"summary section CRC mismatch (bytes {start}-{footer_at}: "
                                           f"chunk index, statistics or footer corrupt); its index is not used",
                                    False))
        return None
    summary = _Summary(start, [], None, {}, {})
    pos = start
    while pos < footer_at:
        if not _plausible_record(data, pos, footer_at):
            result.damage.append(Damage(pos, "summary section: unreadable record framing", False))
            return None
        end = pos + _RECORD_HEADER + struct.unpack_from("<Q", data, pos + 1)[0]
        try:
            record = _parse_record(data[pos:end])
        except Exception as exc:
            record = None
            if data[pos] in (_CHUNK_INDEX, _STATISTICS, _SCHEMA, _CHANNEL):
                result.damage.append(Damage(pos, f"summary section: corrupt {_opcode_name(data[pos])} "
                                                 f"record ({exc})", False))
                return None
        if isinstance(record, ChunkIndex):
            summary.chunk_indexes.append(record)
        elif isinstance(record, Statistics):
            summary.statistics = record
        elif isinstance(record, Schema):
            summary.schemas[record.id] = record
        elif isinstance(record, Channel):
            summary.channels[record.id] = record
        pos = end
    return summary


def _index_into(damage: Damage, index) -> None:
    """Add a MessageIndex record's entries (log time, offset) to what ``damage`` lost."""
    if not index.records:
        return
    times = [t for t, _ in index.records]
    entry = damage.indexed.setdefault(index.channel_id, [0, min(times), max(times)])
    entry[0] += len(times)
    entry[1], entry[2] = min(entry[1], min(times)), max(entry[2], max(times))


def _walk(data: bytes, result: ScanResult):
    """Yield every readable Message of the MCAP bytes ``data`` in file order, filling ``result``
    with the schemas, channels, metadata, chunks, counts and damage (see :func:`scan_mcap`)."""
    from mcap.records import Channel, Chunk, DataEnd, Footer, Message, MessageIndex, Metadata, Schema
    from mcap.stream_reader import breakup_chunk

    if data[:len(MAGIC)] != MAGIC:
        result.damage.append(Damage(0, "not an MCAP file (no magic bytes)", True))
        return
    summary = _read_summary(data, result)
    if summary is not None:
        result.schemas.update(summary.schemas)
        result.channels.update(summary.channels)
        result.statistics = summary.statistics
    chunk_starts = sorted(ci.chunk_start_offset for ci in summary.chunk_indexes) if summary else []
    limit = summary.start if summary else len(data)
    pos = result.readable_until = len(MAGIC)
    in_summary = False            # past DataEnd: the summary section and footer follow
    summary_damaged = False       # ... and they are damaged (the data section is not)
    open_damage = None            # the corrupt chunk the MessageIndex records that follow belong to

    def resume_after(at: int, reason: str) -> int | None:
        """The framing at ``at`` is lost: where reading resumes (the next chunk the summary's index
        lists, else the first place a whole chunk checks out), recording the stretch skipped."""
        later = [s for s in chunk_starts if s > at]
        if later:
            resume = later[0]
        elif summary is not None:
            resume = summary.start - _DATA_END_LENGTH
        else:
            resume = next((p for p in _positions_of(data, _CHUNK, at + 1, limit)
                           if _chunk_checks_out(data, p, limit)), None)
        if resume is None or resume <= at:
            result.damage.append(Damage(at, reason + "; nothing after it could be read", True))
            return None
        result.damage.append(Damage(at, f"{reason}; reading resumed at byte {resume}", False, resume - at))
        return resume

    def skip(at: int, end: int, reason: str) -> int | None:
        """The record at ``at`` is unusable: go on at ``end`` if a record can start there (and no
        chunk the summary lists is jumped over), else wherever reading can resume."""
        later = [s for s in chunk_starts if s > at]
        if _plausible_record(data, end, limit) and (not later or end <= later[0]):
            result.damage.append(Damage(at, reason, False, end - at))
            return end
        return resume_after(at, reason)

    def read(message):
        result.channel_counts[message.channel_id] = result.channel_counts.get(message.channel_id, 0) + 1
        times = result.channel_times.setdefault(message.channel_id, [message.log_time, message.log_time])
        times[0], times[1] = min(times[0], message.log_time), max(times[1], message.log_time)

    while pos < limit:
        if pos + _RECORD_HEADER > limit:
            reason = f"file ends inside a record header ({limit - pos} of {_RECORD_HEADER} bytes)"
            summary_damaged = in_summary
            result.damage.append(Damage(pos, "summary section: " + reason, False) if in_summary
                                 else Damage(pos, reason, True))
            break
        opcode, length = struct.unpack_from("<BQ", data, pos)
        end = pos + _RECORD_HEADER + length
        name = _opcode_name(opcode)
        if end > limit:
            reason = (f"{name} record cut short: declares {length} bytes, "
                      f"{limit - pos - _RECORD_HEADER} present (truncated file or corrupt length)")
            if in_summary:
                summary_damaged = True
                result.damage.append(Damage(pos, "summary section: " + reason, False))
                break
            pos = resume_after(pos, reason)        # a whole chunk further on: the length field is corrupt
            if pos is None:
                break
            open_damage = None
            continue
        try:
            record = _parse_record(data[pos:end])
        except Exception as exc:    # mcap raises struct.error, ValueError, its own errors...
            record = exc
        reason = None
        if not isinstance(record, Exception):
            stated, actual = end - pos, _record_length(record)
            if stated != actual:      # a length field hit: the record parsed, padded or cut
                reason = (f"{name} record's length field says {length} bytes, its content "
                          f"{actual - _RECORD_HEADER}")
                if isinstance(record, Chunk) and actual < stated and _plausible_record(data, pos + actual, limit):
                    # a chunk's content delimits itself (and its CRC checks it): go on after it
                    result.damage.append(Damage(pos, reason + " (corrupt length field; the content is "
                                                              "read)", False))
                    end = pos + actual
                else:
                    record = ValueError(reason)
        if isinstance(record, Exception):
            reason = reason or f"corrupt {name} record ({_explain(record)})"
            if in_summary:
                summary_damaged = True
                result.damage.append(Damage(pos, "summary section: " + reason, False))
                break
            at, pos = pos, skip(pos, end, reason)
            if opcode == _CHUNK:
                result.chunks.append(ChunkInfo(at, end - at, False))
            open_damage = result.damage[-1] if opcode == _CHUNK else None
            if pos is None:
                break
            result.readable_until = pos
            continue
        if isinstance(record, Chunk):
            try:
                inner = breakup_chunk(record, validate_crc=True)
            except Exception as exc:
                open_damage = Damage(pos, f"corrupt Chunk content ({_explain(exc)})", False, end - pos)
                result.damage.append(open_damage)
                result.chunks.append(ChunkInfo(pos, end - pos, False))
                pos = result.readable_until = end
                continue
            open_damage = None
            result.chunks.append(ChunkInfo(pos, end - pos, True))
            times = []
            for item in inner:
                if isinstance(item, Schema):
                    result.schemas[item.id] = item
                elif isinstance(item, Channel):
                    result.channels[item.id] = item
                elif isinstance(item, Message):
                    read(item)
                    times.append(item.log_time)
                    yield item
            if times and (record.message_start_time, record.message_end_time) != (min(times), max(times)):
                result.damage.append(Damage(
                    pos, f"Chunk header's message time range {record.message_start_time}-"
                         f"{record.message_end_time} ns disagrees with its messages' {min(times)}-{max(times)} "
                         f"ns (content intact, messages kept)", False))
        elif isinstance(record, MessageIndex):
            if open_damage is not None:
                _index_into(open_damage, record)
        elif isinstance(record, Metadata):
            result.metadata.append(record)
            _define_channel(result, record)
        elif isinstance(record, DataEnd):
            in_summary = True
            expected = record.data_section_crc
            if expected and zlib.crc32(memoryview(data)[:pos]) != expected and not result.damage:
                result.damage.append(Damage(
                    len(MAGIC), f"data section CRC mismatch (bytes {len(MAGIC)}-{pos}) though every chunk "
                                f"checks out: a record outside the chunks (header, metadata, message "
                                f"index) is corrupt", False))
        elif isinstance(record, Footer):
            result.complete = True
            result.readable_until = end
            if data[end:end + len(MAGIC)] != MAGIC:
                result.damage.append(Damage(end, "the magic bytes after the Footer are corrupt", False))
            break
        elif isinstance(record, (Schema, Channel)):
            known = result.schemas if isinstance(record, Schema) else result.channels
            if not in_summary or record.id not in known:   # the summary's copy never replaces the data's
                known[record.id] = record
        elif isinstance(record, Message):
            read(record)
            yield record
        open_damage = None if not isinstance(record, MessageIndex) else open_damage
        pos = result.readable_until = end

    if summary is not None:
        result.complete = True
        if not any(d.fatal for d in result.damage):
            result.readable_until = len(data)
    if not result.complete and not summary_damaged and not any(d.fatal for d in result.damage):
        result.damage.append(Damage(result.readable_until, "file ends without its summary and footer "
                                                           "(the writer did not finish, or it was truncated)",
                                    True))
    if summary is not None:
        _unread_indexed_chunks(result, summary)
    _account_losses(data, result, summary)


def _unread_indexed_chunks(result: ScanResult, summary: _Summary) -> None:
    """A chunk the summary's index lists where no Chunk record was read, nor damage recorded (its
    opcode hit: the record parsed as something else), is damage too."""
    seen = {chunk.offset for chunk in result.chunks}
    covered = [(d.offset, d.offset + d.length) for d in result.damage if d.length]
    for ci in summary.chunk_indexes:
        start = ci.chunk_start_offset
        if start in seen or any(lo <= start < hi for lo, hi in covered) or any(
                d.fatal and d.offset <= start for d in result.damage):
            continue
        result.chunks.append(ChunkInfo(start, ci.chunk_length, False))
        result.damage.append(Damage(start, "no readable Chunk record where the summary's index lists one "
                                           "(its opcode is corrupt?)", False, ci.chunk_length))
    result.chunks.sort(key=lambda chunk: chunk.offset)
    result.damage.sort(key=lambda damage: damage.offset)


def _define_channel(result: ScanResult, record) -> None:
    """A channel (and its schema) from an rps3.bag.CHANNEL_METADATA record, where no Channel record
    defined it: a bag without summary whose chunk holding the definitions is corrupt."""
    from mcap.records import Channel, Schema
    if record.name != CHANNEL_METADATA:
        return
    fields = record.metadata
    try:
        channel_id, schema_id = int(fields["id"]), int(fields["schema_id"])
        channel = Channel(id=channel_id, topic=fields["topic"], message_encoding=fields["message_encoding"],
                          schema_id=schema_id, metadata=dict(json.loads(fields["metadata"])))
        schema = Schema(id=schema_id, name=fields["schema_name"], encoding=fields["schema_encoding"],
                        data=fields["schema_data"].encode())
    except (KeyError, TypeError, ValueError):
        return                   # a damaged copy: the Channel record (if it survives) decides
    result.channels.setdefault(channel_id, channel)
    result.schemas.setdefault(schema_id, schema)


def _positions_of(data: bytes, byte: int, start: int, stop: int):
    """Every offset in [start, stop) holding ``byte``, in order."""
    needle = bytes([byte])
    pos = data.find(needle, start, stop)
    while pos >= 0:
        yield pos
        pos = data.find(needle, pos + 1, stop)


def _account_losses(data: bytes, result: ScanResult, summary: _Summary | None) -> None:
    """Name, per damage, the messages the file's index says were there (topic counts, times);
    and flag what the summary's statistics count but neither the chunks nor the damage explain."""
    for damage in result.damage:
        if summary is not None and (damage.length or damage.fatal):
            damage.indexed = {}       # the summary's index says which chunks were there, not the walk
            stop = len(data) if damage.fatal else damage.offset + damage.length
            for ci in summary.chunk_indexes:
                if not damage.offset <= ci.chunk_start_offset < stop:
                    continue
                indexes = [_message_index_at(data, offset) for offset in ci.message_index_offsets.values()]
                for index in indexes:
                    if index is not None:
                        _index_into(damage, index)
                if not any(indexes):      # no message index survived: the chunk's time range at least
                    damage.first_ns = ci.message_start_time if damage.first_ns is None else min(
                        damage.first_ns, ci.message_start_time)
                    damage.last_ns = max(damage.last_ns or 0, ci.message_end_time)
        for channel_id, (count, first, last) in damage.indexed.items():
            channel = result.channels.get(channel_id)
            topic = channel.topic if channel is not None else f"channel {channel_id} (Channel record lost)"
            damage.lost[topic] = damage.lost.get(topic, 0) + count
            damage.first_ns = first if damage.first_ns is None else min(damage.first_ns, first)
            damage.last_ns = last if damage.last_ns is None else max(damage.last_ns, last)
    orphans = {cid: n for cid, n in result.channel_counts.items() if cid not in result.channels}
    for channel_id, n in sorted(orphans.items()):
        result.damage.append(Damage(result.readable_until, f"{n} messages on channel {channel_id}, whose "
                                                           f"Channel record is lost, cannot be decoded", False))
    if result.statistics is not None:
        lost_by_channel: dict[int, int] = {}
        for damage in result.damage:
            for channel_id, (count, _, _) in damage.indexed.items():
                lost_by_channel[channel_id] = lost_by_channel.get(channel_id, 0) + count
        for channel_id, stated in sorted(result.statistics.channel_message_counts.items()):
            found = result.channel_counts.get(channel_id, 0) + lost_by_channel.get(channel_id, 0)
            if found != stated:
                channel = result.channels.get(channel_id)
                topic = channel.topic if channel is not None else f"channel {channel_id}"
                result.damage.append(Damage(summary.start, f"the summary's statistics count {stated} messages "
                                                           f"on {topic}, the file holds {found}", False))


def _read_file(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except OSError as exc:
        raise BagError(f"{path}: cannot be read ({exc.strerror})") from None


def scan_mcap(path: str | Path, keep_messages: bool = True) -> ScanResult:
    """Every record of ``path`` that survives, and where it is damaged (see the module docstring);
    ``keep_messages=False`` only counts the messages (what a check needs)."""
    path = Path(path)
    data = _read_file(path)
    result = ScanResult(path, len(data))
    for message in _walk(data, result):
        if keep_messages:
            result.messages.append(message)
    return result


def iter_mcap(path: str | Path, result: ScanResult | None = None):
    """Yield ``(message, channel, schema)`` for every readable message of one .mcap file in file
    order, without holding them; ``result``, if given, is filled as :func:`scan_mcap` fills it
    (complete once the iteration ends)."""
    path = Path(path)
    data = _read_file(path)
    if result is None:
        result = ScanResult(path, len(data))
    result.path, result.size = path, len(data)
    for message in _walk(data, result):
        channel = result.channels.get(message.channel_id)
        if channel is not None:
            yield message, channel, result.schemas.get(channel.schema_id)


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
        scan = ScanResult(file, 0)
        for message, channel, schema in iter_mcap(file, scan):
            count += 1
            yield channel.topic, message.log_time, message.data, channel, schema
        if scan.damage and first_damage is None:
            first_damage = (file, scan.damage[0])
    if first_damage is not None:
        file, damage = first_damage
        raise BagDamaged(file, damage.offset, damage.reason, count)


# ---- checking a bag -------------------------------------------------------------------------------

@dataclass
class BagCheck:
    """What :func:`check_bag` found: each .mcap file's scan, and what is wrong with the bag as a
    rosbag2 directory (``problems``: metadata.yaml missing, unreadable, or disagreeing with the
    files). ``metadata`` is metadata.yaml's content (None when it is missing or unreadable)."""
    path: Path
    scans: list
    problems: list
    metadata: dict | None

    @property
    def files_damaged(self) -> bool:
        """An .mcap file needs rewriting: damage found, or it lacks its summary and footer."""
        return any(scan.damage or not scan.complete for scan in self.scans)

    @property
    def damaged(self) -> bool:
        return self.files_damaged or bool(self.problems)

    @property
    def counts(self) -> dict[str, int]:
        """Messages per topic read from the files themselves."""
        out: dict[str, int] = {}
        for scan in self.scans:
            for topic, n in scan.counts.items():
                out[topic] = out.get(topic, 0) + n
        return out

    @property
    def types(self) -> dict[str, str]:
        """Message type per topic, from the files' channels and schemas."""
        out = {}
        for scan in self.scans:
            for channel in scan.channels.values():
                schema = scan.schemas.get(channel.schema_id)
                out.setdefault(channel.topic, schema.name if schema is not None else "?")
        return out

    @property
    def time_range(self) -> tuple[int, int] | None:
        ranges = [scan.time_range for scan in self.scans if scan.time_range is not None]
        return (min(r[0] for r in ranges), max(r[1] for r in ranges)) if ranges else None

    @property
    def custom_data(self) -> dict:
        """The run configuration (see :func:`_merged_custom_data`)."""
        return _merged_custom_data(self.metadata, [r for scan in self.scans for r in scan.metadata])

    def lines(self) -> list[str]:
        """One line per thing wrong, naming the file, the byte offset and what it cost."""
        origin = self.time_range[0] if self.time_range else None
        out = []
        for scan in self.scans:
            for damage in scan.damage:
                out.append(f"{scan.path.name}: {damage.describe(origin)}")
        out += self.problems
        return out


def _read_metadata_file(path: Path) -> tuple[dict | None, str | None]:
    """(metadata.yaml's rosbag2_bagfile_information, None) or (None, what is wrong with it)."""
    meta = path / "metadata.yaml"
    if not meta.is_file():
        return None, "metadata.yaml missing (the writer did not close the bag, or it was deleted)"
    try:
        info = yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]
        if not isinstance(info, dict):
            raise TypeError("not a mapping")
    except (OSError, UnicodeDecodeError, yaml.YAMLError, KeyError, TypeError) as exc:
        return None, f"metadata.yaml unreadable as rosbag2 metadata ({type(exc).__name__}: {exc})"
    return info, None


def _metadata_disagreements(info: dict, check: BagCheck, directory: Path) -> list[str]:
    """How metadata.yaml differs from what the files hold (each line names topic and counts)."""
    out = []
    try:
        listed = [Path(p).name for p in info.get("relative_file_paths") or []]
        stated = {entry["topic_metadata"]["name"]: int(entry["message_count"])
                  for entry in info.get("topics_with_message_count") or []}
        total = int(info.get("message_count", sum(stated.values())))
    except (KeyError, TypeError, ValueError) as exc:
        return [f"metadata.yaml: malformed topic list ({type(exc).__name__}: {exc})"]
    for name in listed:
        if not (directory / name).is_file():
            out.append(f"metadata.yaml lists {name}, which is not in {directory}")
    for scan in check.scans:
        if listed and scan.path.name not in listed:
            out.append(f"metadata.yaml does not list {scan.path.name}")
    counts, lost = check.counts, {}
    for scan in check.scans:
        for topic, n in scan.lost.items():
            lost[topic] = lost.get(topic, 0) + n
    complete = not check.files_damaged
    for topic in sorted(set(stated) | set(counts)):
        said, held = stated.get(topic), counts.get(topic, 0)
        if said is None:
            out.append(f"metadata.yaml lacks {topic}, which the files hold {held} messages of")
        elif said != held:
            known = lost.get(topic, 0)
            if complete or held > said:
                out.append(f"metadata.yaml says {said} messages on {topic}, the files hold {held}")
            elif held + known != said:       # what the damage lines do not account for
                out.append(f"{topic}: {said - held} of {said} messages (metadata.yaml) unreadable"
                           + (f", {known} of them in the damaged chunks listed above" if known else ""))
    if complete and total != sum(counts.values()):
        out.append(f"metadata.yaml says {total} messages in all, the files hold {sum(counts.values())}")
    return out


def _merged_custom_data(info: dict | None, metadata_records) -> dict:
    """The run configuration: the files' last ``rps3`` metadata records (values decoded from JSON)
    over metadata.yaml's custom_data (``info``) where both hold a key."""
    out = {}
    raw = (info or {}).get("custom_data") or {}
    if isinstance(raw, dict):
        for key, value in raw.items():
            try:
                out[key] = json.loads(value)
            except (TypeError, json.JSONDecodeError):
                continue
    out.update(_custom_data(metadata_records))
    return out


def _metadata_records(data: bytes) -> list:
    """The Metadata records of an MCAP file's data section, found by the framing alone (chunks
    are not opened), up to the first record whose framing does not hold."""
    from mcap.records import Metadata
    out = []
    if data[:len(MAGIC)] != MAGIC:
        return out
    pos = len(MAGIC)
    while pos < len(data) and _plausible_record(data, pos, len(data)):
        opcode, length = struct.unpack_from("<BQ", data, pos)
        end = pos + _RECORD_HEADER + length
        if opcode == _METADATA:
            try:
                record = _parse_record(data[pos:end])
            except Exception:
                record = None
            if isinstance(record, Metadata):
                out.append(record)
        elif opcode in (_DATA_END, _FOOTER):
            break
        pos = end
    return out


def bag_custom_data(path: str | Path) -> dict:
    """The run configuration of a bag (directory or lone .mcap) without reading its messages: its
    files' ``rps3`` metadata records over metadata.yaml's custom_data, so a bag whose
    metadata.yaml is missing, or whose chunks are damaged, still has it."""
    path = Path(path)
    info = _read_metadata_file(path)[0] if path.is_dir() else None
    records = [r for file in _bag_files(path) for r in _metadata_records(_read_file(file))]
    return _merged_custom_data(info, records)


def check_bag(path: str | Path, keep_messages: bool = False) -> BagCheck:
    """Verify a bag directory (or a lone .mcap file) from its bytes, not from metadata.yaml: every
    record's framing, every chunk's CRC, the data section's and the summary's CRCs, the messages
    per topic counted from the file, and metadata.yaml against all that. Raises
    :class:`rps3.bag.BagError` only when there is no .mcap file to check."""
    path = Path(path)
    files = _bag_files(path)
    scans = [scan_mcap(file, keep_messages=keep_messages) for file in files]
    check = BagCheck(path, scans, [], None)
    if path.is_dir():
        info, problem = _read_metadata_file(path)
        check.metadata = info
        if problem is not None:
            check.problems.append(problem)
        else:
            check.problems += _metadata_disagreements(info, check, path)
    return check


def read_recording_checked(path: str | Path, topics=None, checks: list | None = None):
    """Yield ``(topic, log_time_ns, data, type_name)`` for every readable message of every segment
    of the recording started at ``path`` (rps3.bag.recording_segments), in order, skipping what is
    damaged; each segment's :class:`BagCheck` (its damage, its run configuration) is appended to
    ``checks`` once that segment has been read."""
    from .bag import recording_segments
    segments = recording_segments(Path(path))
    if not segments:
        raise BagError(f"bag {path}: no such directory")
    for segment in segments:
        scans = []
        for file in _bag_files(segment):
            scan = ScanResult(file, 0)
            for message, channel, schema in iter_mcap(file, scan):
                if topics is None or channel.topic in topics:
                    yield channel.topic, message.log_time, message.data, schema.name if schema else ""
            scans.append(scan)
        check = BagCheck(segment, scans, [], None)
        info, problem = _read_metadata_file(segment)
        check.metadata = info
        if problem is not None:
            check.problems.append(problem)
        if checks is not None:
            checks.append(check)


# ---- repair ---------------------------------------------------------------------------------------

ORIGINAL_SUFFIX = ".orig"      # what a repair keeps the original .mcap and metadata.yaml as, beside the new


@dataclass
class RepairReport:
    """What :func:`repair_bag` found in one bag and did about it."""
    path: Path                          # the bag directory
    repaired_file: Path                 # the .mcap in place now (rewritten, or left as it was)
    original_file: Path | None          # the original .mcap, kept beside it (None: not rewritten)
    original_metadata: Path | None      # the metadata.yaml replaced, kept beside it (None: none replaced)
    messages: dict                      # topic -> messages in the repaired bag
    lost: dict                          # topic -> messages the file's index places in damaged bytes
    last_timestamp_ns: int | None
    bytes_lost: int
    damage: list                        # Damage of the file, in file order
    problems: list = field(default_factory=list)   # what was wrong with the bag beyond its file
    actions: list = field(default_factory=list)    # what was written, one line each
    first_timestamp_ns: int | None = None          # the damage's log times are given from here

    @property
    def total_messages(self) -> int:
        return sum(self.messages.values())

    def summary(self) -> str:
        if not self.actions:
            return f"{self.path}: intact, nothing to repair"
        lines = [f"repaired {self.path}: {self.total_messages} messages on {len(self.messages)} topics, "
                 f"{self.bytes_lost} bytes lost"]
        lines += [f"  {action}" for action in self.actions]
        lines += [f"  {topic}: {count}" + (f" ({self.lost[topic]} lost in damaged chunks)"
                                           if self.lost.get(topic) else "")
                  for topic, count in self.messages.items()]
        if self.last_timestamp_ns is not None:
            lines.append(f"  last message at {self.last_timestamp_ns} ns")
        lines += [f"  at {d.describe(self.first_timestamp_ns)}" for d in self.damage]
        lines += [f"  {problem}" for problem in self.problems]
        return "\n".join(lines)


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


def _keep(original: Path, kept: Path) -> None:
    """Keep ``original`` under the name ``kept`` (a hard link where the file system has them, else
    a rename), never replacing a file already there."""
    try:
        os.link(original, kept)
        return
    except FileExistsError:
        raise BagError(f"{kept} exists: refusing to overwrite it") from None
    except OSError:
        pass                     # no hard links here (or across devices): rename instead
    if kept.exists() or kept.is_symlink():
        raise BagError(f"{kept} exists: refusing to overwrite it")
    os.rename(original, kept)


def _write_mcap(target: Path, scan: ScanResult, chunk_size: int) -> None:
    """A complete MCAP (chunked, indexed, summary and footer) of every readable message of ``scan``."""
    from mcap.writer import CompressionType, Writer
    with open(target, "wb") as stream:
        writer = Writer(stream, chunk_size=chunk_size, compression=CompressionType.ZSTD,
                        enable_data_crcs=True)
        writer.start(profile="ros2", library="rps3 bag_repair")
        schema_ids, channel_ids = {}, {}
        for schema in scan.schemas.values():
            schema_ids[schema.id] = writer.register_schema(schema.name, schema.encoding, schema.data)
        for channel in scan.channels.values():
            channel_ids[channel.id] = writer.register_channel(
                channel.topic, channel.message_encoding, schema_id=schema_ids.get(channel.schema_id, 0),
                metadata=dict(channel.metadata))
            schema = scan.schemas.get(channel.schema_id)
            if schema is not None:          # the definitions' copy, with the new file's ids
                writer.add_metadata(CHANNEL_METADATA, {
                    "id": str(channel_ids[channel.id]), "topic": channel.topic,
                    "message_encoding": channel.message_encoding, "metadata": json.dumps(dict(channel.metadata)),
                    "schema_id": str(schema_ids[schema.id]), "schema_name": schema.name,
                    "schema_encoding": schema.encoding, "schema_data": schema.data.decode(errors="replace")})
        for message in scan.messages:
            if message.channel_id in channel_ids:
                writer.add_message(channel_ids[message.channel_id], log_time=message.log_time,
                                   data=message.data, publish_time=message.publish_time,
                                   sequence=message.sequence)
        for record in scan.metadata:
            if record.name != CHANNEL_METADATA:
                writer.add_metadata(record.name, dict(record.metadata))
        writer.finish()


def _rebuilt_metadata(scan: ScanResult, file_name: str, custom: dict) -> dict:
    """metadata.yaml (rosbag2 version 9, :class:`rps3.bag.BagWriter`'s own layout) for what
    ``scan`` holds, the QoS profiles and type hashes taken from each channel's metadata so the
    two copies agree (rosbags matches them)."""
    topics: dict[str, _Topic] = {}
    for channel in scan.channels.values():
        if channel.topic not in topics:
            schema = scan.schemas.get(channel.schema_id)
            topics[channel.topic] = _Topic(channel.topic, schema.name if schema is not None else "",
                                           _qos_of(channel), channel.metadata.get("topic_type_hash", ""),
                                           channel.id)
    for topic, count in scan.counts.items():
        topics[topic].count = count
    first, last = scan.time_range or (None, None)
    # BagWriter.metadata reads only these fields
    carrier = types.SimpleNamespace(_first=first, _last=last, _topics=topics, file_name=file_name,
                                    custom_data=custom)
    return BagWriter.metadata(carrier)


def repair_bag(path: str | Path, chunk_size: int = 1 << 20) -> RepairReport:
    """Make a bag whole again from what :func:`check_bag` finds, never overwriting an original.

    * An .mcap file that is damaged or unfinished is rewritten as a complete MCAP from every
      readable message: every intact chunk, before and after a corrupt one. The original is kept
      beside it as ``<name>.mcap.orig`` and the repaired file takes the original's name (so
      metadata.yaml and every reader find it).
    * metadata.yaml is rebuilt when it is missing, unreadable or disagrees with the file, or the
      file was rewritten; one already there is kept as ``metadata.yaml.orig``.
    * An intact .mcap file is left as it is (a missing metadata.yaml is only written beside it).

    Before writing anything it refuses (:class:`rps3.bag.BagError`) a repair whose kept copy would
    overwrite a file already there, such as the original kept by an earlier repair. ``path`` is
    the bag directory, or a lone .mcap (which then gets a metadata.yaml beside it). Messages whose
    Channel record was lost are dropped: they cannot be decoded.
    """
    path = Path(path)
    files = _bag_files(path)
    if len(files) != 1:
        raise BagError(f"bag {path}: {len(files)} .mcap files; repair handles one-file bags")
    source = files[0]
    directory = source.parent
    check = check_bag(path, keep_messages=True)
    scan = check.scans[0]
    if scan.damage and scan.damage[0].offset == 0 and scan.damage[0].fatal:
        raise BagDamaged(source, 0, scan.damage[0].reason, 0)
    metadata_file = directory / "metadata.yaml"
    rewrite = check.files_damaged
    rebuild_metadata = rewrite or bool(check.problems) or not metadata_file.exists()
    first, last = scan.time_range or (None, None)
    report = RepairReport(directory, source, None, None, scan.counts, scan.lost, last, scan.bytes_lost,
                          list(scan.damage), list(check.problems), first_timestamp_ns=first)
    if not rebuild_metadata:
        return report
    kept_file = source.with_name(source.name + ORIGINAL_SUFFIX) if rewrite else None
    kept_metadata = (metadata_file.with_name(metadata_file.name + ORIGINAL_SUFFIX)
                     if metadata_file.exists() else None)
    for kept in (kept_file, kept_metadata):
        if kept is not None and (kept.exists() or kept.is_symlink()):
            raise BagError(f"bag {path}: repair refused: keeping the original would overwrite {kept} "
                           f"(an earlier repair's?); move it away first")

    try:
        if rewrite:
            _replace_keeping(source, kept_file, lambda target: _write_mcap(target, scan, chunk_size))
            report.original_file = kept_file
            report.actions.append(f"rewrote {source.name} from every readable message; the original is "
                                  f"kept as {kept_file.name}")
        text = yaml.safe_dump(_rebuilt_metadata(scan, source.name, check.custom_data), sort_keys=False)
        _replace_keeping(metadata_file, kept_metadata, lambda target: target.write_text(text), mode_of=source)
    except OSError as exc:
        raise BagError(f"bag {path}: repair cannot write in {directory} ({exc.strerror or exc})") from None
    report.original_metadata = kept_metadata
    report.actions.append(f"rebuilt metadata.yaml; the one there is kept as {kept_metadata.name}"
                          if kept_metadata is not None else "wrote metadata.yaml (there was none)")
    return report


def _replace_keeping(path: Path, kept: Path | None, write, mode_of: Path | None = None) -> None:
    """Put a new ``path`` in place, written by ``write(temporary path)`` beside it; the old one (if
    ``kept`` is given) stays as ``kept``, and a failure leaves everything as it was."""
    handle, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".repairing")
    os.close(handle)
    temporary = Path(name)
    try:
        write(temporary)
        shutil.copymode(mode_of or path, temporary)
        if kept is not None:
            _keep(path, kept)
    except BaseException:
        temporary.unlink()
        raise
    os.replace(temporary, path)


def writer_finished(path: str | Path) -> bool:
    """True when the bag's writer closed it: metadata.yaml present and every .mcap file ends with
    the MCAP magic (the footer's last bytes). A quick look at the ends only; whether the content
    is intact is :func:`check_bag`'s question (what :func:`repair_recording` asks)."""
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
    """:func:`repair_bag` on every segment of the recording started at ``path`` that
    :func:`check_bag` finds damaged (a writer that died, a corrupt chunk, a missing or wrong
    metadata.yaml); returns their reports, in segment order. Intact segments are left alone."""
    from .bag import recording_segments
    segments = recording_segments(Path(path))
    if not segments:
        raise BagError(f"bag {path}: no such file or directory")
    return [repair_bag(segment, chunk_size) for segment in segments if check_bag(segment).damaged]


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
