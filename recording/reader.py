"""Read weldseam recordings, whole, truncated or damaged.

A complete file is read through its summary section (chunk indexes: seeks straight to
the chunks it needs). A file without a readable footer or summary (a recorder killed
mid-run, a copy cut short) is read front to back, record by record, up to the last
complete chunk. Either way CRCs are checked, and the first unreadable record ends the
read: :attr:`Recording.truncation` then says where and why, and
:meth:`Recording.warn_if_truncated` prints that as one ``warning:`` line.
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from typing import Any, Iterable, Iterator

from weldseam.errors import InputError
from weldseam.recording import schemas

MCAP_MAGIC = b"\x89MCAP0\r\n"


@dataclass(frozen=True)
class RecordedMessage:
    """One message as stored: its bytes and the channel they belong to."""

    topic: str
    log_time: int
    publish_time: int
    sequence: int
    data: bytes
    channel: Any  # mcap.records.Channel
    schema: Any   # mcap.records.Schema or None

    @property
    def is_graph(self) -> bool:
        return self.channel.message_encoding == schemas.GRAPH_MESSAGE_ENCODING

    @property
    def graph_encoding(self) -> str | None:
        return self.schema.name if self.is_graph and self.schema is not None else None

    def graph_message(self, copy: bool = False):
        """The graph message (:class:`weldseam.graph.message.Message`) these bytes hold."""
        from weldseam.graph.message import decode

        return decode(self.data, copy=copy)


@dataclass(frozen=True)
class Truncation:
    """Where a read stopped early: ``offset`` is the end of the last good record (bytes)."""

    offset: int | None
    size: int
    reason: str
    messages_read: int
    last_log_time: int | None

    def describe(self) -> str:
        where = f"at byte {self.offset:,} of {self.size:,}" if self.offset is not None else "early"
        return f"recording readable only in part: stopped {where} ({self.reason}); {self.messages_read} messages read"


class Recording:
    """An MCAP file opened for reading (use as a context manager, or call :meth:`close`)."""

    def __init__(self, path: str | os.PathLike, *, validate_crcs: bool = True):
        self.path = os.fspath(path)
        try:
            self._f = open(self.path, "rb")
        except IsADirectoryError:
            raise InputError("is a folder, not a recording", self.path) from None
        except OSError as exc:
            raise InputError(exc.strerror or str(exc), self.path) from None
        head = self._f.read(len(MCAP_MAGIC))
        if head != MCAP_MAGIC:
            self._f.close()
            raise InputError("not an MCAP file (bad magic)", self.path)
        self.size = os.fstat(self._f.fileno()).st_size
        self.validate_crcs = validate_crcs
        self.truncation: Truncation | None = None
        self.summary = None
        self.summary_error: str | None = None
        try:
            self.summary = self._seeking().get_summary()
        except Exception as exc:  # no footer, or a summary that does not parse
            self.summary_error = _reason(exc)
        self.indexed = self.summary is not None and len(self.summary.chunk_indexes) > 0

    def _seeking(self):
        from mcap.reader import SeekingReader

        self._f.seek(0)
        return SeekingReader(self._f, validate_crcs=self.validate_crcs)

    # -- whole-file facts -----------------------------------------------------------------

    def header(self):
        """The Header record (profile, library), or None if the file ends inside it."""
        from mcap.records import Header
        from mcap.stream_reader import StreamReader

        self._f.seek(0)
        try:
            record = next(StreamReader(self._f, skip_magic=False).records)
        except Exception:
            return None
        return record if isinstance(record, Header) else None

    def metadata(self) -> dict[str, dict[str, str]]:
        """The file's metadata records by name (those before a truncation point)."""
        from mcap.records import Metadata

        out: dict[str, dict[str, str]] = {}
        if self.summary is not None:
            try:
                for m in self._seeking().iter_metadata():
                    out[m.name] = dict(m.metadata)
                return out
            except Exception:
                out.clear()
        for record, _ in self._scan(emit_chunks=True):
            if isinstance(record, Metadata):
                out[record.name] = dict(record.metadata)
        return out

    # -- messages -------------------------------------------------------------------------

    def messages(self, topics: Iterable[str] | None = None, *, start_ns: int | None = None,
                 end_ns: int | None = None) -> Iterator[RecordedMessage]:
        """Messages in log-time order. ``topics`` are topic names or key expressions
        (``camera/**``); ``start_ns``/``end_ns`` bound the log time (end exclusive).

        Stops at the first unreadable record and sets :attr:`truncation`.
        """
        patterns = None if topics is None else list(topics)
        self.truncation = None
        if self.indexed:
            yield from self._indexed_messages(patterns, start_ns, end_ns)
        else:
            yield from self._scanned_messages(patterns, start_ns, end_ns)

    def _indexed_messages(self, patterns, start_ns, end_ns) -> Iterator[RecordedMessage]:
        topics = None
        if patterns is not None:
            topics = [c.topic for c in self.summary.channels.values()
                      if any(schemas.topic_matches(c.topic, p) or c.topic == p for p in patterns)]
            if not topics:
                return
        n, last = 0, None
        it = self._seeking().iter_messages(
            topics=topics, starting_at=start_ns, ending_before=end_ns, log_time_order=True)
        while True:
            try:
                schema, channel, m = next(it)
            except StopIteration:
                return
            except Exception as exc:
                self.truncation = Truncation(self._first_bad_chunk(), self.size, _reason(exc), n, last)
                return
            n, last = n + 1, m.log_time
            yield RecordedMessage(channel.topic, m.log_time, m.publish_time, m.sequence, bytes(m.data),
                                  channel, schema)

    def _first_bad_chunk(self) -> int | None:
        """Offset of the first chunk (in file order) that does not decompress or check out."""
        from mcap.records import Chunk
        from mcap.data_stream import ReadDataStream
        from mcap.stream_reader import breakup_chunk

        for ci in sorted(self.summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
            try:
                self._f.seek(ci.chunk_start_offset + 1 + 8)
                breakup_chunk(Chunk.read(ReadDataStream(self._f)), validate_crc=self.validate_crcs)
            except Exception:
                return ci.chunk_start_offset
        return None

    def _scanned_messages(self, patterns, start_ns, end_ns) -> Iterator[RecordedMessage]:
        from mcap.records import Channel, Message, Schema

        schemas_by_id: dict[int, Any] = {}
        channels: dict[int, Any] = {}
        wanted: dict[int, bool] = {}
        for record, _ in self._scan():
            if isinstance(record, Schema):
                schemas_by_id[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
                wanted[record.id] = patterns is None or any(
                    schemas.topic_matches(record.topic, p) or record.topic == p for p in patterns)
            elif isinstance(record, Message):
                channel = channels.get(record.channel_id)
                if channel is None or not wanted[record.channel_id]:
                    continue
                if start_ns is not None and record.log_time < start_ns:
                    continue
                if end_ns is not None and record.log_time >= end_ns:
                    continue
                yield RecordedMessage(channel.topic, record.log_time, record.publish_time, record.sequence,
                                      bytes(record.data), channel, schemas_by_id.get(channel.schema_id))

    def _scan(self, emit_chunks: bool = False) -> Iterator[tuple[Any, int]]:
        """Every record front to back with the offset just past it; stop at the first bad one."""
        from mcap.records import Footer, Message
        from mcap.stream_reader import StreamReader

        self._f.seek(0)
        reader = StreamReader(self._f, skip_magic=False, emit_chunks=emit_chunks,
                              validate_crcs=self.validate_crcs)
        good, n, last = len(MCAP_MAGIC), 0, None
        it = reader.records
        while True:
            try:
                record = next(it)
            except StopIteration:
                return
            except Exception as exc:
                from mcap.exceptions import EndOfFile

                reason = _reason(exc)
                if isinstance(exc, EndOfFile) and good == self.size:
                    reason = "no footer: the writer stopped before finishing the file (killed?)"
                self.truncation = Truncation(good, self.size, reason, n, last)
                return
            good = self._f.tell()
            if isinstance(record, Message):
                n, last = n + 1, record.log_time
            yield record, good
            if isinstance(record, Footer):
                return

    def warn_if_truncated(self, stream=None) -> bool:
        """Print one ``warning:`` line if the last read stopped early; True if it did."""
        if self.truncation is None:
            return False
        (stream or sys.stderr).write(f"warning: {self.path}: {self.truncation.describe()}\n")
        return True

    def close(self) -> None:
        self._f.close()

    def __enter__(self) -> "Recording":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def _reason(exc: BaseException) -> str:
    from mcap.exceptions import EndOfFile

    if isinstance(exc, EndOfFile):
        return "file ends inside a record"
    text = str(exc).strip()
    name = type(exc).__name__
    if name == "error" and type(exc).__module__ == "struct":
        return f"file ends inside a record ({text})"
    return f"{name}: {text}" if text else name


def open_recording(path: str | os.PathLike, *, validate_crcs: bool = True) -> Recording:
    return Recording(path, validate_crcs=validate_crcs)


FRAME_ENCODING = "weldseam/frame"


def iter_frames(path: str | os.PathLike, topic: str | None = None, *, warn: bool = True):
    """Yield ``(index, RecordedMessage)`` for each depth frame (graph ``weldseam/frame``)."""
    with Recording(path) as rec:
        i = 0
        for m in rec.messages(None if topic is None else [topic]):
            if m.graph_encoding == FRAME_ENCODING:
                yield i, m
                i += 1
        if warn:
            rec.warn_if_truncated()


def read_depth_frame(path: str | os.PathLike, index: int = 0, topic: str | None = None):
    """The ``index``-th depth frame of a recording as a :class:`weldseam.cloud.Frame`.

    Frames are the graph messages of encoding ``weldseam/frame`` (all camera topics, in
    log-time order, unless ``topic`` picks one); stamp, seq, frame_id and intrinsics are
    the recorded ones, bit for bit. A rosbag2 bag (a ROS 2 MCAP file or a bag folder)
    gives its PointCloud2 or depth Image frames instead (:mod:`~weldseam.recording.ros2_frames`).
    """
    from weldseam.graph.message import MessageError, message_to_frame

    path = os.fspath(path)
    if index < 0:
        raise InputError(f"frame index must be >= 0, got {index}", path)
    from weldseam.recording.ros2_bag import is_ros2_bag

    if is_ros2_bag(path):
        from weldseam.recording.ros2_frames import read_bag_frame

        return read_bag_frame(path, index, topic)
    count = 0
    with Recording(path) as rec:
        for m in rec.messages(None if topic is None else [topic]):
            if m.graph_encoding != FRAME_ENCODING:
                continue
            if count == index:
                try:
                    frame = message_to_frame(m.graph_message(copy=True))
                except MessageError as exc:
                    raise InputError(f"frame {index} on {m.topic} is damaged ({exc})", path) from None
                frame.meta.update({"format": "mcap", "encoding": m.channel.message_encoding, "topic": m.topic,
                                   "log_time": m.log_time, "frame_index": index, "path": path})
                return frame
            count += 1
        cut = rec.truncation
    if count == 0:
        detail = f"; {cut.describe()}" if cut else ""
        raise InputError(f"recording holds no depth frames ({FRAME_ENCODING} messages){detail}", path)
    detail = f" before it stops ({cut.describe()})" if cut else ""
    raise InputError(f"frame {index} out of range: the recording holds {count} depth frames "
                     f"(0..{count - 1}){detail}", path)

