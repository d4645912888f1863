"""MCAP bags in the rosbag2 layout, written and read without rosbag2 (which is not on PyPI).

A bag is a directory ``NAME/`` holding ``NAME_0.mcap`` and ``metadata.yaml``
(``rosbag2_bagfile_information`` version 9), so ``ros2 bag info/play``, Foxglove, PlotJuggler and
``mcap_ros2.reader`` open it. Layout facts (rosbag2's storage_mcap plugin and metadata format):

- MCAP profile ``ros2``; schema name ``pkg/msg/Type``; schema encoding ``ros2msg`` with the
  type's .msg text followed, for each dependency (depth first, each once), by
  ``"\\n" + "=" * 80 + "\\nMSG: pkg/Type\\n"`` and its text; message encoding ``cdr``;
  channel metadata ``offered_qos_profiles`` (YAML) and ``topic_type_hash`` (RIHS01).
- Where the recorder knows a message's sender, each publisher of a topic has a channel of its
  own, with ``publisher_gid`` (the DDS GID, hex) and ``publisher_node`` in its metadata (an
  addition of this project; rosbag2 keeps one channel per topic, and readers merge them).
- Messages are stored as the serialized CDR bytes received from DDS, never re-encoded.

Crash safety: chunks are written (and flushed) as they fill, and ``metadata.yaml`` is written at
open, while recording (``update_metadata``; the recorder does it every 0.5 s) and at close, so a
bag whose writer was killed stays readable up to its last complete chunk. ``read_bag`` and
``iter_bag`` read such a file, and files damaged in the middle (every chunk that passes its CRC
is read), and report ``truncated`` / ``damaged``. ``recover_bag`` (``ros2 run kac_tools bag
recover BAG_DIR``, like ``ros2 bag reindex``) rewrites a crashed or damaged bag into a finished
MCAP file that every reader opens, with a metadata.yaml that counts what it holds.

Message definitions come from the ament index share directories (``AMENT_PREFIX_PATH``), or
from a dict given by the caller (tests, foreign types); no rclpy import in this module.
"""
from __future__ import annotations

import json
import os
import re
import struct
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Iterator, Mapping

PRIMITIVES = {
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32",
    "uint32", "int64", "uint64", "string", "wstring",
}
SEPARATOR = "=" * 80
METADATA_VERSION = 9
ROS_DISTRO = os.environ.get("ROS_DISTRO", "kilted")

# rosbag2's YAML for one offered QoS profile; "infinite" durations as rosbag2 writes them.
_INF = "    sec: 9223372036\n    nsec: 854775807\n"


def qos_yaml(reliable: bool = True, transient_local: bool = False, depth: int = 10,
             history: int = 1) -> str:
    """The ``offered_qos_profiles`` string rosbag2 stores for a publisher (enum values as ints:
    history 1 keep-last, 2 keep-all, 3 unknown, which is what DDS discovery reports for another
    process's publisher, with depth 0)."""
    return (f"- history: {history}\n"
            f"  depth: {depth}\n"
            f"  reliability: {1 if reliable else 2}\n"
            f"  durability: {1 if transient_local else 2}\n"
            f"  deadline:\n{_INF}  lifespan:\n{_INF}"
            "  liveliness: 1\n"
            f"  liveliness_lease_duration:\n{_INF}"
            "  avoid_ros_namespace_conventions: false\n")


def parse_qos(text: str) -> list[dict]:
    """An ``offered_qos_profiles`` string as a list of dicts (one per recorded publisher) with
    ``history``, ``depth``, ``reliability`` and ``durability`` as ints; [] if empty."""
    import yaml

    try:
        offers = yaml.safe_load(text or "") or []
    except yaml.YAMLError as exc:
        raise ValueError(f"offered_qos_profiles is not YAML: {exc}") from None
    if not isinstance(offers, list) or not all(isinstance(o, dict) for o in offers):
        raise ValueError(f"offered_qos_profiles is not a list of profiles: {text!r}")
    return [{k: int(o.get(k, d)) for k, d in (("history", 3), ("depth", 0), ("reliability", 1),
                                               ("durability", 2))} for o in offers]


