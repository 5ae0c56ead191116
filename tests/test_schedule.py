"""Three-phase maturity schedule, Definition (Schedule)."""

import pytest

from pripg_learner_node.algorithms.schedule import ANNEALING, MATURITY, PLATEAU, MaturitySchedule
from pripg_learner_node.config import ScheduleConfig


def test_phase_boundaries_with_annealing():
    s = MaturitySchedule(ScheduleConfig(plateau_steps=100, anneal_steps=50, beta_0=10.0,
                                        beta_f=2.0))
    assert (s.phase(0), s.maturity(0), s.beta(0)) == (PLATEAU, 0, 10.0)
    assert (s.phase(100), s.maturity(100), s.beta(100)) == (PLATEAU, 0, 10.0)  # t = T_p
    assert s.phase(101) == ANNEALING and s.maturity(101) == 0
    assert s.beta(101) == pytest.approx(10.0 - 8.0 / 50)
    assert s.beta(125) == pytest.approx(6.0)
    assert (s.phase(150), s.maturity(150)) == (ANNEALING, 0)  # t = T_p + T_d
    assert s.beta(150) == pytest.approx(2.0)
    assert (s.phase(151), s.maturity(151), s.beta(151)) == (MATURITY, 1, 2.0)
    betas = [s.beta(t) for t in range(0, 200)]
    assert all(2.0 <= b <= 10.0 for b in betas)
    assert all(a >= b for a, b in zip(betas, betas[1:]))  # non-increasing


def test_zero_annealing_collapses_to_maturity_after_plateau():
    s = MaturitySchedule(ScheduleConfig(plateau_steps=1000, anneal_steps=0, beta_0=10.0,
                                        beta_f=10.0))
    assert (s.maturity(1000), s.beta(1000)) == (0, 10.0)
    assert (s.maturity(1001), s.beta(1001)) == (1, 10.0)
    assert ANNEALING not in {s.phase(t) for t in range(0, 3000, 7)}


def test_paper_defaults():
    c = ScheduleConfig()
    assert (c.plateau_steps, c.anneal_steps, c.beta_0, c.beta_f) == (100_000, 0, 10.0, 10.0)


def test_advance_and_absorbing_maturity():
    s = MaturitySchedule(ScheduleConfig(plateau_steps=10, anneal_steps=4, beta_0=5.0, beta_f=1.0))
    s.advance(8)
    assert s.maturity() == 0 and s.beta() == 5.0
    s.advance(8)  # t = 16 > 14
    assert s.maturity() == 1 and s.beta() == 1.0
    assert s.maturity(0) == 1  # absorbing: no way back to M = 0
    restored = MaturitySchedule(s.config)
    restored.load_state_dict(s.state_dict())
    assert (restored.t, restored.maturity(0)) == (16, 1)
    with pytest.raises(ValueError):
        s.advance(-1)


def test_bad_config_is_a_value_error():
    with pytest.raises(ValueError):
        MaturitySchedule(ScheduleConfig(plateau_steps=-1))
    with pytest.raises(ValueError):
        MaturitySchedule(ScheduleConfig(beta_0=-1.0))
