"""Replay storage: the dual buffer of P2P-SAC (replay buffer and planner buffer)."""
