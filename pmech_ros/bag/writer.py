"""A rosbag2-compatible bag directory: one MCAP file (profile ``ros2``) plus ``metadata.yaml``.

Written the way rosbag2's MCAP storage writes it, delegating the container format to the
``mcap`` library: ``ros2msg`` schemas (the root definition, then each dependency after a line
of 80 '=' and ``MSG: pkg/Type``), ``cdr`` messages exactly as received (never re-serialised),
channel metadata ``offered_qos_profiles`` and ``topic_type_hash``, a ``rosbag2`` metadata
record, and ``metadata.yaml`` version 9. ``flush()`` ends the open chunk: called every 0.1 s,
a SIGKILL loses at most that much.
"""

from __future__ import annotations

import json
import os
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from mcap.writer import CompressionType, Writer

from .. import __version__

BUILTIN = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
           "int32", "uint32", "int64", "uint64", "string", "wstring"}
SEPARATOR = "=" * 80
INFINITE = {"sec": 9223372036, "nsec": 854775807}


class DefinitionNotFound(LookupError):
    pass


def _share_dirs() -> list[Path]:
    dirs = [Path(p) / "share" for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)
            if p]
    return dirs + [Path(sys.prefix) / "share"]


def msg_text(pkg: str, name: str) -> str:
    """The .msg file of pkg/msg/name, from the ament index or this environment's share/."""
    for d in _share_dirs():
        f = d / pkg / "msg" / f"{name}.msg"
        if f.exists():
            return f.read_text()
    raise DefinitionNotFound(f"no message definition for {pkg}/msg/{name}")


def _dependencies(pkg: str, text: str) -> list[tuple[str, str]]:
    """(package, type) of every non-builtin field type of a .msg text."""
    deps = []
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        parts = line.split()
        if len(parts) < 2 or "=" in line:  # blank, comment or constant
            continue
        base = re.sub(r"\[.*\]$", "", parts[0]).split("<=")[0]
        if base in BUILTIN:
            continue
        if base == "Header":
            deps.append(("std_msgs", "Header"))
        elif "/" in base:
            deps.append((base.split("/")[0], base.split("/")[-1]))
        else:
            deps.append((pkg, base))
    return deps


def ros2msg_definition(msgtype: str) -> str:
    """Full ros2msg schema text for ``pkg/msg/Type``, dependencies depth-first, once each."""
    pkg, _, name = msgtype.split("/")
    root = msg_text(pkg, name)
    seen: list[tuple[str, str]] = []

    def visit(p: str, n: str, text: str) -> None:
        for dp, dn in _dependencies(p, text):
            if (dp, dn) not in seen:
                seen.append((dp, dn))
                visit(dp, dn, msg_text(dp, dn))

    visit(pkg, name, root)
    parts = [root.rstrip("\n")]
    for p, n in seen:
        parts.append(f"{SEPARATOR}\nMSG: {p}/{n}\n{msg_text(p, n).rstrip(chr(10))}")
    return "\n".join(parts) + "\n"


def qos_dicts(profiles: list[Any]) -> list[dict[str, Any]]:
    """rclpy QoSProfiles as rosbag2 v9 dictionaries."""
    out = []
    for q in profiles:
        out.append({
            "history": q.history.name.lower(),
            "depth": int(q.depth),
            "reliability": q.reliability.name.lower(),
            "durability": q.durability.name.lower(),
            "deadline": INFINITE, "lifespan": INFINITE,
            "liveliness": q.liveliness.name.lower(),
            "liveliness_lease_duration": INFINITE,
            "avoid_ros_namespace_conventions": False,
        })
    return out


@dataclass
class Topic:
    name: str
    msgtype: str
    qos: list[dict[str, Any]]
    type_hash: str
    channel: int
    count: int = 0


@dataclass
class FilePart:
    """One MCAP file of a (possibly split) bag."""

    path: Path
    start_ns: int | None = None
    end_ns: int = 0
    count: int = 0