def _share_dirs() -> list[Path]:
    return [Path(p) / "share" for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]


def _split_type(type_name: str) -> tuple[str, str]:
    """'pkg/msg/Type' or 'pkg/Type' -> ('pkg', 'Type')."""
    parts = type_name.split("/")
    if len(parts) == 3 and parts[1] == "msg":
        return parts[0], parts[2]
    if len(parts) == 2:
        return parts[0], parts[1]
    raise ValueError(f"not a message type name: {type_name!r} (expected pkg/msg/Type)")


class MessageDefinitions:
    """Finds .msg texts and RIHS01 type hashes; ``extra`` maps 'pkg/msg/Type' -> .msg text."""

    def __init__(self, extra: Mapping[str, str] | None = None):
        self._extra = {self.full_name(k): v for k, v in (extra or {}).items()}

    @staticmethod
    def full_name(type_name: str) -> str:
        pkg, name = _split_type(type_name)
        return f"{pkg}/msg/{name}"

    def _find(self, type_name: str, suffix: str) -> Path | None:
        pkg, name = _split_type(type_name)
        for share in _share_dirs():
            path = share / pkg / "msg" / f"{name}{suffix}"
            if path.is_file():
                return path
        return None

    def text(self, type_name: str) -> str:
        full = self.full_name(type_name)
        if full in self._extra:
            return self._extra[full]
        path = self._find(full, ".msg")
        if path is None:
            raise LookupError(f"no message definition for {full} on AMENT_PREFIX_PATH")
        return path.read_text()

    def type_hash(self, type_name: str) -> str:
        path = self._find(type_name, ".json")
        if path is None:
            return ""
        full = self.full_name(type_name)
        for entry in json.loads(path.read_text()).get("type_hashes", []):
            if entry.get("type_name") == full:
                return entry.get("hash_string", "")
        return ""

    @staticmethod
    def dependencies(type_name: str, text: str) -> list[str]:
        """Non-primitive field types of a .msg text, in order of appearance, as pkg/msg/Type."""
        pkg, _ = _split_type(type_name)
        deps: list[str] = []
        for line in text.splitlines():
            line = line.split("#", 1)[0].strip()
            if not line:
                continue
            base = re.sub(r"\[.*?\]$", "", line.split()[0])
            base = base.split("<=")[0]
            if base in PRIMITIVES:
                continue
            dep = f"{base.split('/')[0]}/msg/{base.split('/')[-1]}" if "/" in base else f"{pkg}/msg/{base}"
            if base == "Header":  # ROS 1 style shorthand still accepted by rosidl
                dep = "std_msgs/msg/Header"
            if dep not in deps:
                deps.append(dep)
        return deps

    def schema(self, type_name: str) -> str:
        """The full ros2msg schema text: the type's text, then each dependency once, depth first."""
        root = self.full_name(type_name)
        out = [self.text(root).rstrip("\n")]
        seen = {root}

        def visit(name: str) -> None:
            for dep in self.dependencies(name, self.text(name)):
                if dep in seen:
                    continue
                seen.add(dep)
                pkg, short = _split_type(dep)
                out.append(f"{SEPARATOR}\nMSG: {pkg}/{short}\n{self.text(dep).rstrip(chr(10))}")
                visit(dep)

        visit(root)
        return "\n".join(out) + "\n"


def header_stamp_ns(cdr: bytes) -> int | None:
    """The stamp of a CDR message whose first field is a builtin_interfaces/Time (Header, Clock).

    The 4-byte encapsulation header is followed by int32 sec and uint32 nanosec, little-endian
    when the representation id is CDR_LE (0x0001). Lets the recorder stamp a message with its
    sim time without deserializing it."""
    if len(cdr) < 12:
        return None
    little = cdr[1] & 0x01
    sec, nsec = struct.unpack("<iI" if little else ">iI", cdr[4:12])
    return sec * 1_000_000_000 + nsec


@dataclass
class _Topic:
    name: str
    type: str
    qos: str
    type_hash: str
    channel_id: int
    count: int = 0
    #: channels of this topic per publisher (GID hex, node), registered at its first message
    #: (a sender whose node name the graph did not know yet gets a second channel once it does)
    publisher_channels: dict = field(default_factory=dict)


