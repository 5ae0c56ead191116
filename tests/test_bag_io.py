"""bag_io without a graph: the project's bags read back with both the rosbags reader and the
mcap library (type names pkg/msg/Type, counts, decodable schemas, recorded QoS); bytes written
come back unchanged; a copy cut short mid-file is read up to its last complete chunk, or
refused with a clear BagError when not even one chunk is complete."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.rosbag2 import Reader as RosbagsReader
from ruamel.yaml import YAML

from pripg_bag.bag_io import BagError, BagReader, BagWriter, qos_dict

DATA = Path(__file__).resolve().parent / "data"
FIXTURES = {
    "rollout_bag": {"/pripg/privileged/state": "pripg_msgs/msg/PrivilegedStateBatch",
                    "/pripg/privileged/arena": "pripg_msgs/msg/ArenaGeometry",
                    "/pripg/observation": "pripg_msgs/msg/ObservationBatch",
                    "/pripg/action": "pripg_msgs/msg/ActionBatch",
                    "/pripg/recorded/plan": "pripg_msgs/srv/Plan_Response"},
    "deploy_bag": {"/vrpn_mocap/go2/pose": "geometry_msgs/msg/PoseStamped",
                   "/api/sport/request": "unitree_api/msg/Request",
                   "/pripg/deploy/trace": "std_msgs/msg/Float64MultiArray"},
}


@pytest.mark.parametrize("name", sorted(FIXTURES))
def test_fixture_bag_reads_back_with_rosbags_and_mcap(name):
    bag = DATA / name
    assert sum(f.stat().st_size for f in bag.iterdir()) < 200_000
    meta = YAML(typ="safe").load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap"
    listed = {t["topic_metadata"]["name"]: (t["topic_metadata"]["type"], t["message_count"],
                                            t["topic_metadata"]["serialization_format"])
              for t in meta["topics_with_message_count"]}
    assert {t: v[0] for t, v in listed.items()} == FIXTURES[name]
    assert all(fmt == "cdr" and count > 0 for _, count, fmt in listed.values())

    with RosbagsReader(bag) as reader:  # rosbags' own reader
        counts: dict[str, int] = {}
        for conn, _, _ in reader.messages():
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
        assert {c.topic: c.msgtype for c in reader.connections} == FIXTURES[name]
    assert counts == {t: v[1] for t, v in listed.items()}

    (mcap_path,) = bag.glob("*.mcap")
    with mcap_path.open("rb") as f:  # the mcap library, decoding every message from the schemas
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        names = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
        assert names == FIXTURES[name]
        decoded: dict[str, int] = {}
        for _, channel, _, msg in reader.iter_decoded_messages():
            decoded[channel.topic] = decoded.get(channel.topic, 0) + 1
            assert msg is not None
    assert decoded == counts

    ours = BagReader(bag)
    assert ours.complete and {t: i.count for t, i in ours.topics.items()} == counts
    for info in ours.topics.values():  # the publishers' offered QoS is in the bag
        assert info.offered_qos_profiles, info.name
    qos = {t: i.offered_qos_profiles[0] for t, i in ours.topics.items()}
    if name == "rollout_bag":
        assert qos["/pripg/privileged/arena"]["durability"] == "transient_local"
        assert qos["/pripg/privileged/state"]["reliability"] == "reliable"
    else:
        assert qos["/vrpn_mocap/go2/pose"]["reliability"] == "best_effort"


def _write_chunked(path: Path, n: int = 300, chunk_bytes: int = 4096) -> list:
    from geometry_msgs.msg import PoseStamped

    from pripg_msgs.msg import ActionBatch

    written = []
    with BagWriter(path, chunk_bytes=chunk_bytes, custom_data={"note": "test"}) as writer:
        writer.add_topic("/pose", "geometry_msgs/msg/PoseStamped", [qos_dict("best_effort")])
        writer.add_topic("/pripg/action", "pripg_msgs/msg/ActionBatch", [qos_dict()])
        for i in range(n):
            pose = PoseStamped()
            pose.pose.position.x = float(i)
            action = ActionBatch(step=i, num_envs=1, action_dim=2, action=[0.1 * i, -0.1])
            for topic, msg, t in (("/pose", pose, 2 * i), ("/pripg/action", action, 2 * i + 1)):
                data = serialize_message(msg)
                writer.write(topic, 1_000_000 * t, data)
                written.append((topic, 1_000_000 * t, data))
    return written


def test_written_bytes_come_back_unchanged_in_order(tmp_path):
    from pripg_msgs.msg import ActionBatch

    written = _write_chunked(tmp_path / "bag", n=50)
    reader = BagReader(tmp_path / "bag")
    got = [(m.topic, m.timestamp, m.data) for m in reader.messages()]
    assert got == written
    assert reader.custom_data == {"note": "test"}
    assert reader.topics["/pripg/action"].msgtype == "pripg_msgs/msg/ActionBatch"
    last = deserialize_message(got[-1][2], ActionBatch)
    assert last.step == 49
    assert [m.topic for m in reader.messages(["/pose"])] == ["/pose"] * 50
    with pytest.raises(BagError, match="not in the bag"):
        list(reader.messages(["/nope"]))


@pytest.mark.parametrize("fraction", [0.3, 0.6, 0.999])
def test_truncated_copy_reads_up_to_its_last_complete_chunk(tmp_path, fraction):
    written = _write_chunked(tmp_path / "bag")
    copy = tmp_path / "cut"
    shutil.copytree(tmp_path / "bag", copy)
    (mcap,) = copy.glob("*.mcap")
    data = mcap.read_bytes()
    mcap.write_bytes(data[: int(len(data) * fraction)])
    reader = BagReader(copy)  # metadata.yaml is still there, but the file is cut short
    assert not reader.complete
    got = [(m.topic, m.timestamp, m.data) for m in reader.messages()]
    assert 0 < len(got) <= len(written)
    assert got == written[: len(got)]  # a prefix: whole chunks, nothing invented
    if fraction < 0.9:
        assert len(got) < len(written)
    else:  # only the summary and footer are lost: every message is still there
        assert len(got) == len(written)
    assert reader.message_count == len(got)
    # chunks are ~4 KB: at most one chunk (plus its index) is lost
    per_msg = len(data) / len(written)
    assert len(got) >= fraction * len(written) - 2 * 4096 / per_msg

    (copy / "metadata.yaml").unlink()  # as a killed recorder leaves it
    assert [(m.topic, m.timestamp, m.data) for m in BagReader(copy).messages()] == got


def test_truncated_fixture_bag_reads_a_prefix(tmp_path):
    copy = tmp_path / "deploy"
    shutil.copytree(DATA / "deploy_bag", copy)
    full = [tuple(m) for m in BagReader(DATA / "deploy_bag").messages()]
    (mcap,) = copy.glob("*.mcap")
    data = mcap.read_bytes()
    mcap.write_bytes(data[: len(data) // 2])
    reader = BagReader(copy)  # the recorder flushed a chunk every second: several chunks
    got = [tuple(m) for m in reader.messages()]
    assert not reader.complete
    assert 0 < len(got) < len(full) and got == full[: len(got)]


def test_bags_that_cannot_be_read_raise_a_clear_bag_error(tmp_path):
    _write_chunked(tmp_path / "bag", n=100, chunk_bytes=1 << 20)  # one chunk
    (mcap,) = (tmp_path / "bag").glob("*.mcap")
    mcap.write_bytes(mcap.read_bytes()[:200])
    with pytest.raises(BagError, match="before its first complete chunk"):
        BagReader(tmp_path / "bag")
    mcap.write_bytes(b"not an mcap file at all" * 4)
    with pytest.raises(BagError, match="not an MCAP file"):
        BagReader(tmp_path / "bag")
    with pytest.raises(BagError, match="no bag at"):
        BagReader(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(BagError, match="no .mcap file"):
        BagReader(tmp_path / "empty")
    with pytest.raises(BagError, match="exists already|cannot write"):
        BagWriter(tmp_path / "bag")
    with BagWriter(tmp_path / "w") as writer:
        with pytest.raises(BagError, match="no definition"):
            writer.add_topic("/x", "no_such_pkg/msg/Thing")
        with pytest.raises(BagError, match="was not added"):
            writer.write("/y", 0, b"")
