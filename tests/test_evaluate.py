"""`ros2 run pripg_learner_node evaluate`: the same metrics as the evaluation module, a
trajectory picture with the obstacles where the arena has them, rollout videos whose frames
show the robot moving, one-line errors; and the training run's pictures."""

from __future__ import annotations

import csv
import json
import math
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import torch
from graph_harness import ros2_command
from PIL import Image

from pripg_learner_node import evaluate_node
from pripg_learner_node.evaluation import evaluation, plotting, video
from pripg_learner_node.modules.policy_file import CheckpointError, load_policy
from pripg_sim_node.vector_env import make_vector_env

torch.set_num_threads(1)
FIXTURE = Path(__file__).resolve().parent / "data" / "trained_policy.pt"
# Five spawns of the fixture policy on the kinematic arena: three reach the goal, the spawns
# (1.3, 1.8) and (-1.4, 1.5) end in collisions (crash points).
SPAWNS = [[0.3, -1.2], [-0.9, -1.1], [1.3, 1.8], [0.6, -0.7], [-1.4, 1.5]]
NEAR_GOAL = [[0.0, 2.2]]  # reaches the goal in under a second


def fixture_act():
    actor, _ = load_policy(FIXTURE)

    def act(obs):
        with torch.inference_mode():
            return actor.act_deterministic(torch.as_tensor(obs, dtype=torch.float32)).numpy()
    return act


def read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def same(a, b) -> bool:
    """Equal numbers, NaN equal to NaN (and to JSON's null)."""
    if a is None or b is None or (isinstance(a, float) and math.isnan(a)):
        return (a is None or math.isnan(a)) and (b is None or math.isnan(float(b)))
    return float(a) == pytest.approx(float(b), rel=1e-12, abs=1e-12)


