"""Write weldseam recordings: graph bytes verbatim plus Foxglove views, chunked MCAP.

Every file is chunked (zstd by default), with message indexes after each chunk and a
summary section (schemas, channels, statistics, chunk indexes) at the end, so Foxglove
opens it at once and seeks. A chunk is closed when it reaches ``chunk_size`` bytes or
has been open for ``flush_interval_s``, and then handed to the OS: a recorder killed
with SIGKILL leaves every closed chunk readable (see :mod:`weldseam.recording.reader`).

The graph message and its views are written back to back, so they share a chunk and
zstd stores a depth image's second copy (the ``RawImage`` view) almost for free.
"""

from __future__ import annotations

import json
import os
import sys
import time
from typing import IO, Any

from weldseam.graph.message import Message, MessageError, decode, encode
from weldseam.recording import schemas
from weldseam.recording.views import View, Viewer, ViewOptions

COMPRESSIONS = ("zstd", "lz4", "none")


class RecordingWriter:
    """An MCAP file being written.

    ``output`` is a path (opened for writing, truncated) or a binary stream. ``views``
    None records the graph channels alone (no Foxglove channels).
    """

    def __init__(self, output: str | os.PathLike | IO[bytes], *, chunk_size: int = 1 << 20,
                 compression: str = "zstd", flush_interval_s: float | None = 1.0,
                 views: ViewOptions | None = ViewOptions(), metadata: dict[str, str] | None = None):
        from mcap.writer import CompressionType, IndexType, Writer

        if compression not in COMPRESSIONS:
            raise ValueError(f"compression must be one of {COMPRESSIONS}, got {compression!r}")
        if isinstance(output, (str, os.PathLike)):
            self._file: IO[bytes] | None = open(output, "wb")
            stream = self._file
        else:
            self._file, stream = None, output
        self._writer = Writer(stream, chunk_size=chunk_size,
                              compression={"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                                           "none": CompressionType.NONE}[compression],
                              index_types=IndexType.ALL, repeat_channels=True, repeat_schemas=True,
                              use_chunking=True, use_statistics=True, use_summary_offsets=True,
                              enable_crcs=True, enable_data_crcs=True)
        self._writer.start(profile=schemas.PROFILE, library=f"{schemas.LIBRARY} (mcap python)")
        self._viewer = None if views is None else Viewer(views)
        self._flush_interval_ns = None if flush_interval_s is None else int(flush_interval_s * 1e9)
        self._chunk_opened_ns: int | None = None
        self._schema_ids: dict[tuple[str, str], int] = {}
        self._channel_ids: dict[tuple[str, str, str], int] = {}
        self._view_errors: set[str] = set()
        self._closed = False
        self.message_count = 0
        if metadata:
            self._writer.add_metadata(schemas.METADATA_NAME, {str(k): str(v) for k, v in metadata.items()})

    # -- channels -------------------------------------------------------------------------

    def _schema(self, name: str, encoding: str, data: bytes) -> int:
        key = (name, encoding)
        if key not in self._schema_ids:
            self._schema_ids[key] = self._writer.register_schema(name=name, encoding=encoding, data=data)
        return self._schema_ids[key]

    def _channel(self, topic: str, message_encoding: str, schema_id: int, schema_name: str,
                 metadata: dict[str, str]) -> int:
        key = (topic, message_encoding, schema_name)
        if key not in self._channel_ids:
            self._channel_ids[key] = self._writer.register_channel(
                topic=topic, message_encoding=message_encoding, schema_id=schema_id, metadata=metadata)
        return self._channel_ids[key]

    def _add(self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int) -> None:
        if self._closed:
            raise ValueError("recording is closed")
        if self._chunk_opened_ns is None:
            self._chunk_opened_ns = time.monotonic_ns()
        self._writer.add_message(channel_id=channel_id, log_time=int(log_time), data=data,
                                 publish_time=int(publish_time), sequence=int(sequence) & 0xFFFFFFFF)
        self.message_count += 1

    # -- messages -------------------------------------------------------------------------

    def write_graph_bytes(self, topic: str, data: bytes | memoryview, log_time: int, *,
                          publish_time: int | None = None, channel_metadata: dict[str, str] | None = None,
                          msg: Message | None = None) -> None:
        """Record one graph message exactly as ``data`` holds it, plus its Foxglove views.

        ``topic`` is the MCAP topic (``/camera/frame``); ``channel_metadata`` says which
        Zenoh key replay publishes it on (see :func:`schemas.topic_for_key`). A payload
        that is not a graph message is still recorded (schema ``unknown``), without views.
        """
        data = bytes(data)
        if msg is None:
            try:
                msg = decode(data)
            except MessageError:
                msg = None
        graph_encoding = msg.encoding if msg is not None else "unknown"
        sid = self._schema(graph_encoding, schemas.GRAPH_SCHEMA_ENCODING, schemas.graph_schema_data(graph_encoding))
        meta = {schemas.META_GRAPH_ENCODING: graph_encoding, **(channel_metadata or {})}
        cid = self._channel(topic, schemas.GRAPH_MESSAGE_ENCODING, sid, graph_encoding, meta)
        seq = msg.seq if msg is not None else 0
        self._add(cid, log_time, data, log_time if publish_time is None else publish_time, seq)
        if msg is not None and self._viewer is not None:
            try:
                views = self._viewer.views(topic, msg)
            except Exception as exc:  # a view is a convenience; never lose the graph bytes for it
                if topic not in self._view_errors:
                    self._view_errors.add(topic)
                    sys.stderr.write(f"warning: {topic}: no Foxglove view ({type(exc).__name__}: {exc})\n")
                views = []
            for view in views:
                self.write_view(view, log_time, view_of=topic, sequence=seq)
        self.maybe_flush()

    def write_graph_message(self, topic: str, msg: Message, log_time: int | None = None, *,
                            channel_metadata: dict[str, str] | None = None) -> None:
        """Encode ``msg`` and record it (``log_time`` defaults to its stamp)."""
        self.write_graph_bytes(topic, encode(msg), msg.stamp if log_time is None else log_time,
                               channel_metadata=channel_metadata, msg=msg)

    def write_view(self, view: View, log_time: int, *, view_of: str | None = None, sequence: int = 0) -> None:
        """Record one Foxglove message (any ``foxglove.messages`` object) on ``view.topic``."""
        schema = view.message.get_schema()
        sid = self._schema(schema.name, schema.encoding, bytes(schema.data))
        meta = {schemas.META_VIEW_OF: view_of} if view_of else {}
        cid = self._channel(view.topic, schema.encoding, sid, schema.name, meta)
        self._add(cid, log_time, view.message.encode(), log_time, sequence)

    def write_json(self, topic: str, obj: Any, log_time: int, *, schema_name: str,
                   json_schema: bytes | None = None, channel_metadata: dict[str, str] | None = None) -> None:
        """Record a JSON object (``json`` message encoding, ``jsonschema`` schema)."""
        sid = self._schema(schema_name, "jsonschema", json_schema or schemas.json_schema(schema_name))
        cid = self._channel(topic, "json", sid, schema_name, dict(channel_metadata or {}))
        data = obj if isinstance(obj, (bytes, bytearray)) else json.dumps(obj, allow_nan=False).encode()
        self._add(cid, log_time, bytes(data), log_time, 0)
        self.maybe_flush()

    # -- flushing -------------------------------------------------------------------------

    def maybe_flush(self) -> bool:
        """Close the open chunk if it is older than ``flush_interval_s``; True if it did."""
        if (self._flush_interval_ns is None or self._chunk_opened_ns is None
                or time.monotonic_ns() - self._chunk_opened_ns < self._flush_interval_ns):
            return False
        self.flush()
        return True

    def flush(self) -> None:
        """Close the open chunk and hand everything written so far to the OS."""
        self._writer.flush()
        self._chunk_opened_ns = None

    def close(self) -> None:
        # (Shaped like ros2_writer.Ros2BagWriter.close: two writers of two formats, each closing its own.)
        """Write the last chunk and the summary section; close the file if we opened it."""
        if self._closed:
            return
        self._closed = True
        self._writer.finish()
        if self._file is not None:
            self._file.close()

    def __enter__(self) -> "RecordingWriter":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
