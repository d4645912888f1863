"""MCAP bags in the rosbag2 layout, written and read without rosbag2 (which is not on PyPI).

A bag is a directory ``NAME/`` holding ``NAME_0.mcap`` and ``metadata.yaml``
(``rosbag2_bagfile_information`` version 9), so ``ros2 bag info/play``, Foxglove, PlotJuggler and
``mcap_ros2.reader`` open it. Layout facts (../shared/notes/ros2_on_pypi.md):

- MCAP profile ``ros2``; schema name ``pkg/msg/Type``; schema encoding ``ros2msg`` with the
  type's .msg text followed, for each dependency (depth first, each once), by
  ``"\\n" + "=" * 80 + "\\nMSG: pkg/Type\\n"`` and its text; message encoding ``cdr``;
  channel metadata ``offered_qos_profiles`` (YAML) and ``topic_type_hash`` (RIHS01).
- Messages are stored as the serialized CDR bytes received from DDS, never re-encoded.

Crash safety: chunks are written (and flushed) as they fill, and ``metadata.yaml`` is written at
open and again at close, so a bag whose writer was killed stays readable up to its last complete
chunk; ``read_bag`` reads such a file with a streaming reader and reports ``truncated``.

Message definitions come from the ament index share directories (``AMENT_PREFIX_PATH``), or
from a dict given by the caller (tests, foreign types); no rclpy import in this module.
"""
from __future__ import annotations

import json
import os
import re
import struct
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


def qos_yaml(reliable: bool = True, transient_local: bool = False, depth: int = 10) -> str:
    """The ``offered_qos_profiles`` string rosbag2 stores for a publisher (enum values as ints)."""
    return ("- history: 1\n"
            f"  depth: {depth}\n"
            f"  reliability: {1 if reliable else 2}\n"
            f"  durability: {1 if transient_local else 2}\n"
            f"  deadline:\n{_INF}  lifespan:\n{_INF}"
            "  liveliness: 1\n"
            f"  liveliness_lease_duration:\n{_INF}"
            "  avoid_ros_namespace_conventions: false\n")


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
        self._writer.start(profile="ros2", library="kac_tools.bag")
        self._schemas: dict[str, int] = {}
        self._topics: dict[str, _Topic] = {}
        self._start: int | None = None
        self._end: int | None = None
        self._count = 0
        self._custom = dict(custom_data or {})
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

    def write(self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int | None = None) -> None:
        entry = self._topics[topic]
        entry.count += 1
        self._writer.add_message(channel_id=entry.channel_id, log_time=log_time_ns, data=bytes(data),
                                 publish_time=log_time_ns if publish_time_ns is None else publish_time_ns,
                                 sequence=entry.count)
        self._count += 1
        self._start = log_time_ns if self._start is None else min(self._start, log_time_ns)
        self._end = log_time_ns if self._end is None else max(self._end, log_time_ns)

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

    def _write_metadata(self) -> None:
        (self.bag_dir / "metadata.yaml").write_text(
            metadata_yaml(self.file_name, list(self._topics.values()), self._start, self._end,
                          self._count, self._custom))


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


@dataclass
class Bag:
    path: Path
    metadata: dict
    messages: list[BagMessage] = field(default_factory=list)
    truncated: bool = False  # the file ended early (writer killed); messages hold what was readable

    def topic(self, name: str) -> list[BagMessage]:
        return [m for m in self.messages if m.topic == name]

    @property
    def custom_data(self) -> dict:
        return (self.metadata.get("rosbag2_bagfile_information", {}) or {}).get("custom_data") or {}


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


def iter_bag(bag_dir: str | Path, topics: Iterable[str] | None = None,
             status: dict | None = None, native: bool = True) -> Iterator[BagMessage]:
    """Decoded messages in file order. A truncated file (killed writer) yields everything up to
    its last complete chunk and sets ``status['truncated'] = True``. Without ROS (or with
    ``native=False``) messages are decoded by mcap_ros2 from the schemas in the bag itself."""
    from mcap.reader import NonSeekingReader
    from mcap_ros2.decoder import DecoderFactory

    wanted = set(topics) if topics is not None else None
    decoders: dict[int, object] = {}
    fallback = DecoderFactory()
    for path in mcap_files(bag_dir):
        with open(path, "rb") as stream:
            reader = NonSeekingReader(stream)
            # decode only the wanted topics (decoding is the slow part of reading a bag)
            it = reader.iter_messages(topics=list(wanted) if wanted is not None else None,
                                      log_time_order=False)
            while True:
                try:
                    schema, channel, message = next(it)
                    decode = decoders.get(channel.id)
                    if decode is None:
                        decode = (_native_decoder(schema.name) if native else None) or \
                            fallback.decoder_for(channel.message_encoding, schema)
                        decoders[channel.id] = decode
                    decoded = decode(message.data)
                except StopIteration:
                    break
                except Exception:  # noqa: BLE001 - any decode/EOF error past the last good chunk
                    if status is not None:
                        status["truncated"] = True
                    break
                yield BagMessage(channel.topic, schema.name, message.log_time, decoded)


def read_metadata(bag_dir: str | Path) -> dict:
    """metadata.yaml of a bag as a dict ({} if missing: e.g. a bag copied without it)."""
    import yaml

    path = Path(bag_dir) / "metadata.yaml"
    return (yaml.safe_load(path.read_text()) or {}) if path.exists() else {}


def read_bag(bag_dir: str | Path, topics: Iterable[str] | None = None) -> Bag:
    bag_dir = Path(bag_dir)
    metadata = read_metadata(bag_dir)
    status: dict = {}
    messages = list(iter_bag(bag_dir, topics, status))
    return Bag(bag_dir, metadata or {}, messages, bool(status.get("truncated")))
