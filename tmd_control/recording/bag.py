"""rosbag2-compatible MCAP bags: writing them the way rosbag2 (Jazzy) does, and reading them.

No ROS imports: message definitions come from the .msg files in the ament index
(``share/<pkg>/msg/<Type>.msg`` under each prefix of AMENT_PREFIX_PATH). See
docs/mcap.md for the conventions (schema text, QoS metadata, metadata.yaml v9).

Times are int nanoseconds: ``log_time`` (receive time; sim time in lockstep) and
``publish_time`` (the message's header stamp where it has one).
"""
from __future__ import annotations

import io
import os
import time
from dataclasses import dataclass, field
import yaml

PRIMITIVES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32",
              "uint32", "int64", "uint64", "string", "wstring"}


class BagError(RuntimeError):
    """A bag that cannot be written or read; the message says which file and why."""


def _msg_path(pkg: str, name: str) -> str:
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    for prefix in prefixes:
        path = os.path.join(prefix, "share", pkg, "msg", f"{name}.msg")
        if os.path.exists(path):
            return path
    raise BagError(f"message definition {pkg}/msg/{name}.msg not found under AMENT_PREFIX_PATH "
                   f"({prefixes or 'unset'}); source scripts/env.sh")


def _dependencies(pkg: str, text: str) -> list[str]:
    """The message types a .msg text uses, as written ('std_msgs/Header'), sorted.

    Constants and defaults are always of primitive types, so only the first token of
    each field line matters: strip array and bound suffixes, skip the primitives.
    """
    deps = set()
    for line in text.splitlines():
        parts = line.split("#", 1)[0].split()
        if len(parts) < 2:
            continue
        typ = parts[0].split("[")[0].split("<=")[0]
        if typ in PRIMITIVES:
            continue
        if "/" not in typ:
            typ = "std_msgs/Header" if typ == "Header" else f"{pkg}/{typ}"
        deps.add(typ)
    return sorted(deps)


def message_definition(type_name: str) -> str:
    """Complete ros2msg definition of 'pkg/msg/Type': its text, then each dependency once.

    Dependencies depth-first in sorted order, each preceded by a line of 80 '=' and
    'MSG: pkg/Type' (rosbag2's LocalMessageDefinitionSource format).
    """
    pkg, _, name = type_name.partition("/msg/")
    if not name:
        raise BagError(f"type {type_name!r}: expected 'pkg/msg/Type'")
    root = open(_msg_path(pkg, name), encoding="utf-8").read()
    out = [root]
    seen = set()

    def visit(p: str, text: str) -> None:
        for dep in _dependencies(p, text):
            if dep in seen:
                continue
            seen.add(dep)
            dpkg, dname = dep.split("/")
            dtext = open(_msg_path(dpkg, dname), encoding="utf-8").read()
            out.append("\n" + "=" * 80 + f"\nMSG: {dep}\n" + dtext)
            visit(dpkg, dtext)
    visit(pkg, root)
    return "".join(out)


def qos_yaml(durability: str = "volatile", depth: int = 100) -> str:
    """offered_qos_profiles metadata as rosbag2 writes it (a YAML sequence of one profile)."""
    return (f"- history: keep_last\n  depth: {depth}\n  reliability: reliable\n  durability: {durability}\n"
            "  deadline:\n    sec: 0\n    nsec: 0\n  lifespan:\n    sec: 0\n    nsec: 0\n"
            "  liveliness: automatic\n  liveliness_lease_duration:\n    sec: 0\n    nsec: 0\n"
            "  avoid_ros_namespace_conventions: false")


@dataclass
class _Topic:
    name: str
    type: str
    channel_id: int
    qos: str
    count: int = 0