@pytest.fixture(scope="module")
def evaluated(tmp_path_factory):
    """One `ros2 run ... evaluate` of two policy files and REAP on SPAWNS (kinematic)."""
    tmp = tmp_path_factory.mktemp("evaluate")
    spawns = tmp / "spawns.json"
    spawns.write_text(json.dumps(SPAWNS))
    other = tmp / "copy" / "trained_policy.pt"  # a second file of the same name
    other.parent.mkdir()
    shutil.copy(FIXTURE, other)
    out = tmp / "out"
    cmd = [*ros2_command(), "run", "pripg_learner_node", "evaluate", "--policy", str(FIXTURE), str(other),
           "--planner", "--backend", "kinematic", "--spawns", str(spawns), "--num-envs", "2", "--seed", "3",
           "--out", str(out), "--no-progress"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    return out, proc


def test_evaluate_gives_the_metrics_of_the_evaluation_module(evaluated):
    out, proc = evaluated
    direct = evaluation.evaluate(fixture_act(), make_vector_env("kinematic", 2, seed=0), len(SPAWNS),
                                 seed=3, spawns=SPAWNS)
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["spawns"] == SPAWNS and doc["backend"] == "kinematic"
    labels = [m["label"] for m in doc["methods"]]
    assert labels[2] == "REAP" and len(set(labels)) == 3
    first = doc["methods"][0]
    for key, value in direct.summary().items():
        assert same(first["summary"][key], value), key
    assert first["summary"]["crash_rate"] == 40.0  # the two collision spawns
    for row, ref in zip(first["episodes"], direct.episode_rows()):
        for key in ref:
            assert row[key] == ref[key] if isinstance(ref[key], str) else same(row[key], ref[key]), key
    # the second file is the same policy on the same spawns: the same numbers
    assert doc["methods"][1]["summary"] == first["summary"]
    summary = read_csv(out / "summary.csv")
    assert [r["method"] for r in summary] == labels
    assert same(float(summary[0]["path_optimality"]), direct.path_optimality)
    episodes = read_csv(out / "episodes.csv")
    assert len(episodes) == 3 * len(SPAWNS)
    crashes = [r for r in episodes[:len(SPAWNS)] if r["outcome_name"] == "collision"]
    assert [(float(r["spawn_x"]), float(r["spawn_y"])) for r in crashes] == [(1.3, 1.8), (-1.4, 1.5)]
    assert all(math.isfinite(float(r["crash_x"])) for r in crashes)
    assert [[float(r["x"]), float(r["y"])] for r in read_csv(out / "spawns.csv")] == SPAWNS
    assert f"{labels[0]}: success % 60.0, crash % 40.0" in proc.stdout


def test_trajectories_png_shows_the_obstacles_where_the_arena_has_them(evaluated):
    out, _ = evaluated
    env = make_vector_env("kinematic", 2, seed=0)
    arena = env.arena
    direct = evaluation.evaluate(fixture_act(), env, len(SPAWNS), seed=3, spawns=SPAWNS, trajectories=True)
    paths = np.vstack([e.trajectory for e in direct.episode_records])
    png = np.asarray(Image.open(out / "trajectories.png").convert("RGB")).astype(int)
    inflation, wall_margin = evaluate_node.planner_margins(arena)
    # free space: inside the tightened set, off the goal, the spawn line and the policy's paths
    grid = np.array([(x, y) for x in np.linspace(arena.x_min, arena.x_max, 30)
                     for y in np.linspace(arena.y_min, arena.y_max, 40)])
    free = (np.linalg.norm(grid[:, None] - arena.obstacle_centers(), axis=-1) > inflation + 0.1).all(1)
    free &= (arena.wall_distances(grid) > wall_margin + 0.1).all(1)
    free &= np.linalg.norm(grid - arena.goal_array(), axis=1) > arena.goal_radius + 0.15
    free &= np.abs(grid[:, 1] - arena.spawn_y_max) > 0.1
    free &= np.linalg.norm(grid[:, None] - paths, axis=-1).min(1) > 0.15
    free &= np.linalg.norm(grid[:, None] - np.array(SPAWNS), axis=-1).min(1) > 0.15
    assert free.sum() > 20
    obstacle = np.array([round(0.35 * 255)] * 3)
    for panel in range(3):  # the policy files and REAP side by side, same arena
        centers = plotting.figure_pixels(arena, 3, panel, arena.obstacle_centers())
        for col, row in np.round(centers).astype(int):
            assert np.abs(png[row, col] - obstacle).max() <= 3, (panel, col, row, png[row, col])
        if panel == 2:
            continue  # REAP's paths are not in `paths`
        for col, row in np.round(plotting.figure_pixels(arena, 3, panel, grid[free])).astype(int):
            assert png[row, col].min() >= 250, (panel, col, row, png[row, col])


def test_evaluation_records_trajectories_spawns_and_crash_points():
    env = make_vector_env("kinematic", 2, seed=0)
    result = evaluation.evaluate(fixture_act(), env, len(SPAWNS), seed=3, spawns=SPAWNS, trajectories=True)
    for k, ep in enumerate(result.episode_records):
        assert ep.index == k
        np.testing.assert_allclose(ep.spawn, SPAWNS[k])
        np.testing.assert_allclose(ep.trajectory[0], SPAWNS[k], atol=1e-6)
        assert len(ep.trajectory) == ep.steps + 1
        steps = np.linalg.norm(np.diff(ep.trajectory, axis=0), axis=1).sum()
        assert steps == pytest.approx(ep.path_length, rel=1e-5)  # the env's own path length
        np.testing.assert_allclose(ep.trajectory[-1], ep.final_position)
        if ep.crashed:
            assert env.arena.in_collision(ep.crash_point)
        else:
            assert ep.crash_point is None and ep.outcome == evaluation.SUCCESS
    # recording the paths changes no number; without spawns the drawn-spawn evaluation still works
    plain = evaluation.evaluate(fixture_act(), env, len(SPAWNS), seed=3, spawns=SPAWNS)
    assert plain.summary() == result.summary()
    drawn = evaluation.evaluate(fixture_act(), env, 3, seed=1, trajectories=True)
    assert [e.index for e in drawn.episode_records] == [0, 1, 2]
    assert all(len(e.trajectory) == e.steps + 1 for e in drawn.episode_records)
    with pytest.raises(ValueError, match="spawns"):
        evaluation.evaluate(fixture_act(), env, 6, spawns=SPAWNS)


def test_bad_policy_file_is_one_line_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a torch file")
    with pytest.raises(CheckpointError) as deploy_error:
        load_policy(bad)  # what the deploy node reports for the same file
    code = evaluate_node.main(["--policy", str(bad), "--backend", "kinematic", "--no-progress",
                               "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and err == [f"evaluate: error: {deploy_error.value}"]
    for argv, text in ((["--policy", str(tmp_path / "missing.pt")], "not found"),
                       ([], "nothing to evaluate"),
                       (["--planner", "--spawns", str(tmp_path / "none.csv")], "no such file"),
                       (["--planner", "--video", "x"], "episode numbers")):
        assert evaluate_node.main([*argv, "--backend", "kinematic", "--no-progress"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("evaluate: error:") and text in err[0], err
    assert not (tmp_path / "out").exists()


def test_spawn_files(tmp_path):
    (tmp_path / "a.csv").write_text("x,y\n0.5,-1.0\n-0.5,-1.2\n")
    (tmp_path / "b.csv").write_text("0.5, -1.0\n-0.5, -1.2\n")
    (tmp_path / "c.json").write_text(json.dumps({"spawns": [{"x": 0.5, "y": -1.0}, {"x": -0.5, "y": -1.2}]}))
    for name in ("a.csv", "b.csv", "c.json"):
        np.testing.assert_allclose(evaluate_node.load_spawns(tmp_path / name), [[0.5, -1.0], [-0.5, -1.2]])
    (tmp_path / "bad.json").write_text('[[0.5, "y"]]')
    with pytest.raises(ValueError, match="bad.json"):
        evaluate_node.load_spawns(tmp_path / "bad.json")
    arena = make_vector_env("kinematic", 1).arena
    with pytest.raises(ValueError, match="spawn 1"):
        evaluate_node.check_spawns(arena, np.array([[0.5, -1.0], [0.0, 0.3]]))  # on the entry cylinder
    assert evaluate_node.method_labels(["r/a/p.pt", "r/b/p.pt", "q.pt"]) == ["a/p", "b/p", "q"]


def _robot_center(frame: np.ndarray) -> np.ndarray:
    """Centroid (column, row) of the top-down robot disc's colour."""
    rgb = np.array(Image.new("RGB", (1, 1), video.ROBOT_COLOR).getpixel((0, 0)))
    rows, cols = np.nonzero(np.abs(frame.astype(int) - rgb).max(-1) <= 12)
    assert len(rows) > 50
    return np.array([cols.mean(), rows.mean()])


@pytest.mark.parametrize("fmt", ["gif", "mp4"])
def test_topdown_video_frames_follow_the_robot(tmp_path, fmt):
    if fmt == "mp4" and not video.mp4_available():
        pytest.skip("imageio-ffmpeg is not installed")
    spawns = tmp_path / "spawns.json"
    spawns.write_text(json.dumps(NEAR_GOAL))
    out = tmp_path / "out"
    code = evaluate_node.main(["--policy", str(FIXTURE), "--backend", "kinematic", "--spawns", str(spawns),
                               "--video", "0", "--video-format", fmt, "--video-fps", "10", "--video-width", "320",
                               "--out", str(out), "--no-progress"])
    assert code == 0
    steps = int(read_csv(out / "episodes.csv")[0]["steps"])
    stride = video.frame_stride(0.02, 10)
    frames = video.read_video(out / "videos" / f"trained_policy_ep0.{fmt}")
    # one frame every `stride` steps from the spawn, and the final position
    assert len(frames) == len(range(0, steps + 1, stride)) + (steps % stride != 0)
    arena = make_vector_env("kinematic", 1).arena
    dpi = 320 / plotting.figure_size(arena, 1)[0]
    fig, _ = plotting.trajectory_figure(arena, 1, dpi)
    width, height = fig.canvas.get_width_height()
    plotting._pyplot().close(fig)
    pad = (lambda n: n + (-n % 16)) if fmt == "mp4" else (lambda n: n)
    assert frames.shape[1:] == (pad(height), pad(width), 3)
    # the robot disc sits where the episode's path has the robot at each frame's step
    episode = evaluation.evaluate(fixture_act(), make_vector_env("kinematic", 1), 1, seed=0, spawns=NEAR_GOAL,
                                  trajectories=True).episode_records[0]
    assert episode.steps == steps and episode.outcome == evaluation.SUCCESS
    shown = episode.trajectory[[*range(0, steps + 1, stride)] + ([steps] if steps % stride else [])]
    expected = plotting.figure_pixels(arena, 1, 0, shown, dpi)
    centers = np.array([_robot_center(f) for f in frames])
    np.testing.assert_allclose(centers, expected, atol=1.5)
    assert centers[0, 1] - centers[-1, 1] > 10  # pixels: it drove up to the goal
    rendered = [np.abs(frames[k].astype(int) - frames[k - 1]).mean() for k in range(1, len(frames))]
    assert min(rendered) > 0  # every frame differs from the one before


def test_mujoco_video_frames(tmp_path):
    """The MuJoCo renderer path, where an OpenGL backend exists (MUJOCO_GL=egl by default)."""
    spawns = tmp_path / "spawns.json"
    spawns.write_text(json.dumps(NEAR_GOAL))
    out = tmp_path / "out"
    fmt = "mp4" if video.mp4_available() else "gif"
    cmd = [*ros2_command(), "run", "pripg_learner_node", "evaluate", "--policy", str(FIXTURE), "--backend",
           "mujoco", "--spawns", str(spawns), "--t-max", "150", "--video", "0", "--video-renderer", "mujoco",
           "--video-format", fmt, "--video-fps", "25", "--video-width", "160", "--out", str(out), "--no-progress"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    if proc.returncode == 2 and "rendering unavailable" in proc.stderr:
        pytest.skip(proc.stderr.strip())
    assert proc.returncode == 0, proc.stderr
    steps = int(read_csv(out / "episodes.csv")[0]["steps"])
    frames = video.read_video(out / "videos" / f"trained_policy_ep0.{fmt}")
    stride = video.frame_stride(0.02, 25)
    assert len(frames) == -(-steps // stride)  # the state before every stride-th step
    assert frames.shape[1:] == ((128, 160, 3) if fmt == "mp4" else (120, 160, 3))
    moved = np.abs(frames[-1].astype(int) - frames[0]).max(-1) > 40
    assert 10 < moved.sum() < 0.2 * moved.size  # the robot moved; the arena stayed
    assert frames[:, :120].mean() > 10  # a lit scene, not a black frame


def test_training_draws_trajectories_per_evaluation_and_curves(tmp_path):
    out = tmp_path / "run"
    cmd = [*ros2_command(), "run", "pripg_learner_node", "train", "--in-process", "--backend", "kinematic",
           "--steps", "400", "--eval-every", "200", "--eval-episodes", "2", "--num-envs", "2", "--no-progress",
           "--out", str(out)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    for name in ("trajectories_200.png", "trajectories_400.png", "training_curves.png"):
        with Image.open(out / name) as im:
            assert im.size[0] > 300 and im.size[1] > 300, name
