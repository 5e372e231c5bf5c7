"""Our bags as rosbag2 Jazzy reads them: metadata.yaml and the MCAP ``rosbag2`` metadata
record decoded by the rules of rosbag2_storage's yaml.hpp / qos.cpp and
rosbag2_storage_mcap's MCAPStorage::read_metadata (jazzy branch), not by our own reader.

- metadata.yaml: ``rosbag2_bagfile_information`` -> BagMetadata (metadata_io.cpp).
- the record ``rosbag2``: key ``serialized_metadata``, a YAML BagMetadata with the fields at
  the top level (MCAPStorage::read_metadata: ``YAML::Load`` then ``convert<BagMetadata>``).
- version >= 9: offered_qos_profiles a list of QoS maps, policies as strings
  (rmw_qos_*_policy_to_str), deadline/lifespan/lease {sec, nsec}; channel metadata
  ``offered_qos_profiles`` the same list as a YAML string.
"""

import random

import pytest
import yaml
from mcap.reader import make_reader

from pmech_ros.bag.writer import BagWriter

HISTORY = {"system_default", "keep_last", "keep_all", "unknown"}
RELIABILITY = {"system_default", "reliable", "best_effort", "unknown", "best_available"}
DURABILITY = {"system_default", "transient_local", "volatile", "unknown", "best_available"}
LIVELINESS = {"system_default", "automatic", "manual_by_topic", "unknown", "best_available"}


def u64(v, what):
    assert isinstance(v, int) and not isinstance(v, bool) and v >= 0, (what, v)


def check_time(node, what):
    assert set(node) >= {"sec", "nsec"}, what
    u64(node["sec"], what)
    u64(node["nsec"], what)


def check_qos(q):
    assert q["history"] in HISTORY and q["reliability"] in RELIABILITY, q
    assert q["durability"] in DURABILITY and q["liveliness"] in LIVELINESS, q
    assert isinstance(q["depth"], int), q
    for key in ("deadline", "lifespan", "liveliness_lease_duration"):
        check_time(q[key], key)
    assert isinstance(q["avoid_ros_namespace_conventions"], bool)


def check_bag_metadata(m):
    """convert<rosbag2_storage::BagMetadata>::decode, field by field."""
    assert isinstance(m["version"], int) and m["version"] == 9
    assert isinstance(m["storage_identifier"], str) and m["storage_identifier"] == "mcap"
    u64(m["duration"]["nanoseconds"], "duration")
    u64(m["starting_time"]["nanoseconds_since_epoch"], "starting_time")
    u64(m["message_count"], "message_count")
    for t in m["topics_with_message_count"]:
        tm = t["topic_metadata"]
        for key in ("name", "type", "serialization_format", "type_description_hash"):
            assert isinstance(tm[key], str), (key, tm)
        assert isinstance(tm["offered_qos_profiles"], list), tm  # v9: a list, not a string
        for q in tm["offered_qos_profiles"]:
            check_qos(q)
        u64(t["message_count"], tm["name"])
    assert all(isinstance(p, str) for p in m["relative_file_paths"])
    assert isinstance(m["compression_format"], str) and isinstance(m["compression_mode"], str)
    for f in m["files"]:
        assert isinstance(f["path"], str)
        u64(f["starting_time"]["nanoseconds_since_epoch"], "file start")
        u64(f["duration"]["nanoseconds"], "file duration")
        u64(f["message_count"], "file count")
    assert m["custom_data"] is None or (isinstance(m["custom_data"], dict) and all(
        isinstance(k, str) and isinstance(v, str) for k, v in m["custom_data"].items()))
    assert isinstance(m["ros_distro"], str)


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    d = tmp_path_factory.mktemp("rules") / "bag"
    w = BagWriter(d)
    qos = [{"history": "keep_last", "depth": 10, "reliability": "reliable",
            "durability": "volatile", "deadline": {"sec": 9223372036, "nsec": 854775807},
            "lifespan": {"sec": 9223372036, "nsec": 854775807}, "liveliness": "automatic",
            "liveliness_lease_duration": {"sec": 9223372036, "nsec": 854775807},
            "avoid_ros_namespace_conventions": False}]
    w.add_topic("/chatter", "std_msgs/msg/String", qos, "RIHS01_abc")
    for i in range(5):
        w.write("/chatter", b"\x00\x01\x00\x00\x03\x00\x00\x00hi\x00\x00", 1_000 + i)
    w.close({"pmech_params": "{}"})
    return d


def check_bag_dir(d):
    """metadata.yaml, each file's record and every channel's QoS of bag directory ``d``."""
    doc = yaml.safe_load((d / "metadata.yaml").read_text())
    info = doc["rosbag2_bagfile_information"]
    check_bag_metadata(info)
    assert [f["path"] for f in info["files"]] == info["relative_file_paths"]
    assert sum(f["message_count"] for f in info["files"]) == info["message_count"]
    for name in info["relative_file_paths"]:
        with open(d / name, "rb") as fh:
            reader = make_reader(fh)
            records = [m for m in reader.iter_metadata() if m.name == "rosbag2"]
            summary = reader.get_summary()
        assert len(records) == 1, name
        record = yaml.safe_load(records[0].metadata["serialized_metadata"])
        assert "rosbag2_bagfile_information" not in record  # the fields at the top level
        check_bag_metadata(record)
        assert record["relative_file_paths"] == [name]
        assert record["message_count"] == sum(summary.statistics.channel_message_counts.values())
        for ch in summary.channels.values():
            for q in yaml.safe_load(ch.metadata["offered_qos_profiles"]) or []:
                check_qos(q)


def test_metadata_yaml_and_record_decode_by_rosbag2_jazzy_rules(written):
    check_bag_dir(written)


def test_a_split_bag_is_several_complete_files_read_in_order(tmp_path):
    from pmech_ros.bag.reader import iter_raw
    d = tmp_path / "split"
    w = BagWriter(d, chunk_size=4096, max_bytes=20_000)
    w.add_topic("/chatter", "std_msgs/msg/String")
    payloads = []
    rng = random.Random(1)
    for i in range(600):
        data = b"\x00\x01\x00\x00" + rng.randbytes(200)  # incompressible: the size grows
        payloads.append(data)
        w.write("/chatter", data, 1_000_000 + i * 1000)
    w.split()  # and on request
    w.write("/chatter", payloads[0], 2_000_000)
    w.close()
    files = sorted(d.glob("*.mcap"))
    assert len(files) >= 4
    check_bag_dir(d)
    got = [bytes(data) for _, _, _, data in iter_raw(d)]
    assert got == payloads + [payloads[0]]
