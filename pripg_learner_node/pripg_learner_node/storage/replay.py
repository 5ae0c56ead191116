"""Replay buffers: the plain FIFO buffer of SAC and the dual replay buffer of P2P-SAC.

Definition (DualBuffer): D = (D_P, D_O) with a write-once planner buffer D_P of capacity C_P
that freezes the transitions collected while M_t = 0, and a FIFO online buffer D_O of capacity
C - C_P. Each transition is the augmented tuple (s, u, r, s', u_dagger, h) plus the episode-end
flags (terminated: s' is terminal, no bootstrap; truncated: time limit, bootstrap as usual).
eq. (MixedSampling): B = B_P u B_O with B_P = floor(B / 2) uniform from D_P and B_O = B - B_P
uniform from D_O, everything from the non-empty buffer when the other one is empty.

Write-once means D_P never overwrites: once full it rejects further writes. Transitions that
arrive for a full D_P while M_t = 0 go to D_O instead of being dropped (with the paper's
C_P = 1e6 > T_p = 1e5 this never happens; documented choice).

Storage is numpy (lazily allocated by the OS, so a 2e6 buffer costs only what is filled);
every add and sample is vectorized over the batch of environments. All fields are float32
columns of one (capacity, width) array (`data` holds views of it), so a mini-batch is one
fancy-indexed gather of whole rows (sample_rows, one cache line per transition for the
navigation task) that `split` cuts into the fields.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

FIELDS = ("obs", "action", "reward", "next_obs", "terminated", "truncated",
          "planner_action", "planner_valid")


@dataclass
class TransitionBatch:
    """B transitions (one vector step). Arrays are numpy; shapes (B, .) or (B,).

    obs s_t, action u_t (executed), reward r_t, next_obs s_{t+1} (the final observation for
    envs that ended), terminated / truncated flags, planner_action u_dagger_t (action frame,
    zeros where no planner), planner_valid h_t.
    """

    obs: np.ndarray
    action: np.ndarray
    reward: np.ndarray
    next_obs: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    planner_action: np.ndarray
    planner_valid: np.ndarray

    def __post_init__(self) -> None:
        n = np.asarray(self.obs).shape[0]
        for name in FIELDS:
            value = np.asarray(getattr(self, name))
            if value.shape[:1] != (n,):
                raise ValueError(f"TransitionBatch.{name}: leading dimension must be {n}, "
                                 f"got shape {value.shape}")
            if name in ("obs", "action", "reward", "next_obs", "planner_action") and \
                    not np.all(np.isfinite(value)):
                raise ValueError(f"TransitionBatch.{name} contains NaN or inf")
            setattr(self, name, value)

    def __len__(self) -> int:
        return int(self.obs.shape[0])


def field_layout(obs_dim: int, action_dim: int) -> dict[str, tuple[int, int | None]]:
    """Columns of each field in a packed row: name -> (start, stop) for vector fields,
    (column, None) for scalar ones, in FIELDS order."""
    widths = {"obs": obs_dim, "action": action_dim, "next_obs": obs_dim,
              "planner_action": action_dim}
    layout, col = {}, 0
    for name in FIELDS:
        if name in widths:
            layout[name] = (col, col + widths[name])
            col += widths[name]
        else:
            layout[name] = (col, None)
            col += 1
    return layout


def split(rows, layout: dict[str, tuple[int, int | None]]) -> dict:
    """Packed rows (numpy array or tensor, (n, width)) -> {field: view}."""
    return {name: rows[:, start:stop] if stop is not None else rows[:, start]
            for name, (start, stop) in layout.items()}


class ReplayBuffer:
    """Uniform replay buffer of fixed capacity.

    write_once=False: FIFO ring buffer (the oldest transitions are overwritten).
    write_once=True: fills once, then rejects writes (the planner buffer D_P).
    """

    def __init__(self, capacity: int, obs_dim: int, action_dim: int, write_once: bool = False):
        if capacity < 1:
            raise ValueError(f"buffer capacity must be >= 1, got {capacity}")
        self.capacity = int(capacity)
        self.obs_dim, self.action_dim = int(obs_dim), int(action_dim)
        self.write_once = bool(write_once)
        self.size = 0
        self.ptr = 0
        self.layout = field_layout(obs_dim, action_dim)
        width = max(stop if isinstance(stop, int) else col + 1
                    for col, stop in self.layout.values())
        self.storage = np.zeros((capacity, width), np.float32)
        self.data = split(self.storage, self.layout)

    def __len__(self) -> int:
        return self.size

    @property
    def full(self) -> bool:
        return self.size >= self.capacity

    def add(self, batch: TransitionBatch, index: np.ndarray | None = None) -> int:
        """Store batch rows (all, or the given integer/boolean index). Returns how many were
        stored (fewer than given only for a write-once buffer that filled up)."""
        rows = np.arange(len(batch)) if index is None else np.flatnonzero(
            index) if np.asarray(index).dtype == bool else np.asarray(index, dtype=np.int64)
        if self.write_once:
            rows = rows[: max(self.capacity - self.size, 0)]
        elif len(rows) > self.capacity:
            rows = rows[-self.capacity:]
        n = len(rows)
        if n == 0:
            return 0
        slots = (self.ptr + np.arange(n)) % self.capacity
        for name in FIELDS:
            self.data[name][slots] = getattr(batch, name)[rows]
        self.ptr = int((self.ptr + n) % self.capacity)
        self.size = int(min(self.size + n, self.capacity))
        return n

    def sample_indices(self, n: int, rng: np.random.Generator) -> np.ndarray:
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        return rng.integers(0, self.size, size=n)

    def gather(self, idx: np.ndarray) -> dict[str, np.ndarray]:
        return split(self.storage[idx], self.layout)

    def sample_rows(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """n transitions uniformly with replacement, as packed rows (split(rows, layout))."""
        return self.storage[self.sample_indices(n, rng)]

    def sample(self, n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
        """n transitions uniformly with replacement."""
        return split(self.sample_rows(n, rng), self.layout)

    # ------------------------------------------------------------------ checkpointing
    def state_dict(self) -> dict:
        """Plain types and tensors only (torch.load(weights_only=True) safe); only the filled
        part of the storage is saved."""
        return {"capacity": self.capacity, "size": self.size, "ptr": self.ptr,
                "write_once": self.write_once,
                "data": {k: torch.from_numpy(np.ascontiguousarray(v[: self.size]))
                         for k, v in self.data.items()}}

    def load_state_dict(self, state: dict) -> None:
        if int(state["capacity"]) != self.capacity or bool(state["write_once"]) != self.write_once:
            raise ValueError(f"replay buffer mismatch: checkpoint capacity {state['capacity']} "
                             f"write_once {state['write_once']}, buffer {self.capacity} "
                             f"{self.write_once}")
        size = int(state["size"])
        for name in FIELDS:
            value = state["data"][name].numpy()
            if value.shape != (size,) + self.data[name].shape[1:]:
                raise ValueError(f"replay buffer field {name}: bad shape {tuple(value.shape)}")
            self.data[name][:size] = value
        self.size, self.ptr = size, int(state["ptr"])


class DualReplayBuffer:
    """D = (D_P, D_O) of Definition (DualBuffer) with eq. (MixedSampling)."""

    def __init__(self, capacity: int, planner_capacity: int, obs_dim: int, action_dim: int):
        if not 0 < planner_capacity < capacity:
            raise ValueError(f"need 0 < C_P < C, got C_P={planner_capacity}, C={capacity}")
        self.planner_buffer = ReplayBuffer(planner_capacity, obs_dim, action_dim, write_once=True)
        self.online_buffer = ReplayBuffer(capacity - planner_capacity, obs_dim, action_dim)

    def __len__(self) -> int:
        return len(self.planner_buffer) + len(self.online_buffer)

    def add(self, batch: TransitionBatch, mature: bool) -> tuple[int, int]:
        """Route by the maturity indicator M_t: M_t = 0 -> D_P (overflow of a full D_P -> D_O),
        M_t = 1 -> D_O. Returns (stored in D_P, stored in D_O)."""
        if mature:
            return 0, self.online_buffer.add(batch)
        n_p = self.planner_buffer.add(batch)
        n_o = self.online_buffer.add(batch, np.arange(n_p, len(batch))) if n_p < len(batch) else 0
        return n_p, n_o

    def split(self, batch_size: int) -> tuple[int, int]:
        """(B_P, B_O) of eq. (MixedSampling)."""
        n_p, n_o = len(self.planner_buffer), len(self.online_buffer)
        if n_p == 0 and n_o == 0:
            raise ValueError("cannot sample from an empty dual replay buffer")
        if n_o == 0:
            return batch_size, 0
        if n_p == 0:
            return 0, batch_size
        b_p = batch_size // 2
        return b_p, batch_size - b_p

    @property
    def layout(self) -> dict[str, tuple[int, int | None]]:
        return self.online_buffer.layout

    def sample_rows(self, batch_size: int, rng: np.random.Generator) -> np.ndarray:
        """eq. (MixedSampling) as packed rows: B_P from D_P first, then B_O from D_O."""
        b_p, b_o = self.split(batch_size)
        parts = []
        if b_p:
            parts.append(self.planner_buffer.sample_rows(b_p, rng))
        if b_o:
            parts.append(self.online_buffer.sample_rows(b_o, rng))
        return parts[0] if len(parts) == 1 else np.concatenate(parts)

    def sample(self, batch_size: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
        return split(self.sample_rows(batch_size, rng), self.layout)

    def state_dict(self) -> dict:
        return {"planner": self.planner_buffer.state_dict(),
                "online": self.online_buffer.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.planner_buffer.load_state_dict(state["planner"])
        self.online_buffer.load_state_dict(state["online"])