class BagWriter:
    """Writes one rosbag2-layout MCAP bag. ``write`` takes serialized CDR bytes."""

    def __init__(self, bag_dir: str | Path, definitions: MessageDefinitions | None = None,
                 chunk_size: int = 256 * 1024, compression: str = "zstd",
                 custom_data: Mapping[str, str] | None = None):
        from mcap.writer import CompressionType, Writer

        self.bag_dir = Path(bag_dir)
        if self.bag_dir.exists() and any(self.bag_dir.iterdir()):
            raise FileExistsError(f"bag directory {self.bag_dir} exists and is not empty")
        self.bag_dir.mkdir(parents=True, exist_ok=True)
        self.file_name = f"{self.bag_dir.name}_0.mcap"
        self._defs = definitions or MessageDefinitions()
        self._stream = open(self.bag_dir / self.file_name, "wb")
        self._writer = Writer(self._stream, chunk_size=chunk_size,
                              compression={"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                                           "none": CompressionType.NONE}[compression])
        self._writer.start(profile="ros2", library="kac_tools.bags.bag")
        self._custom = dict(custom_data or {})
        # the custom data (provenance, planned steps) also inside the .mcap, right after its
        # header: a bag whose metadata.yaml was lost still says what it was meant to hold
        self._writer.add_metadata(CUSTOM_DATA_RECORD, {k: str(v) for k, v in self._custom.items()})
        self._schemas: dict[str, int] = {}
        self._topics: dict[str, _Topic] = {}
        self._start: int | None = None
        self._end: int | None = None
        self._count = 0
        self._closed = False
        self._write_metadata()

    def add_topic(self, topic: str, type_name: str, qos: str | None = None) -> None:
        if topic in self._topics:
            return
        full = MessageDefinitions.full_name(type_name)
        if full not in self._schemas:
            self._schemas[full] = self._writer.register_schema(
                name=full, encoding="ros2msg", data=self._defs.schema(full).encode())
        type_hash = self._defs.type_hash(full)
        qos = qos if qos is not None else qos_yaml()
        channel = self._writer.register_channel(
            topic=topic, message_encoding="cdr", schema_id=self._schemas[full],
            metadata={"offered_qos_profiles": qos, "topic_type_hash": type_hash})
        self._topics[topic] = _Topic(topic, full, qos, type_hash, channel)
        self._write_metadata()

    def write(self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int | None = None,
              publisher: tuple[str, str] | None = None) -> None:
        """One message of an added topic. ``publisher`` = (GID hex, node name) of the sender
        where it is known: each publisher's messages go to a channel of their own whose
        metadata says ``publisher_gid`` and ``publisher_node`` (what the analysis separates
        the plant's states from anyone else's by; stock MCAP readers merge a topic's
        channels)."""
        entry = self._topics[topic]
        entry.count += 1
        channel_id = entry.channel_id if publisher is None else \
            self._publisher_channel(entry, *publisher)
        self._writer.add_message(channel_id=channel_id, log_time=log_time_ns, data=bytes(data),
                                 publish_time=log_time_ns if publish_time_ns is None else publish_time_ns,
                                 sequence=entry.count)
        self._count += 1
        self._start = log_time_ns if self._start is None else min(self._start, log_time_ns)
        self._end = log_time_ns if self._end is None else max(self._end, log_time_ns)

    def _publisher_channel(self, entry: _Topic, gid: str, node: str) -> int:
        channel = entry.publisher_channels.get((gid, node))
        if channel is None:
            channel = entry.publisher_channels[(gid, node)] = self._writer.register_channel(
                topic=entry.name, message_encoding="cdr", schema_id=self._schemas[entry.type],
                metadata={"offered_qos_profiles": entry.qos, "topic_type_hash": entry.type_hash,
                          "publisher_gid": gid, "publisher_node": node})
        return channel

    @property
    def message_count(self) -> int:
        return self._count

    def topic_counts(self) -> dict[str, int]:
        return {t.name: t.count for t in self._topics.values()}

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._writer.finish()
        self._stream.close()
        self._write_metadata()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def update_metadata(self) -> None:
        """Rewrite metadata.yaml with the counts so far (the recorder calls it while it
        records, so a killed recorder leaves metadata that says what was written)."""
        if not self._closed:
            self._write_metadata()

    def _write_metadata(self) -> None:
        write_metadata(self.bag_dir, metadata_yaml(self.file_name, list(self._topics.values()),
                                                   self._start, self._end, self._count,
                                                   self._custom))


def write_metadata(bag_dir: Path, text: str) -> None:
    """metadata.yaml written to a temporary name and renamed: never half a file."""
    tmp = Path(bag_dir) / ".metadata.yaml.tmp"
    tmp.write_text(text)
    os.replace(tmp, Path(bag_dir) / "metadata.yaml")


def _q(text: str) -> str:
    return json.dumps(text)  # a JSON string is a valid YAML double-quoted scalar


def metadata_yaml(file_name: str, topics: list[_Topic], start: int | None, end: int | None,
                  count: int, custom: Mapping[str, str]) -> str:
    start = start or 0
    duration = (end - start) if end is not None else 0
    lines = ["rosbag2_bagfile_information:",
             f"  version: {METADATA_VERSION}",
             "  storage_identifier: mcap",
             "  duration:", f"    nanoseconds: {duration}",
             "  starting_time:", f"    nanoseconds_since_epoch: {start}",
             f"  message_count: {count}",
             "  topics_with_message_count:" + ("" if topics else " []")]
    for t in topics:
        lines += ["    - topic_metadata:",
                  f"        name: {_q(t.name)}",
                  f"        type: {t.type}",
                  "        serialization_format: cdr",
                  f"        offered_qos_profiles: {_q(t.qos)}",
                  f"        type_description_hash: {t.type_hash}",
                  f"      message_count: {t.count}"]
    lines += ['  compression_format: ""', '  compression_mode: ""',
              "  relative_file_paths:", f"    - {file_name}",
              "  files:", f"    - path: {file_name}",
              "      starting_time:", f"        nanoseconds_since_epoch: {start}",
              "      duration:", f"        nanoseconds: {duration}",
              f"      message_count: {count}"]
    if custom:
        lines.append("  custom_data:")
        lines += [f"    {k}: {_q(str(v))}" for k, v in sorted(custom.items())]
    else:
        lines.append("  custom_data: ~")
    lines.append(f"  ros_distro: {ROS_DISTRO}")
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------------------- reading

@dataclass
class BagMessage:
    topic: str
    type: str
    log_time_ns: int
    message: object          # decoded by mcap_ros2 (attribute access like the ROS message)
    publisher_node: str | None = None   # the sender's node, where the recorder knew it
    publisher_gid: str | None = None    # the sender's DDS publisher GID (hex), likewise


@dataclass
class Bag:
    path: Path
    metadata: dict
    messages: list[BagMessage] = field(default_factory=list)
    truncated: bool = False  # the file ended early (writer killed); messages hold what was readable
    damaged: list = field(default_factory=list)   # (file, start, end) byte ranges skipped

    def topic(self, name: str) -> list[BagMessage]:
        return [m for m in self.messages if m.topic == name]

    @property
    def custom_data(self) -> dict:
        return (self.metadata.get("rosbag2_bagfile_information", {}) or {}).get("custom_data") or {}


#: name of the MCAP Metadata record that holds the bag's custom data (also in metadata.yaml)
CUSTOM_DATA_RECORD = "kac_custom_data"
#: key :func:`read_metadata` sets when a bag has no metadata.yaml
METADATA_MISSING = "kac_metadata_missing"


def mcap_files(bag_dir: str | Path) -> list[Path]:
    bag_dir = Path(bag_dir)
    files = sorted(bag_dir.glob("*.mcap"))
    if not files:
        raise FileNotFoundError(f"{bag_dir} holds no .mcap file: not a bag directory")
    return files


def _native_decoder(type_name: str):
    """rclpy's C deserializer for a type when ROS is importable (about 10x faster than the
    pure-Python mcap_ros2 decoder), else None."""
    try:
        import importlib

        from rclpy.serialization import deserialize_message
        pkg, kind, name = type_name.split("/")
        cls = getattr(importlib.import_module(f"{pkg}.{kind}"), name)
    except (ImportError, AttributeError, ValueError):
        return None
    return lambda data: deserialize_message(data, cls)


MAGIC = b"\x89MCAP0\r\n"
_OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 0x02, 0x03, 0x04, 0x05, 0x06
_KNOWN_OPCODES = frozenset(range(0x01, 0x10))


def _parse_record(opcode: int, body: bytes):
    """One top-level MCAP record from its bytes (mcap's own record classes); chunks are
    decompressed and CRC-checked here, so a damaged chunk raises."""
    from io import BytesIO

    from mcap.data_stream import ReadDataStream
    from mcap.records import Channel, Chunk, Footer, Message, Schema
    from mcap.stream_reader import breakup_chunk

    stream = ReadDataStream(BytesIO(body))
    if opcode == _OP_CHUNK:
        chunk = Chunk.read(stream)
        return breakup_chunk(chunk, validate_crc=True)
    if opcode == _OP_SCHEMA:
        return [Schema.read(stream)]
    if opcode == _OP_CHANNEL:
        return [Channel.read(stream)]
    if opcode == _OP_MESSAGE:
        return [Message.read(stream, len(body))]
    if opcode == _OP_FOOTER:
        return [Footer.read(stream)]
    return []   # indexes, statistics, attachments, data end: not needed to read messages


def _next_good_chunk(data: bytes, start: int) -> int | None:
    """Offset of the next chunk record at or after ``start`` that parses and passes its CRC."""
    n = len(data)
    p = data.find(b"\x06", start)
    while p != -1:
        if p + 9 <= n:
            length = int.from_bytes(data[p + 1:p + 9], "little")
            if p + 9 + length <= n and length >= 36:
                try:
                    _parse_record(_OP_CHUNK, data[p + 9:p + 9 + length])
                    return p
                except Exception:  # noqa: BLE001 - not a chunk start, or a damaged one
                    pass
        p = data.find(b"\x06", p + 1)
    return None


def iter_raw(path: str | Path, status: dict | None = None) -> Iterator[tuple]:
    """(schema, channel, message) of every readable message of one MCAP file, in file order,
    undecoded. Unlike a stock reader it survives damage:

    - a file that ends early (writer killed) yields everything up to its last complete chunk;
      ``status['truncated'] = True``;
    - a damaged record in the middle (bad CRC, bad length, garbage) is skipped up to the next
      chunk that passes its CRC, and reading goes on; each skipped byte range is appended to
      ``status['damaged']`` as (file, start, end);
    - messages whose channel was defined in a damaged chunk are yielded once a later copy of
      the definition (the summary section) is found, or counted in
      ``status['orphaned']``."""
    status = status if status is not None else {}
    status.setdefault("truncated", False)
    status.setdefault("damaged", [])
    status.setdefault("orphaned", 0)
    data = Path(path).read_bytes()
    n = len(data)
    schemas: dict[int, object] = {}
    channels: dict[int, object] = {}
    pending: list = []

    def skip(frm: int) -> int | None:
        nxt = _next_good_chunk(data, frm + 1)
        status["damaged"].append((str(path), frm, n if nxt is None else nxt))
        return nxt

    pos = len(MAGIC) if data.startswith(MAGIC) else skip(0)
    finished = False
    while pos is not None and pos < n:
        if pos + 9 > n:
            status["truncated"] = True
            break
        opcode = data[pos]
        end = pos + 9 + int.from_bytes(data[pos + 1:pos + 9], "little")
        if opcode not in _KNOWN_OPCODES or end > n:
            nxt = _next_good_chunk(data, pos + 1)
            if nxt is None and opcode in _KNOWN_OPCODES and not data.endswith(MAGIC):
                status["truncated"] = True   # the last record was cut short: a killed writer
                break
            pos = skip(pos)
            continue
        try:
            records = _parse_record(opcode, data[pos + 9:end])
        except Exception:  # noqa: BLE001 - damaged record: skip to the next good chunk
            pos = skip(pos)
            continue
        for rec in records:
            kind = type(rec).__name__
            if kind == "Schema":
                schemas[rec.id] = rec
            elif kind == "Channel":
                channels[rec.id] = rec
            elif kind == "Message":
                channel = channels.get(rec.channel_id)
                if channel is None or channel.schema_id not in schemas:
                    pending.append(rec)
                else:
                    yield schemas[channel.schema_id], channel, rec
            elif kind == "Footer":
                finished = True
        if finished:
            break
        pos = end
    if not finished and not data.endswith(MAGIC):
        status["truncated"] = True   # no footer: the writer never finished the file
    for rec in pending:
        channel = channels.get(rec.channel_id)
        if channel is None or channel.schema_id not in schemas:
            status["orphaned"] += 1
        else:
            yield schemas[channel.schema_id], channel, rec


def iter_bag(bag_dir: str | Path, topics: Iterable[str] | None = None,
             status: dict | None = None, native: bool = True) -> Iterator[BagMessage]:
    """Decoded messages in file order (see :func:`iter_raw` for truncated and damaged files:
    ``status`` gets ``truncated``, ``damaged`` and ``orphaned``, plus ``undecodable``, the
    messages whose bytes did not decode). Without ROS (or with ``native=False``), or when the
    installed message definition is not the one the bag was recorded with (type hash), messages
    are decoded by mcap_ros2 from the schemas in the bag itself."""
    from mcap_ros2.decoder import DecoderFactory

    status = status if status is not None else {}
    status.setdefault("undecodable", 0)
    wanted = set(topics) if topics is not None else None
    decoders: dict[tuple, object] = {}
    fallback = DecoderFactory()
    installed = MessageDefinitions()
    for path in mcap_files(bag_dir):
        for schema, channel, message in iter_raw(path, status):
            if wanted is not None and channel.topic not in wanted:
                continue
            key = (str(path), channel.id)
            decode = decoders.get(key)
            if decode is None:
                recorded_hash = (channel.metadata or {}).get("topic_type_hash", "")
                same = not recorded_hash or recorded_hash == installed.type_hash(schema.name)
                decode = (_native_decoder(schema.name) if native and same else None) or \
                    fallback.decoder_for(channel.message_encoding, schema)
                decoders[key] = decode
            try:
                decoded = decode(message.data)
            except Exception:  # noqa: BLE001 - one bad message, the others still count
                status["undecodable"] += 1
                continue
            meta = channel.metadata or {}
            yield BagMessage(channel.topic, schema.name, message.log_time, decoded,
                             meta.get("publisher_node"), meta.get("publisher_gid"))


def read_metadata(bag_dir: str | Path) -> dict:
    """metadata.yaml of a bag as a dict. Without it (e.g. a bag copied without it): the custom
    data the writer also stored in the .mcap (:data:`CUSTOM_DATA_RECORD`) as
    ``rosbag2_bagfile_information.custom_data``, with ``METADATA_MISSING`` set; {} if neither
    is there."""
    import yaml

    path = Path(bag_dir) / "metadata.yaml"
    if path.exists():
        return yaml.safe_load(path.read_text()) or {}
    custom = mcap_custom_data(bag_dir)
    if custom is None:
        return {}
    return {"rosbag2_bagfile_information": {"custom_data": custom}, METADATA_MISSING: True}


def mcap_custom_data(bag_dir: str | Path) -> dict | None:
    """The custom data a :class:`BagWriter` stored at the start of the bag's .mcap file (None
    if there is none, or the file is unreadable before it)."""
    from mcap.records import Chunk, Message, Metadata
    from mcap.stream_reader import StreamReader

    try:
        with open(mcap_files(bag_dir)[0], "rb") as stream:
            for record in StreamReader(stream, skip_magic=False).records:
                if isinstance(record, Metadata) and record.name == CUSTOM_DATA_RECORD:
                    return dict(record.metadata)
                if isinstance(record, (Chunk, Message)):
                    return None      # written before any message: not in this file
    except Exception:  # noqa: BLE001 - a damaged or foreign file: no custom data
        return None
    return None


def read_bag(bag_dir: str | Path, topics: Iterable[str] | None = None) -> Bag:
    bag_dir = Path(bag_dir)
    metadata = read_metadata(bag_dir)
    status: dict = {}
    messages = list(iter_bag(bag_dir, topics, status))
    return Bag(bag_dir, metadata or {}, messages, bool(status.get("truncated")),
               list(status.get("damaged", [])))


# --------------------------------------------------------------------------------------- recovery

def _topics_from_metadata(metadata: Mapping) -> dict[str, _Topic]:
    info = (metadata or {}).get("rosbag2_bagfile_information") or {}
    out = {}
    for t in info.get("topics_with_message_count") or []:
        tm = t.get("topic_metadata") or {}
        if "name" in tm and "type" in tm:
            out[tm["name"]] = _Topic(tm["name"], tm["type"], tm.get("offered_qos_profiles", ""),
                                     tm.get("type_description_hash", ""), -1)
    return out


def recorded_counts(metadata: Mapping) -> dict[str, int]:
    """Messages per topic as metadata.yaml states them."""
    info = (metadata or {}).get("rosbag2_bagfile_information") or {}
    return {t["topic_metadata"]["name"]: int(t.get("message_count", 0))
            for t in info.get("topics_with_message_count") or []}


def recover_bag(bag_dir: str | Path) -> dict:
    """Rebuild a crashed or damaged bag in place, like ``ros2 bag reindex``: every readable
    message (``iter_raw``) goes into a new, finished MCAP file (summary and indexes included),
    and metadata.yaml is rewritten to count what it holds (custom_data kept). The original
    file is kept beside it as ``NAME.mcap.orig``. An intact bag is left alone, and so is a
    bag with no readable message at all (ValueError: nothing is recoverable, and rewriting its
    metadata to 0 messages would erase the evidence of what it held).

    Returns a report: ``intact``, ``messages`` (now in the bag), ``metadata_messages`` (what
    the old metadata.yaml said), ``per_topic``, ``truncated``, ``damaged`` (byte ranges), and
    ``orphaned`` (messages whose channel definition was lost)."""
    from mcap.writer import CompressionType, Writer

    bag_dir = Path(bag_dir)
    files = mcap_files(bag_dir)
    metadata = read_metadata(bag_dir)
    info = metadata.get("rosbag2_bagfile_information") or {}
    status: dict = {}
    tmp_dir = bag_dir / ".recover"
    if tmp_dir.exists():
        for f in tmp_dir.iterdir():
            f.unlink()
    tmp_dir.mkdir(exist_ok=True)
    name = f"{bag_dir.name}_0.mcap"
    topics = _topics_from_metadata(metadata)
    for t in topics.values():
        t.count = 0
    start = end = None
    count = 0
    with open(tmp_dir / name, "wb") as stream:
        writer = Writer(stream, compression=CompressionType.ZSTD)
        writer.start(profile="ros2", library="kac_tools.bags.bag recover")
        schema_ids: dict[tuple, int] = {}
        channel_ids: dict[tuple, int] = {}
        recovered: set[str] = set()       # topics (one per publisher channel or one in all)
        for path in files:
            for schema, channel, message in iter_raw(path, status):
                skey = (str(path), schema.id)
                if skey not in schema_ids:
                    schema_ids[skey] = writer.register_schema(schema.name, schema.encoding,
                                                              schema.data)
                ckey = (str(path), channel.id)
                if ckey not in channel_ids:
                    channel_ids[ckey] = writer.register_channel(
                        channel.topic, channel.message_encoding, schema_ids[skey],
                        dict(channel.metadata or {}))
                    if channel.topic not in recovered:   # a topic's first channel
                        recovered.add(channel.topic)
                        meta = channel.metadata or {}
                        old = topics.get(channel.topic)
                        topics[channel.topic] = _Topic(
                            channel.topic, schema.name,
                            meta.get("offered_qos_profiles", old.qos if old else ""),
                            meta.get("topic_type_hash", old.type_hash if old else ""), 0, 0)
                writer.add_message(channel_ids[ckey], message.log_time, message.data,
                                   message.publish_time, message.sequence)
                topics[channel.topic].count += 1
                count += 1
                start = message.log_time if start is None else min(start, message.log_time)
                end = message.log_time if end is None else max(end, message.log_time)
        writer.finish()
    old_count = int(info.get("message_count", 0) or 0)
    report = {"bag": str(bag_dir), "messages": count, "metadata_messages": old_count,
              "per_topic": {t.name: t.count for t in topics.values()},
              "truncated": bool(status.get("truncated")), "damaged": list(status.get("damaged", [])),
              "orphaned": int(status.get("orphaned", 0))}
    report["intact"] = (not report["truncated"] and not report["damaged"]
                        and not report["orphaned"] and len(files) == 1 and files[0].name == name
                        and old_count == count)
    if report["intact"] or count == 0:
        (tmp_dir / name).unlink()
        tmp_dir.rmdir()
        if count == 0 and not report["intact"]:
            size = sum(f.stat().st_size for f in files)
            raise ValueError(f"nothing recoverable: no readable message in {size} bytes of "
                             f"MCAP (metadata.yaml says {old_count}); the bag and its "
                             "metadata.yaml are left as they were")
        return report
    for f in files:
        os.replace(f, f.with_name(f.name + ".orig"))
    os.replace(tmp_dir / name, bag_dir / name)
    tmp_dir.rmdir()
    custom = dict(info.get("custom_data") or {})
    write_metadata(bag_dir, metadata_yaml(name, list(topics.values()), start, end, count, custom))
    return report


def recover_summary(report: Mapping) -> str:
    """One line for a recover report."""
    if report["intact"]:
        return f"{report['bag']}: intact, {report['messages']} messages; nothing to do"
    what = []
    if report["truncated"]:
        what.append("truncated (writer killed)")
    if report["damaged"]:
        lost = sum(e - s for _, s, e in report["damaged"])
        what.append(f"{len(report['damaged'])} damaged region(s), {lost} bytes skipped")
    if report["orphaned"]:
        what.append(f"{report['orphaned']} messages without a channel definition dropped")
    return (f"{report['bag']}: recovered {report['messages']} messages (metadata said "
            f"{report['metadata_messages']}); {', '.join(what) or 'metadata rebuilt'}; "
            "original kept as *.mcap.orig")


def main(argv=None) -> int:
    import argparse

    parser = argparse.ArgumentParser(prog="ros2 run kac_tools bag",
                                     description="Inspect or recover rosbag2-layout MCAP bags.")
    sub = parser.add_subparsers(dest="command", required=True)
    rec = sub.add_parser("recover", help="rebuild a crashed or damaged bag (like ros2 bag reindex)")
    rec.add_argument("bags", nargs="+", metavar="BAG_DIR")
    info = sub.add_parser("info", help="messages per topic, read from the file, and damage")
    info.add_argument("bags", nargs="+", metavar="BAG_DIR")
    args = parser.parse_args(argv)
    code = 0
    for bag in args.bags:
        try:
            if args.command == "recover":
                print(recover_summary(recover_bag(bag)))
            else:
                status: dict = {}
                counts: dict[str, int] = {}
                for path in mcap_files(bag):
                    for _, channel, _ in iter_raw(path, status):
                        counts[channel.topic] = counts.get(channel.topic, 0) + 1
                said = recorded_counts(read_metadata(bag))
                parts = [f"{t}={n}" + (f" (metadata {said[t]})" if said.get(t, n) != n else "")
                         for t, n in sorted(counts.items())]
                flags = [k for k in ("truncated",) if status.get(k)]
                if status.get("damaged"):
                    flags.append(f"damaged x{len(status['damaged'])}")
                print(f"{bag}: {' '.join(parts) or 'no messages'}"
                      + (f" [{', '.join(flags)}]" if flags else ""))
        except (OSError, ValueError) as exc:
            print(f"{bag}: {exc}", file=sys.stderr)
            code = 1
    return code


if __name__ == "__main__":
    sys.exit(main())
