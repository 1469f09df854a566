"""Repair ("reindex") a bag whose recorder never closed it (SIGKILL, power loss, crash).

What such a bag looks like: ``metadata.yaml`` as written at open / on each new topic
(storage file, topics, types, hashes, QoS, custom_data; message counts 0), and

- MCAP: header, schema/channel records and every chunk flushed so far (the recorder
  closes and flushes a chunk every ``flush_period``), possibly a truncated record at the
  end, no summary and no footer. A streaming MCAP reader reads it up to the truncation;
  rosbags' reader refuses it (no footer).
- sqlite3: every message committed so far (the recorder commits every flush_period);
  sqlite rolls back the uncommitted rest when the file is opened.

:func:`reindex` reads what is there and rewrites a complete bag in place: the storage file
is replaced by a new one with summary and footer (the old one is kept as
``<file>.truncated`` unless ``backup=False``) and ``metadata.yaml`` gets the real counts
and ``custom_data["reindexed"]``. Command line: ``python scripts/record.py --reindex DIR``.
"""
from __future__ import annotations

import shutil
import sqlite3
from pathlib import Path

from ruamel.yaml import YAML


class RepairError(RuntimeError):
    """The directory is not a bag this module can repair."""


def _load_metadata(bag):
    path = Path(bag) / "metadata.yaml"
    if not path.exists():
        raise RepairError(f"{bag}: no metadata.yaml: not a rosbag2 directory")
    info = YAML(typ="safe").load(path.read_text())["rosbag2_bagfile_information"]
    return info


def read_mcap_stream(path):
    """(schemas, channels, messages, complete) of an MCAP file, read sequentially up to
    the first truncated or corrupt record. ``messages``: [(channel_id, log_time, data)];
    ``complete``: the footer was reached."""
    from mcap.records import Channel, Footer, Message, Schema
    from mcap.stream_reader import StreamReader

    schemas, channels, messages = {}, {}, []
    complete = False
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f, record_size_limit=1 << 31).records:
                if isinstance(record, Message):
                    messages.append((record.channel_id, record.log_time, bytes(record.data)))
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Footer):
                    complete = True
        except Exception:  # noqa: BLE001 - truncated tail: keep everything before it
            pass
    return schemas, channels, messages, complete


def _from_mcap(path, topic_meta):
    from rosbags.rosbag2.metadata import parse_qos

    schemas, channels, messages, complete = read_mcap_stream(path)
    conns = {}
    for cid, ch in channels.items():
        schema = schemas.get(ch.schema_id)
        if schema is None:
            continue
        qos = ch.metadata.get("offered_qos_profiles", "")
        meta = topic_meta.get(ch.topic, {})
        conns[cid] = dict(topic=ch.topic, msgtype=schema.name,
                          msgdef=schema.data.decode() if isinstance(schema.data, bytes)
                          else schema.data,
                          rihs01=meta.get("type_description_hash"),
                          qos=parse_qos(qos) if qos else [],
                          fmt=ch.message_encoding)
    return conns, messages, complete


def _from_sqlite(path, topic_meta):
    from rosbags.rosbag2.metadata import parse_qos

    db = sqlite3.connect(f"file:{path}", uri=True)
    try:
        defs = {}
        try:
            for name, encoding, text, digest in db.execute(
                    "SELECT topic_type, encoding, encoded_message_definition,"
                    " type_description_hash FROM message_definitions"):
                defs[name] = (text, digest)
        except sqlite3.DatabaseError:
            pass
        conns = {}
        for cid, name, msgtype, fmt, qos, digest in db.execute(
                "SELECT id, name, type, serialization_format, offered_qos_profiles,"
                " type_description_hash FROM topics"):
            msgdef, def_digest = defs.get(msgtype, (None, None))
            conns[cid] = dict(topic=name, msgtype=msgtype, msgdef=msgdef,
                              rihs01=digest or def_digest
                              or topic_meta.get(name, {}).get("type_description_hash"),
                              qos=parse_qos(qos) if qos else [], fmt=fmt)
        messages = [(cid, ts, bytes(data)) for cid, ts, data in db.execute(
            "SELECT topic_id, timestamp, data FROM messages ORDER BY id")]
    finally:
        db.close()
    return conns, messages, False


def reindex(bag, backup=True):
    """Rewrite the bag directory ``bag`` as a complete rosbag2 bag; see the module doc.

    Returns {"messages": n, "topics": {topic: count}, "was_complete": bool}.
    """
    from rosbags.rosbag2 import StoragePlugin, Writer

    from .recorder import type_info

    bag = Path(bag)
    info = _load_metadata(bag)
    storage = info.get("storage_identifier", "mcap")
    files = info.get("relative_file_paths") or []
    if len(files) != 1:
        raise RepairError(f"{bag}: expected one storage file, metadata lists {files}")
    src = bag / files[0]
    if not src.exists():
        raise RepairError(f"{bag}: storage file {src.name} missing")
    topic_meta = {t["topic_metadata"]["name"]: t["topic_metadata"]
                  for t in info.get("topics_with_message_count") or []}
    if storage == "mcap":
        conns, messages, complete = _from_mcap(src, topic_meta)
    elif storage == "sqlite3":
        conns, messages, complete = _from_sqlite(src, topic_meta)
    else:
        raise RepairError(f"{bag}: cannot repair storage {storage!r}")

    tmp_parent = bag.parent / f".{bag.name}.reindex"
    shutil.rmtree(tmp_parent, ignore_errors=True)
    tmp_parent.mkdir()
    out = tmp_parent / bag.name
    counts = {}
    try:
        writer = Writer(out, version=int(info.get("version", 9)),
                        storage_plugin=StoragePlugin[storage.upper()])
        for key, value in (info.get("custom_data") or {}).items():
            writer.set_custom_data(str(key), str(value))
        writer.set_custom_data("reindexed", f"{len(messages)} messages recovered from "
                               f"{src.name} ({'complete' if complete else 'not closed'})")
        writer.open()
        new = {}
        for cid, c in conns.items():
            msgdef, rihs01 = c["msgdef"], c["rihs01"]
            if not msgdef or not rihs01:
                msgdef, rihs01, _ = type_info(c["msgtype"])
            new[cid] = writer.add_connection(c["topic"], c["msgtype"], msgdef=msgdef,
                                             rihs01=rihs01, serialization_format=c["fmt"],
                                             offered_qos_profiles=c["qos"])
            counts[c["topic"]] = 0
        for cid, ts, data in messages:
            conn = new.get(cid)
            if conn is None:
                continue
            writer.write(conn, ts, data)
            counts[conn.topic] += 1
        writer.close()
        new_file = next(p for p in out.iterdir() if p.name != "metadata.yaml")
        if backup:
            src.replace(src.with_name(src.name + ".truncated"))
        else:
            src.unlink()
        for extra in (src.with_name(src.name + "-journal"), src.with_name(src.name + "-wal"),
                      src.with_name(src.name + "-shm")):
            if extra.exists():
                extra.unlink()
        new_file.replace(bag / new_file.name)
        (out / "metadata.yaml").replace(bag / "metadata.yaml")
    finally:
        shutil.rmtree(tmp_parent, ignore_errors=True)
    return {"messages": sum(counts.values()), "topics": counts, "was_complete": complete}
