"""pripg_core.atomic_file: a file is replaced whole or not at all, also when the write is
interrupted (a Ctrl-C in the middle of a run's config.json once left half of one, and the run
exited 0 with it), and the checkpoint writer goes through it."""

from __future__ import annotations

import csv
import os
import stat

import pytest
import torch

from pripg_core.atomic_file import replace_atomically, write_text_atomically
from pripg_learner_node.modules.policy_file import atomic_torch_save, safe_torch_load
from pripg_learner_node.runners.metrics import MetricsWriter


def _interrupted(f) -> None:
    f.write('{"half": ')
    f.flush()
    raise KeyboardInterrupt


def test_an_interrupted_write_leaves_the_old_file_and_no_temporary(tmp_path):
    path = tmp_path / "config.json"
    write_text_atomically(path, '{"old": 1}')
    with pytest.raises(KeyboardInterrupt):
        replace_atomically(path, _interrupted)
    assert path.read_text() == '{"old": 1}'
    assert sorted(p.name for p in tmp_path.iterdir()) == ["config.json"]


def test_a_first_write_interrupted_leaves_no_file(tmp_path):
    path = tmp_path / "run" / "config.json"  # the folder is made
    with pytest.raises(KeyboardInterrupt):
        replace_atomically(path, _interrupted)
    assert list(path.parent.iterdir()) == []


def test_the_new_file_has_the_permissions_open_gives(tmp_path):
    write_text_atomically(tmp_path / "a.json", "{}")
    (tmp_path / "b.json").write_text("{}")
    mode = lambda name: stat.S_IMODE(os.stat(tmp_path / name).st_mode)  # noqa: E731
    assert mode("a.json") == mode("b.json")  # not mkstemp's 0600


def test_a_checkpoint_save_that_fails_keeps_the_last_checkpoint(tmp_path):
    path = tmp_path / "last.pt"
    atomic_torch_save({"w": torch.ones(3)}, path)

    class Unpicklable:
        def __reduce__(self):
            raise KeyboardInterrupt  # as a Ctrl-C in the middle of torch.save

    with pytest.raises(KeyboardInterrupt):
        atomic_torch_save({"w": torch.zeros(3), "x": Unpicklable()}, path)
    assert torch.equal(safe_torch_load(path)["w"], torch.ones(3))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["last.pt"]


def test_a_resume_trims_the_csv_rows_after_the_checkpoint(tmp_path):
    with open(tmp_path / "train.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["env_steps", "loss"])
        w.writerows([[1000, 0.5], [2000, 0.4], [3000, 0.3]])
    assert MetricsWriter(tmp_path, tensorboard=False).truncate_after(2000) == 1
    with open(tmp_path / "train.csv", newline="") as f:
        assert [r["env_steps"] for r in csv.DictReader(f)] == ["1000", "2000"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["train.csv"]
