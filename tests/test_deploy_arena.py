"""The policy file records its arena; go2 takes goal, geofence and markers from it, and a
disagreeing --arena/--goal/--geofence is a warning (an error with --strict-arena); mocap4r2
RigidBodies give the named body's pose."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import pytest

from pripg_core.arena import Arena, load_arena
from pripg_deploy_node import deploy_arena, pose_sources
from pripg_deploy_node.demo_policy import goal_seeking_actor, write_demo_policy
from pripg_learner_node.modules.policy_file import load_policy, policy_arena, save_policy

REPO = Path(__file__).resolve().parents[1]
ROOM_FILE = REPO / "tests" / "data" / "arena_small_room.yaml"
OLD_POLICY = REPO / "tests" / "data" / "trained_policy.pt"


def test_a_policy_file_records_its_arena_and_goal(tmp_path):
    room = load_arena(ROOM_FILE)
    save_policy(tmp_path / "p.pt", goal_seeking_actor(), {"algo": "sac", "env_steps": 1, "config": {},
                                                          "arena": room})
    _, meta = load_policy(tmp_path / "p.pt")
    assert policy_arena(meta) == room and meta["goal"] == [1.0, 1.9] and meta["arena_recorded"]


def test_an_older_policy_file_is_the_papers_arena():
    _, meta = load_policy(OLD_POLICY)
    assert not meta["arena_recorded"] and policy_arena(meta) == Arena() and meta["goal"] == [0.0, 2.8]


def test_go2_defaults_to_the_policys_arena(tmp_path):
    write_demo_policy(tmp_path / "p.pt", arena=load_arena(ROOM_FILE))
    _, meta = load_policy(tmp_path / "p.pt")
    room = deploy_arena.resolve(meta)
    assert room.goal == (1.0, 1.9) and room.geofence == (-1.0, 3.0, -1.5, 2.5) and room.goal_radius == 0.3
    assert room.source == "policy" and not room.warnings and len(room.arena.obstacles) == 4
    same = deploy_arena.resolve(meta, str(ROOM_FILE), goal=(1.0, 1.9))
    assert not same.warnings


def test_a_goal_geofence_or_arena_not_the_policys_is_a_warning_or_with_strict_an_error(tmp_path):
    write_demo_policy(tmp_path / "p.pt", arena=load_arena(ROOM_FILE))
    _, meta = load_policy(tmp_path / "p.pt")
    paper = str(REPO / "config" / "arena_paper.yaml")
    room = deploy_arena.resolve(meta, paper)
    assert room.goal == (0.0, 2.8) and len(room.warnings) == 1 and "not the arena the policy was trained in" \
        in room.warnings[0]
    assert "--goal (0.0, 2.0)" in deploy_arena.resolve(meta, goal=(0.0, 2.0)).warnings[0]
    assert "--geofence" in deploy_arena.resolve(meta, geofence=(-1, 1, -1, 1)).warnings[0]
    with pytest.raises(deploy_arena.ArenaMismatch, match=r"--strict-arena\)$"):
        deploy_arena.resolve(meta, goal=(0.0, 2.0), strict=True)


def _bodies(*names):
    pose = SimpleNamespace(position=SimpleNamespace(x=1.0, y=2.0, z=0.3),
                           orientation=SimpleNamespace(x=0.0, y=0.0, z=0.0, w=1.0))
    header = SimpleNamespace(stamp=SimpleNamespace(sec=3, nanosec=5), frame_id="map")
    return SimpleNamespace(header=header, rigidbodies=[SimpleNamespace(rigid_body_name=n, pose=pose) for n in names])


def test_mocap4r2_gives_the_named_bodys_pose_or_none():
    read = pose_sources.reader("mocap4r2", "7")
    got = read(_bodies("3", "7"))
    assert got.position == (1.0, 2.0, 0.3) and got.stamp == (3, 5) and got.frame_id == "map"
    assert read(_bodies("3")) is None
    with pytest.raises(ValueError, match="needs --rigid-body"):
        pose_sources.reader("mocap4r2", "")


def test_the_mocap4r2_message_definitions_are_the_drivers():
    from mocap4r2_msgs.msg import Marker, RigidBodies, RigidBody

    assert RigidBodies.get_fields_and_field_types() == {
        "header": "std_msgs/Header", "frame_number": "uint32", "rigidbodies": "sequence<mocap4r2_msgs/RigidBody>"}
    assert RigidBody.get_fields_and_field_types() == {
        "rigid_body_name": "string", "markers": "sequence<mocap4r2_msgs/Marker>", "pose": "geometry_msgs/Pose"}
    assert Marker.get_fields_and_field_types() == {
        "id_type": "int8", "marker_index": "int32", "marker_name": "string", "translation": "geometry_msgs/Point"}


def test_an_onnx_export_carries_the_arena_to_go2(tmp_path):
    pytest.importorskip("onnxruntime")
    from pripg_deploy_node.policy import load_deploy_policy
    from pripg_learner_node.modules.onnx_export import export_onnx

    write_demo_policy(tmp_path / "p.pt", arena=load_arena(ROOM_FILE))
    actor, meta = load_policy(tmp_path / "p.pt")
    export_onnx(actor, meta, tmp_path / "p.onnx")
    room = deploy_arena.resolve(load_deploy_policy(tmp_path / "p.onnx").meta)
    assert room.goal == (1.0, 1.9) and room.arena == load_arena(ROOM_FILE) and not room.warnings