@dataclass
class BagWriter:
    """Open a new bag directory for writing; ``close()`` finalises it.

    ``max_bytes`` / ``max_duration_s`` (0: never) split it into ``<name>_0.mcap``,
    ``<name>_1.mcap``, ... as ``ros2 bag record --max-bag-size / --max-bag-duration`` does;
    ``split()`` starts the next file now. Every file is a complete MCAP (its own schemas,
    channels, summary and rosbag2 record); metadata.yaml lists them all."""

    directory: Path
    chunk_size: int = 256 * 1024
    topics: dict[str, Topic] = field(default_factory=dict)
    max_bytes: int = 0
    max_duration_s: float = 0.0

    def __post_init__(self) -> None:
        self.directory = Path(self.directory)
        if self.directory.exists() and any(self.directory.iterdir()):
            raise FileExistsError(f"{self.directory} exists and is not empty")
        self.directory.mkdir(parents=True, exist_ok=True)
        self.parts: list[FilePart] = []
        self.start_ns: int | None = None
        self.end_ns = 0
        self.closed = False
        self._open_part()

    @property
    def file(self) -> Path:
        """The file being written."""
        return self.parts[-1].path

    def _open_part(self) -> None:
        part = FilePart(self.directory / f"{self.directory.name}_{len(self.parts)}.mcap")
        self.parts.append(part)
        self._fh = open(part.path, "wb")
        self._writer = Writer(self._fh, chunk_size=self.chunk_size,
                              compression=CompressionType.ZSTD)
        self._writer.start(profile="ros2", library=f"pmech_ros {__version__}")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}

    def _finish_part(self, custom_data: dict[str, str] | None) -> None:
        part = self.parts[-1]
        meta = metadata_dict([part], list(self.topics.values()), per_part=True)
        if custom_data:
            self._writer.add_metadata("pmech", dict(custom_data))
        # rosbag2 Jazzy's MCAPStorage::read_metadata decodes this string as a BagMetadata with
        # its fields at the top level (only metadata.yaml wraps them in
        # rosbag2_bagfile_information), so a bare .mcap reads with `ros2 bag info`/`reindex`
        self._writer.add_metadata("rosbag2", {
            "serialized_metadata": yaml.safe_dump(meta["rosbag2_bagfile_information"],
                                                  sort_keys=False)})
        self._writer.finish()
        self._fh.close()

    def split(self) -> None:
        """Close the current file and go on in the next one (topics carry over)."""
        self._finish_part(None)
        self._open_part()

    def _channel(self, t: Topic) -> int:
        """The topic's channel in the current file (registered on first use there)."""
        if t.name not in self._channels:
            if t.msgtype not in self._schemas:
                self._schemas[t.msgtype] = self._writer.register_schema(
                    name=t.msgtype, encoding="ros2msg",
                    data=ros2msg_definition(t.msgtype).encode())
            meta = {"offered_qos_profiles": yaml.safe_dump(t.qos, sort_keys=False)
                    if t.qos else "", "topic_type_hash": t.type_hash}
            self._channels[t.name] = self._writer.register_channel(
                topic=t.name, message_encoding="cdr", schema_id=self._schemas[t.msgtype],
                metadata=meta)
        return self._channels[t.name]

    def add_topic(self, name: str, msgtype: str, qos: list[dict[str, Any]] | None = None,
                  type_hash: str = "") -> Topic:
        if name in self.topics:
            return self.topics[name]
        t = Topic(name, msgtype, qos or [], type_hash, 0)
        t.channel = self._channel(t)
        self.topics[name] = t
        return t

    def _due_split(self, log_time_ns: int) -> bool:
        part = self.parts[-1]
        if not part.count:
            return False
        if self.max_bytes and self._fh.tell() >= self.max_bytes:
            return True
        return bool(self.max_duration_s) and part.start_ns is not None and \
            log_time_ns - part.start_ns >= self.max_duration_s * 1e9

    def write(self, topic: str, data: bytes, log_time_ns: int,
              publish_time_ns: int | None = None) -> None:
        if self._due_split(log_time_ns):
            self.split()
        t = self.topics[topic]
        part = self.parts[-1]
        self._writer.add_message(channel_id=self._channel(t), log_time=log_time_ns, data=data,
                                 publish_time=publish_time_ns if publish_time_ns is not None
                                 else log_time_ns, sequence=t.count)
        t.count += 1
        part.count += 1
        part.start_ns = log_time_ns if part.start_ns is None else min(part.start_ns,
                                                                       log_time_ns)
        part.end_ns = max(part.end_ns, log_time_ns)
        self.start_ns = log_time_ns if self.start_ns is None else min(self.start_ns, log_time_ns)
        self.end_ns = max(self.end_ns, log_time_ns)

    def flush(self) -> None:
        """End the open chunk and push it to the file (bounds what a crash can lose)."""
        self._writer.flush()
        self._fh.flush()

    def metadata(self) -> dict[str, Any]:
        return metadata_dict(self.parts, list(self.topics.values()))

    def close(self, custom_data: dict[str, str] | None = None) -> None:
        """Finalise: summary, footer, the rosbag2 metadata record and metadata.yaml.

        ``custom_data`` lands in metadata.yaml (as rosbag2's) and in a ``pmech`` record of
        every file."""
        if self.closed:
            return
        self.closed = True
        self._finish_part(custom_data)
        meta = self.metadata()
        if custom_data:
            meta["rosbag2_bagfile_information"]["custom_data"] = dict(custom_data)
        write_metadata_yaml(self.directory, meta)


