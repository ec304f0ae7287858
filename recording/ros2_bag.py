"""Read rosbag2 bags: an MCAP file with the ``ros2`` profile, or a bag folder (``metadata.yaml``).

MCAP files (alone or in a folder) are read with :class:`weldseam.recording.reader.Recording`,
so a bag cut short is used up to its last complete chunk and the rest is reported,
exactly as for weldseam's own recordings. A folder whose storage is ``sqlite3`` is read
with rosbags' own reader. CDR payloads are decoded by rosbags (``deserialize_cdr``) with
the standard ROS 2 message definitions.

A ROS 2 MCAP is told from a weldseam recording by its header profile ``ros2`` or by
channels in the ``cdr`` message encoding (schemas ``ros2msg``/``ros2idl``).
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Iterable, Iterator

from weldseam.errors import InputError
from weldseam.recording.reader import MCAP_MAGIC, Recording

CDR = "cdr"
ROS2_SCHEMA_ENCODINGS = ("ros2msg", "ros2idl")
METADATA_FILE = "metadata.yaml"


@lru_cache(maxsize=1)
def typestore():
    """rosbags' store of the standard ROS 2 (Jazzy) message types."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def is_bag_folder(path: str | os.PathLike) -> bool:
    return os.path.isdir(path) and os.path.isfile(os.path.join(path, METADATA_FILE))


def is_ros2_mcap(rec: Recording) -> bool:
    header = rec.header()
    if header is not None and header.profile == "ros2":
        return True
    if rec.indexed:
        return any(ch.message_encoding == CDR for ch in rec.summary.channels.values())
    from mcap.records import Channel

    for record, _ in rec._scan():  # a cut file: its first channel tells (no need to read it all)
        if isinstance(record, Channel):
            return record.message_encoding == CDR
    return False


def is_ros2_bag(path: str | os.PathLike) -> bool:
    """A bag folder, or an MCAP file that holds ROS 2 (CDR) channels."""
    path = os.fspath(path)
    if is_bag_folder(path):
        return True
    try:
        with open(path, "rb") as f:
            if f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
                return False
    except OSError:
        return False
    with Recording(path) as rec:
        return is_ros2_mcap(rec)


def _channels(rec: Recording) -> list[tuple[Any, Any]]:
    """(channel, schema) of every channel the readable part of ``rec`` declares."""
    if rec.indexed:
        s = rec.summary
        return [(ch, s.schemas.get(ch.schema_id)) for ch in s.channels.values()]
    from mcap.records import Channel, Schema

    schemas: dict[int, Any] = {}
    out = []
    for record, _ in rec._scan():
        if isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            out.append((record, schemas.get(record.schema_id)))
    return out


@dataclass(frozen=True)
class BagMessage:
    topic: str
    msgtype: str
    log_time: int
    data: bytes

    def decode(self) -> Any:
        try:
            return typestore().deserialize_cdr(self.data, self.msgtype)
        except KeyError:
            raise InputError(f"{self.topic}: message type {self.msgtype} is not a standard ROS 2 type") from None
        except Exception as exc:
            raise InputError(f"{self.topic}: a message does not decode as {self.msgtype} "
                             f"({type(exc).__name__}: {exc})") from None