class BagWriter:
    """Write ``DIR/NAME_0.mcap`` and ``DIR/metadata.yaml`` (rosbag2 Jazzy, version 9).

    Chunks are finished every ``flush_s`` seconds (or at ``chunk_bytes``) so that a killed
    writer loses at most that much. ``finish()`` is idempotent; also a context manager.
    """

    def __init__(self, directory: str, chunk_bytes: int = 768 * 1024, flush_s: float = 0.25,
                 compression: str = "zstd"):
        from mcap.writer import CompressionType, Writer

        self.directory = directory
        self.name = os.path.basename(os.path.normpath(directory))
        if os.path.exists(os.path.join(directory, "metadata.yaml")):
            raise BagError(f"bag {directory!r} exists already; choose another --out or remove it")
        try:
            os.makedirs(directory, exist_ok=True)
            self.file_name = f"{self.name}_0.mcap"
            self.f = open(os.path.join(directory, self.file_name), "wb")
        except OSError as e:
            raise BagError(f"cannot create bag {directory!r}: {e.strerror}") from None
        comp = {"zstd": CompressionType.ZSTD, "none": CompressionType.NONE}[compression]
        self.w = Writer(self.f, chunk_size=chunk_bytes, compression=comp)
        self.w.start(profile="ros2", library="tmd_control")
        self.schemas: dict[str, int] = {}
        self.topics: dict[str, _Topic] = {}
        self.flush_s = flush_s
        self._last_flush = time.monotonic()
        self.first = None
        self.last = None
        self.finished = False

    def add_topic(self, topic: str, type_name: str, latched: bool = False) -> None:
        if type_name not in self.schemas:
            data = message_definition(type_name).encode("utf-8")
            self.schemas[type_name] = self.w.register_schema(type_name, "ros2msg", data)
        qos = qos_yaml("transient_local" if latched else "volatile", 1 if latched else 100)
        cid = self.w.register_channel(topic, "cdr", self.schemas[type_name],
                                      {"offered_qos_profiles": qos, "topic_type_hash": ""})
        self.topics[topic] = _Topic(topic, type_name, cid, qos)

    def write(self, topic: str, data: bytes, log_time: int, publish_time: int | None = None) -> None:
        """Append one serialized message (raises BagError when the disk refuses it)."""
        t = self.topics[topic]
        try:
            self.w.add_message(t.channel_id, log_time, data, publish_time if publish_time is not None else log_time)
            now = time.monotonic()
            if now - self._last_flush >= self.flush_s:
                self.flush()
                self._last_flush = now
        except OSError as e:
            raise BagError(f"writing bag {self.directory!r} failed: {e.strerror}; the recording stops") from None
        t.count += 1
        self.first = log_time if self.first is None else min(self.first, log_time)
        self.last = log_time if self.last is None else max(self.last, log_time)

    def flush(self) -> None:
        """Finish the open chunk and push it to the disk (what survives a SIGKILL)."""
        fin = getattr(self.w, "_Writer__finalize_chunk", None)  # mcap-python's chunk writer
        if fin is not None:
            fin()
        self.f.flush()
        os.fsync(self.f.fileno())

    def finish(self) -> None:
        if self.finished:
            return
        self.finished = True
        try:
            self.w.finish()
            self.f.close()
            with open(os.path.join(self.directory, "metadata.yaml"), "w", encoding="utf-8") as f:
                yaml.safe_dump(self.metadata(), f, sort_keys=False)
        except OSError as e:
            raise BagError(f"finishing bag {self.directory!r} failed: {e.strerror}") from None

    def metadata(self) -> dict:
        """rosbag2_bagfile_information, version 9, every key present."""
        start = self.first or 0
        duration = (self.last - self.first) if self.first is not None else 0
        count = sum(t.count for t in self.topics.values())
        topics = [{"topic_metadata": {"name": t.name, "type": t.type, "serialization_format": "cdr",
                                      "offered_qos_profiles": t.qos, "type_description_hash": ""},
                   "message_count": t.count} for t in self.topics.values()]
        return {"rosbag2_bagfile_information": {
            "version": 9, "storage_identifier": "mcap",
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": count, "topics_with_message_count": topics,
            "compression_format": "", "compression_mode": "",
            "relative_file_paths": [self.file_name],
            "files": [{"path": self.file_name, "starting_time": {"nanoseconds_since_epoch": start},
                       "duration": {"nanoseconds": duration}, "message_count": count}],
            "custom_data": None, "ros_distro": "jazzy"}}

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.finish()


@dataclass
class BagData:
    """All messages of a bag, by topic: lists of (log_time, publish_time, bytes)."""

    path: str
    types: dict[str, str]
    messages: dict[str, list[tuple[int, int, bytes]]] = field(default_factory=dict)
    complete: bool = True  #: False when the file was cut (a killed writer) and recovered
    note: str = ""


def mcap_file(path: str) -> str:
    """The .mcap of a bag directory (or the file itself)."""
    if os.path.isdir(path):
        files = sorted(f for f in os.listdir(path) if f.endswith(".mcap"))
        if not files:
            raise BagError(f"{path!r} holds no .mcap file")
        return os.path.join(path, files[0])
    if not os.path.exists(path):
        raise BagError(f"bag {path!r} does not exist")
    return path


def read_bag(path: str) -> BagData:
    """Read every message; a file cut short is recovered up to its last complete chunk."""
    from mcap.reader import NonSeekingReader, make_reader

    fpath = mcap_file(path)
    with open(fpath, "rb") as f:
        if f.read(8) != b"\x89MCAP0\r\n":
            raise BagError(f"{fpath!r} is not an MCAP file (no MCAP magic at its start)")
    data = BagData(fpath, {})
    try:
        with open(fpath, "rb") as f:
            reader = make_reader(f)
            for schema, channel, msg in reader.iter_messages(log_time_order=True):
                _add(data, schema, channel, msg)
        return data
    except Exception:  # no footer / summary: a writer that was killed
        data = BagData(fpath, {}, complete=False)
    with open(fpath, "rb") as f:
        raw = f.read()
    try:
        for schema, channel, msg in NonSeekingReader(io.BytesIO(raw)).iter_messages(log_time_order=False):
            _add(data, schema, channel, msg)
        data.note = "file had no valid summary; all chunks read"
    except Exception as e:
        n = sum(len(v) for v in data.messages.values())
        data.note = (f"file cut short ({type(e).__name__}); recovered {n} messages from the complete chunks "
                     f"of {len(raw)} bytes")
    if not data.messages:
        raise BagError(f"{fpath!r} was cut before its first chunk was complete: nothing to recover")
    for msgs in data.messages.values():
        msgs.sort(key=lambda m: m[0])
    return data


def _add(data: BagData, schema, channel, msg) -> None:
    data.types[channel.topic] = schema.name if schema else ""
    data.messages.setdefault(channel.topic, []).append((msg.log_time, msg.publish_time, msg.data))