def metadata_dict(parts: list[FilePart], topics: list[Any], per_part: bool = False
                  ) -> dict[str, Any]:
    """rosbag2 v9 BagMetadata of the files ``parts`` (``per_part``: of the last file alone,
    for its own record; topic counts are then the whole bag's so far)."""
    if per_part:
        parts = parts[-1:]
    starts = [p.start_ns for p in parts if p.start_ns is not None]
    start = min(starts) if starts else 0
    end = max((p.end_ns for p in parts), default=0)
    total = sum(p.count for p in parts)
    return {"rosbag2_bagfile_information": {
        "version": 9,
        "storage_identifier": "mcap",
        "relative_file_paths": [p.path.name for p in parts],
        "duration": {"nanoseconds": max(0, end - start)},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": total,
        "topics_with_message_count": [
            {"topic_metadata": {"name": t.name, "type": t.msgtype, "serialization_format": "cdr",
                                "offered_qos_profiles": t.qos,
                                "type_description_hash": t.type_hash},
             "message_count": t.count} for t in topics],
        "compression_format": "",
        "compression_mode": "",
        "files": [{"path": p.path.name,
                   "starting_time": {"nanoseconds_since_epoch": p.start_ns or 0},
                   "duration": {"nanoseconds": max(0, p.end_ns - (p.start_ns or p.end_ns))},
                   "message_count": p.count} for p in parts],
        "custom_data": None,
        "ros_distro": "jazzy",
    }}


def write_metadata_yaml(directory: Path, meta: dict[str, Any]) -> None:
    with open(Path(directory) / "metadata.yaml", "w") as f:
        yaml.safe_dump(meta, f, sort_keys=False)


class JointStatesBag:
    """The plant's ``joint_states`` and ``output_point`` of an offline run, as the cell's
    recorder writes them (stamps k / rate, log time = stamp): `pmech identify`, `pmech plot`
    and `ros2 bag` read it like a cell's bag."""

    def __init__(self, directory: Path, params: Any):
        import shutil

        from ..interfaces.contract import FRAME, TOPICS
        if directory.exists():
            shutil.rmtree(directory)  # prepare_out checked --force for the folder
        self.rate = float(params.simulation.rate_hz)
        self.bag = BagWriter(directory)
        for name in ("joint_states", "output_point"):
            self.bag.add_topic(f"/{name}", TOPICS[name].type)
        self.params = params
        self.frame = FRAME

    def sample(self, k: int, js: Any) -> None:
        from ..interfaces import cdr
        from ..interfaces.layouts import JointStates
        from ..interfaces.stamps import ns_of_step
        t = ns_of_step(k, self.rate)
        self.bag.write("/joint_states", JointStates(k, js.q, js.q_dot, js.phi, js.phi_dot,
                                                    js.effort_main, js.effort_aux
                                                    ).encode(self.rate), t)
        self.bag.write("/output_point", cdr.encode_point(t, self.frame, float(js.x[0]),
                                                         float(js.x[1])), t)

    def close(self) -> None:
        self.bag.close({"pmech_params": json.dumps(self.params.flat())})
