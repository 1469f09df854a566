"""The storage files of a rosbag2 bag, written through public APIs only.

- MCAP (``<bag>.mcap``): the ``mcap`` library's ``Writer``, as the rosbag2 MCAP plugin lays
  it out: profile ``ros2``, one schema per message type (``ros2msg`` or ``ros2idl``, the
  message definition), one channel per topic (``cdr``, metadata ``offered_qos_profiles``
  as YAML and ``topic_type_hash``), chunks of about 1 MiB with message indexes, and at the
  end a ``rosbag2`` metadata record with the bag's metadata.yaml text, then the summary.
  ``flush()`` closes the open chunk and flushes the file (``Writer.flush``), so a killed
  recorder leaves every flushed chunk readable by a streaming reader.
- sqlite3 (``<bag>.db3``): Python's ``sqlite3`` with the rosbag2 schema version 4 tables
  that rosbags and rosbag2 read; ``flush()`` commits the transaction.

Both take ``(channel id, log time ns, CDR bytes)`` per message and know nothing of ROS.
"""
from __future__ import annotations

import sqlite3
from pathlib import Path

import yaml

CHUNK_SIZE = 2 ** 20          # close an MCAP chunk past 1 MiB (rosbag2's and rosbags' default)


class StorageError(RuntimeError):
    """The storage file cannot be created or written."""


def qos_yaml(profiles) -> str:
    """offered_qos_profiles as the YAML text rosbag2 stores with a topic (a list of dicts)."""
    return yaml.safe_dump(profiles, default_flow_style=False, sort_keys=False).strip()


def msgdef_encoding(msgdef: str) -> str:
    """``ros2idl`` for an IDL definition (rosbags' generated IDL starts so), else ``ros2msg``."""
    return "ros2idl" if msgdef.startswith("=" * 80 + "\nIDL: ") else "ros2msg"


class McapStorage:
    """A rosbag2 MCAP storage file written by the mcap library."""

    suffix = ".mcap"

    def __init__(self, path: Path, compression: str | None = None):
        from mcap.writer import CompressionType, Writer
        kinds = {None: CompressionType.NONE, "zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4}
        if compression not in kinds:
            raise StorageError(f"unknown MCAP chunk compression {compression!r}; valid: zstd, lz4")
        self.path = path
        self._file = open(path, "xb")
        self._writer = Writer(self._file, chunk_size=CHUNK_SIZE, compression=kinds[compression])
        self._writer.start(profile="ros2")
        self._schemas = {}
        self.add_message = self._writer.add_message      # (channel, log time, data, publish time)

    def add_connection(self, topic: str, msgtype: str, msgdef: str, rihs01: str, qos_profiles) -> int:
        schema = self._schemas.get(msgtype)
        if schema is None:
            schema = self._schemas[msgtype] = self._writer.register_schema(
                msgtype, msgdef_encoding(msgdef), msgdef.encode())
        return self._writer.register_channel(topic, "cdr", schema, {
            "offered_qos_profiles": qos_yaml(qos_profiles), "topic_type_hash": rihs01})

    def write(self, channel: int, log_time: int, data) -> None:
        self.add_message(channel, log_time, data, log_time)

    def write_many(self, items) -> None:
        """``items``: (channel, log time, data) in log time order."""
        add = self.add_message
        for channel, t, data in items:
            add(channel, t, data, t)

    def flush(self) -> None:
        self._writer.flush()

    def close(self, metadata_text: str) -> None:
        self._writer.add_metadata("rosbag2", {"serialized_metadata": metadata_text})
        self._writer.finish()
        self._file.close()


class Sqlite3Storage:
    """A rosbag2 sqlite3 storage file (schema version 4) written with Python's sqlite3."""

    suffix = ".db3"
    SCHEMA = """
    CREATE TABLE schema(schema_version INTEGER PRIMARY KEY, ros_distro TEXT NOT NULL);
    CREATE TABLE metadata(id INTEGER PRIMARY KEY, metadata_version INTEGER NOT NULL, metadata TEXT NOT NULL);
    CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT NOT NULL,
      serialization_format TEXT NOT NULL, offered_qos_profiles TEXT NOT NULL,
      type_description_hash TEXT NOT NULL);
    CREATE TABLE message_definitions(id INTEGER PRIMARY KEY, topic_type TEXT NOT NULL,
      encoding TEXT NOT NULL, encoded_message_definition TEXT NOT NULL,
      type_description_hash TEXT NOT NULL);
    CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER NOT NULL,
      timestamp INTEGER NOT NULL, data BLOB NOT NULL);
    CREATE INDEX timestamp_idx ON messages (timestamp ASC);
    INSERT INTO schema(schema_version, ros_distro) VALUES (4, 'jazzy');
    """

    def __init__(self, path: Path, compression: str | None = None, version: int = 9):
        if compression:
            raise StorageError("sqlite3 storage does not compress; use mcap for compression")
        if path.exists():
            raise StorageError(f"{path} exists already")
        self.path = path
        self.version = version
        self._db = sqlite3.connect(path, check_same_thread=False)   # (the recorder's lock serialises)
        self._db.executescript(self.SCHEMA)
        self._types = set()
        self._topics = 0

    def add_connection(self, topic: str, msgtype: str, msgdef: str, rihs01: str, qos_profiles) -> int:
        if msgtype not in self._types:
            self._types.add(msgtype)
            self._db.execute("INSERT INTO message_definitions (topic_type, encoding, encoded_message_definition,"
                             " type_description_hash) VALUES(?, ?, ?, ?)",
                             (msgtype, msgdef_encoding(msgdef), msgdef, rihs01))
        self._topics += 1
        self._db.execute("INSERT INTO topics VALUES(?, ?, ?, ?, ?, ?)",
                         (self._topics, topic, msgtype, "cdr", qos_yaml(qos_profiles), rihs01))
        return self._topics

    def write(self, channel: int, log_time: int, data) -> None:
        self._db.execute("INSERT INTO messages (topic_id, timestamp, data) VALUES(?, ?, ?)",
                         (channel, log_time, bytes(data)))

    def write_many(self, items) -> None:
        self._db.executemany("INSERT INTO messages (topic_id, timestamp, data) VALUES(?, ?, ?)",
                             ((c, t, bytes(d)) for c, t, d in items))

    def flush(self) -> None:
        self._db.commit()

    def close(self, metadata_text: str) -> None:
        self._db.execute("INSERT INTO metadata(metadata_version, metadata) VALUES(?, ?)",
                         (self.version, metadata_text))
        self._db.commit()
        self._db.close()


STORAGE_CLASSES = {"mcap": McapStorage, "sqlite3": Sqlite3Storage}


def open_storage(bag_dir: Path, storage: str, compression: str | None = None):
    """Create ``bag_dir`` (which must not exist) and its storage file ``<name><suffix>``."""
    cls = STORAGE_CLASSES[storage]
    if compression not in (None, "zstd", "lz4") or (compression and cls is Sqlite3Storage):
        raise StorageError(f"compression {compression!r} is not available for {storage} (mcap: zstd, lz4)")
    try:
        bag_dir.mkdir(parents=True)
        return cls(bag_dir / f"{bag_dir.name}{cls.suffix}", compression)
    except (OSError, sqlite3.Error) as err:
        raise StorageError(f"cannot create bag {bag_dir}: {err}") from None