class Ros2Bag:
    """A rosbag2 bag opened for reading: ``topics()``, ``messages()``, ``truncations``."""

    def __init__(self, path: str | os.PathLike):
        self.path = os.fspath(path)
        self.metadata: dict[str, Any] | None = None
        self.storage = "mcap"
        if os.path.isdir(self.path):
            self.metadata = _read_metadata(self.path)
            info = self.metadata
            self.storage = str(info.get("storage_identifier", "mcap"))
            files = [os.path.join(self.path, f) for f in info.get("relative_file_paths") or []]
            if not files:
                raise InputError("bag metadata.yaml lists no files (relative_file_paths)", self.path)
            missing = [f for f in files if not os.path.isfile(f)]
            if missing:
                raise InputError(f"bag file {os.path.basename(missing[0])} listed in metadata.yaml is missing",
                                 self.path)
            if self.storage not in ("mcap", "sqlite3"):
                raise InputError(f"bag storage {self.storage!r} is not supported (mcap or sqlite3)", self.path)
            mode = str(info.get("compression_mode") or "").lower()
            if self.storage == "mcap" and mode in ("file", "message"):
                raise InputError(f"bag is compressed per {mode} ({info.get('compression_format')}); "
                                 f"run 'ros2 bag decompress' first", self.path)
            self.files = files
        else:
            self.files = [self.path]
        self.truncations: list[str] = []
        self._topics: dict[str, str] | None = None  # a bag does not change while it is read

    # -- topics ---------------------------------------------------------------------------

    def topics(self) -> dict[str, str]:
        """ROS type of every topic (``sensor_msgs/msg/PointCloud2``), in the order declared."""
        if self._topics is None:
            self._topics = self._read_topics()
        return dict(self._topics)

    def _read_topics(self) -> dict[str, str]:
        out: dict[str, str] = {}
        if self.storage == "sqlite3":
            reader = self._sqlite()
            try:
                for c in reader.connections:
                    out.setdefault(c.topic, c.msgtype)
            finally:
                reader.close()
            return out
        for f in self.files:
            with Recording(f) as rec:
                for ch, schema in _channels(rec):
                    if ch.message_encoding == CDR and schema is not None:
                        out.setdefault(ch.topic, schema.name)
        return out

    def custom_data(self) -> dict[str, str]:
        """``custom_data`` of the bag's rosbag2 metadata: from ``metadata.yaml``, or for a lone
        MCAP file from the ``rosbag2`` metadata record rosbag2 (and rosbags) write into it."""
        if self.metadata is not None:
            return dict(self.metadata.get("custom_data") or {})
        with Recording(self.path) as rec:
            text = rec.metadata().get("rosbag2", {}).get("serialized_metadata")
        if not text:
            return {}
        try:
            from ruamel.yaml import YAML

            doc = YAML(typ="safe").load(text)
            info = doc.get("rosbag2_bagfile_information", doc) if isinstance(doc, dict) else {}
            return dict(info.get("custom_data") or {})
        except Exception:  # a damaged record only costs the hint
            return {}

    def describe_topics(self) -> str:
        return ", ".join(f"{t} ({ty})" for t, ty in self.topics().items()) or "none"

    # -- messages -------------------------------------------------------------------------

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
        """CDR messages in log-time order (file after file); a cut file ends its part early
        and adds a line to :attr:`truncations`."""
        wanted = None if topics is None else set(topics)
        self.truncations = []
        if self.storage == "sqlite3":
            yield from self._sqlite_messages(wanted)
            return
        for f in self.files:
            with Recording(f) as rec:
                for m in rec.messages(None if wanted is None else sorted(wanted)):
                    if m.channel.message_encoding != CDR or m.schema is None:
                        continue
                    yield BagMessage(m.topic, m.schema.name, m.log_time, m.data)
                if rec.truncation is not None:
                    self.truncations.append(f"{f}: {rec.truncation.describe()}")

    def _sqlite(self):
        from rosbags.rosbag2 import Reader

        try:
            reader = Reader(self.path)
            reader.open()
        except Exception as exc:
            raise InputError(f"cannot open the bag ({exc})", self.path) from None
        return reader

    def _sqlite_messages(self, wanted: set[str] | None) -> Iterator[BagMessage]:
        reader = self._sqlite()
        try:
            conns = [c for c in reader.connections if wanted is None or c.topic in wanted]
            if not conns:
                return
            it = reader.messages(connections=conns)
            n = 0
            while True:
                try:
                    conn, t, data = next(it)
                except StopIteration:
                    return
                except Exception as exc:  # a damaged database: keep what was read
                    self.truncations.append(f"{self.path}: bag readable only in part ({type(exc).__name__}: "
                                            f"{exc}); {n} messages read")
                    return
                n += 1
                yield BagMessage(conn.topic, conn.msgtype, int(t), bytes(data))
        finally:
            reader.close()

    def warn_if_truncated(self, stream=None) -> bool:
        for line in self.truncations:
            (stream or sys.stderr).write(f"warning: {line}\n")
        return bool(self.truncations)


def _read_metadata(folder: str) -> dict[str, Any]:
    from ruamel.yaml import YAML

    path = os.path.join(folder, METADATA_FILE)
    try:
        with open(path, encoding="utf-8") as f:
            doc = YAML(typ="safe").load(f)
    except OSError as exc:
        raise InputError(exc.strerror or str(exc), path) from None
    except Exception as exc:  # ruamel's parser errors
        raise InputError(f"not YAML ({type(exc).__name__})", path) from None
    info = doc.get("rosbag2_bagfile_information") if isinstance(doc, dict) else None
    if not isinstance(info, dict):
        raise InputError("not a rosbag2 metadata file (no rosbag2_bagfile_information)", path)
    return info
