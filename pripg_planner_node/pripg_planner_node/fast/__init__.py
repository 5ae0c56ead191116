"""Compiled fast paths of the planner agent (reap_kernel: REAP's primitives in C)."""
