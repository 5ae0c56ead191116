"""REAP's compiled hot path: csrc/reap.c through ctypes (ReapConfig.kernel).

At the training batch (8 envs) the numpy path of reap.py spends most of a plan() call on
per-operation overhead, not arithmetic: ~40 small numpy calls per iteration of eq. (REAP),
~50 in the linearization of eq. (TightenedSets) and ~100 around them (feasible start,
recovery), a few microseconds each, against arrays of a few hundred numbers. reap.c does the
same in loops over the batch:

* linearize(z_lin):              MpcProblem.linearize (tangent halfspaces, tie-break);
* constraint_values(z0, u, lc):  MpcProblem.constraint_values (eq. Constraintall);
* feasible_start(...):           ReapPlanner._feasible_start (warm, cold, recovery start);
* iterate(...):                  ReapPlanner._iterate, the whole iteration budget in one call
                                 (the deadline of t_cpu checked before every iteration);
* recovery_push(z0, u):          ReapPlanner._recovery_push (relax_push's outward term).

ReapPlanner.plan keeps the rest (lag compensation, warm-start storage, the unsafe action, the
body frame) in numpy and calls these in place of the numpy ones, so both paths run the same
plan() and agree to float64 rounding (tests/test_reap_kernel.py).

    python -m pripg_planner_node.fast.reap_kernel           # build (scripts/setup.sh does this), ~1 s
    python -m pripg_planner_node.fast.reap_kernel --check   # exit 0 if it loads
"""

from __future__ import annotations

import ctypes
import math
import time
from pathlib import Path

import numpy as np

from pripg_core.c_library import CLibrary, arch_flags

from ..config import ReapConfig
from ..mpc_problem import LinearizedConstraints, MpcProblem

SOURCE = Path(__file__).resolve().parent / "csrc" / "reap.c"
MAX_HORIZON, MAX_STAGE_ROWS = 512, 64  # as in reap.c
BUILD_COMMAND = "python -m pripg_planner_node.fast.reap_kernel"

_vp, _i, _d = ctypes.c_void_p, ctypes.c_int, ctypes.c_double


class ProblemStruct(ctypes.Structure):
    """reap_problem of reap.c: the MpcProblem's geometry and cost, the ReapConfig's flow."""

    _fields_ = ([("N", _i), ("K", _i), ("W", _i), ("dt", _d), ("u_max", _d)]
                + [(name, _vp) for name in ("centers", "inflation", "gdir", "blocked", "wall_a",
                                            "wall_b", "stage_scale", "stage_q", "lu")]
                + [(name, _d) for name in ("tie_angle", "cos_cone", "cos_blocked_cone",
                                           "blocked_angle", "beta", "inv_omega", "zeta",
                                           "zeta_dual", "growth_max", "lambda_min",
                                           "lambda_max", "tau", "armijo", "backtrack", "tol")]
                + [("max_backtracks", _i), ("dual_predictor", _i)]
                + [(name, _d) for name in ("lambda_init", "recovery_slack", "recovery_gain",
                                           "robot_radius")]
                + [("warm_start_duals", _i), ("relax", _i), ("obstacle_radius", _vp),
                   ("arena_wall_b", _vp)])


def _flags(output: Path) -> list[str]:
    # fp-contract off: the elementwise float64 arithmetic rounds as numpy's does (no fused
    # multiply-adds).
    return ["-O3", *arch_flags(), "-ffp-contract=off", "-fno-math-errno", "-shared", "-fPIC",
            str(SOURCE), "-o", str(output), "-lm"]


def _configure(lib: ctypes.CDLL) -> None:
    lib.reap_struct_size.argtypes = []
    lib.reap_struct_size.restype = ctypes.c_long
    if lib.reap_struct_size() != ctypes.sizeof(ProblemStruct):
        raise OSError(f"struct size {lib.reap_struct_size()} in the library, "
                      f"{ctypes.sizeof(ProblemStruct)} here: reap.c and reap_kernel.py disagree")
    lib.reap_clock.argtypes = []
    lib.reap_clock.restype = _d
    clock = time.get_clock_info("perf_counter").implementation
    if "CLOCK_MONOTONIC" not in clock:  # the deadline is compared in reap.c's clock
        raise OSError(f"time.perf_counter uses {clock}, reap.c the monotonic clock")
    lib.reap_linearize.argtypes = [_vp, _i, _vp, _vp, _vp]
    lib.reap_linearize.restype = None
    lib.reap_constraint_values.argtypes = [_vp, _i, _vp, _vp, _vp, _vp, _vp]
    lib.reap_constraint_values.restype = None
    lib.reap_iterate.argtypes = [_vp, _i, _vp, _vp, _vp, _vp, _vp, _vp, _vp, _i, _d, _vp, _vp]
    lib.reap_iterate.restype = _i
    lib.reap_start.argtypes = [_vp, _i] + [_vp] * 12
    lib.reap_start.restype = None
    lib.reap_recovery_push.argtypes = [_vp, _i, _vp, _vp, _vp]
    lib.reap_recovery_push.restype = None


LIBRARY = CLibrary("reap", SOURCE, _flags, "", _configure, BUILD_COMMAND)
build, load, load_error = LIBRARY.build, LIBRARY.load, LIBRARY.load_error


def _ptr(a: np.ndarray) -> int:
    return a.ctypes.data


class ReapKernel:
    """The compiled primitives for one MpcProblem and ReapConfig (reap.c's reap_problem)."""

    def __init__(self, lib: ctypes.CDLL, problem: MpcProblem, config: ReapConfig) -> None:
        self.lib, self.problem, self.config = lib, problem, config
        if problem.N > MAX_HORIZON or problem.n_s > MAX_STAGE_ROWS:
            raise ValueError(f"the compiled kernel takes a horizon of at most {MAX_HORIZON} and "
                             f"{MAX_STAGE_ROWS} halfspaces per stage")
        arena = problem.arena
        f64 = lambda x: np.ascontiguousarray(x, dtype=np.float64)  # noqa: E731
        # The arrays reap_problem points at, alive as long as the kernel: the problem's own
        # where they are contiguous already, so that changing them in place reaches reap.c.
        self._keep = {
            "centers": f64(problem.centers.reshape(-1, 2)), "inflation": f64(problem.inflation),
            "gdir": f64(problem._gdir.reshape(-1, 2)),
            "blocked": np.ascontiguousarray(problem.flank_blocked).view(np.uint8),
            "wall_a": f64(problem.wall_a), "wall_b": f64(problem.wall_b),
            "stage_scale": f64(problem.stage_scale), **_cost_structure(problem),
            "obstacle_radius": f64(arena.obstacle_radii()),
            "arena_wall_b": f64(arena.wall_halfspaces(0.0)[1])}
        if not np.array_equal(arena.wall_halfspaces(0.0)[0], problem.wall_a):
            raise ValueError("the arena's wall normals differ from the MPC problem's")
        s = ProblemStruct()
        s.N, s.K, s.W = problem.N, problem.n_obs, len(problem.wall_b)
        s.dt, s.u_max = float(problem.dt), float(config.u_max)
        for name, arr in self._keep.items():
            setattr(s, name, _ptr(arr))
        s.tie_angle = float(config.tie_break_angle)
        s.cos_cone = float(np.cos(config.tie_break_cone))  # as MpcProblem.linearize computes them
        s.cos_blocked_cone = float(np.cos(config.tie_break_blocked_cone))
        s.blocked_angle = float(config.tie_break_blocked_angle)
        s.beta, s.inv_omega, s.zeta = float(config.beta), 1.0 / config.omega, float(config.zeta)
        s.zeta_dual, s.growth_max = float(config.zeta_dual), float(config.dual_growth_max)
        s.lambda_min, s.lambda_max = float(config.lambda_min), float(config.lambda_max)
        s.tau, s.armijo = float(config.fraction_to_boundary), float(config.armijo)
        s.backtrack, s.tol = float(config.backtrack), float(config.tol)
        s.max_backtracks, s.dual_predictor = int(config.max_backtracks), int(config.dual_predictor)
        s.lambda_init, s.recovery_slack = float(config.lambda_init), float(config.recovery_slack)
        s.recovery_gain, s.robot_radius = float(config.recovery_gain), float(arena.robot_radius)
        s.warm_start_duals = int(config.warm_start_duals)
        s.relax = int(config.recovery in ("relax", "relax_push"))
        self.struct = s
        self._p = ctypes.addressof(s)

    def linearize(self, z_lin: np.ndarray) -> LinearizedConstraints:
        """MpcProblem.linearize: halfspaces at predicted states z_lin (B, N, 2)."""
        pr = self.problem
        z = np.ascontiguousarray(z_lin, dtype=np.float64)
        bsz, n = z.shape[:2]
        a = np.empty((bsz, n, pr.n_s, 2))
        b = np.empty((bsz, n, pr.n_s))
        self.lib.reap_linearize(self._p, bsz * n, _ptr(z), _ptr(a), _ptr(b))
        return LinearizedConstraints(a, b)

    def constraint_values(self, z0: np.ndarray, u: np.ndarray, lc: LinearizedConstraints
                          ) -> np.ndarray:
        """MpcProblem.constraint_values: eta_i^T u + g_i, shape (B, n_rows)."""
        z0, u, a, b = _contiguous(z0, u, lc)
        c = np.empty((len(z0), self.problem.n_rows))
        self.lib.reap_constraint_values(self._p, len(z0), _ptr(z0), _ptr(u), _ptr(a), _ptr(b),
                                        _ptr(c))
        return c

    def feasible_start(self, z0: np.ndarray, u_warm: np.ndarray, lam_warm: np.ndarray,
                       has_warm: np.ndarray, clear: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray, LinearizedConstraints, np.ndarray,
                                  np.ndarray]:
        """ReapPlanner._feasible_start: (u, lam, rows, feasible, recovering) for B envs; clear
        (B,) bool: the robot is not in collision (the recovery start applies)."""
        pr = self.problem
        z0 = np.ascontiguousarray(z0, dtype=np.float64)
        bsz = len(z0)
        u_warm = np.ascontiguousarray(u_warm, dtype=np.float64)
        lam_warm = np.ascontiguousarray(lam_warm, dtype=np.float64)
        flags = np.ascontiguousarray(np.stack([has_warm, clear]), dtype=np.uint8)
        u, lam = np.empty((bsz, pr.n_u)), np.empty((bsz, pr.n_rows))
        a, b = np.empty((bsz, pr.N, pr.n_s, 2)), np.empty((bsz, pr.N, pr.n_s))
        c = np.empty(pr.n_rows)
        out = np.zeros((2, bsz), dtype=bool)  # feasible, recovering
        self.lib.reap_start(self._p, bsz, _ptr(z0), _ptr(u_warm), _ptr(lam_warm), _ptr(flags),
                            _ptr(flags) + bsz, _ptr(u), _ptr(lam), _ptr(a), _ptr(b), _ptr(c),
                            _ptr(out), _ptr(out) + bsz)
        return u, lam, LinearizedConstraints(a, b), out[0], out[1]

    def recovery_push(self, z0: np.ndarray, u_plan: np.ndarray) -> np.ndarray:
        """ReapPlanner._recovery_push: u (n, 2), world frame."""
        z0 = np.ascontiguousarray(z0, dtype=np.float64)
        u_plan = np.ascontiguousarray(u_plan, dtype=np.float64)
        u = np.empty_like(u_plan)
        self.lib.reap_recovery_push(self._p, len(z0), _ptr(z0), _ptr(u_plan), _ptr(u))
        return u

    def iterate(self, z0: np.ndarray, f: np.ndarray, u: np.ndarray, lam: np.ndarray,
                lc: LinearizedConstraints, max_iter: int, deadline: float | None,
                iters: np.ndarray, active: np.ndarray) -> int:
        """Up to max_iter iterations of eq. (REAP) for the envs where active; u, lam, iters
        (int64) and active (bool) are updated in place (contiguous float64 u, lam). Returns the
        iterations run."""
        for x, dtype in ((u, np.float64), (lam, np.float64), (iters, np.int64), (active, np.bool_)):
            if x.dtype != dtype or not x.flags.c_contiguous or not x.flags.writeable:
                raise ValueError("iterate: u, lam, iters and active must be writeable contiguous "
                                 "float64, float64, int64 and bool arrays")
        z0, _, a, b = _contiguous(z0, u, lc)
        f = np.ascontiguousarray(f, dtype=np.float64)
        c = np.empty((len(z0), self.problem.n_rows))
        act = active.view(np.uint8)
        k = self.lib.reap_iterate(self._p, len(z0), _ptr(z0), _ptr(f), _ptr(u), _ptr(lam),
                                  _ptr(a), _ptr(b), _ptr(c), int(max_iter),
                                  math.inf if deadline is None else float(deadline),
                                  _ptr(iters), _ptr(act))
        if k < 0:
            raise MemoryError("reap.c: out of memory for the iteration workspace")
        return k


def _cost_structure(problem: MpcProblem) -> dict[str, np.ndarray]:
    """H through its stages, as reap.c takes it: block (j, l) of H is
    sum_{k >= max(j, l)} dt^2 Q_k + [j == l] L_u (Q_k the weight of z_{k+1} in Qbar). A cost
    without that structure is a ValueError (the numpy path then runs)."""
    n, dt = problem.N, problem.dt
    q = np.stack([dt * dt * problem.Qbar[2 * k:2 * k + 2, 2 * k:2 * k + 2] for k in range(n)])
    lu = problem.Lu
    tail = np.cumsum(q[::-1], axis=0)[::-1]  # sum_{k >= j}
    h = np.block([[tail[max(j, k)] + (lu if j == k else 0.0) for k in range(n)] for j in range(n)])
    if not np.allclose(h, problem.H, rtol=1e-12, atol=1e-15) or \
            not np.allclose(problem.Qbar, np.kron(np.eye(n), np.ones((2, 2))) * problem.Qbar):
        raise ValueError("the MPC cost is not stagewise (H != S^T Qbar S + I (x) L_u with a "
                         "block-diagonal Qbar)")
    sym = lambda m: m[..., [0, 0, 1], [0, 1, 1]]  # noqa: E731  (m00, m01, m11)
    return {"stage_q": np.ascontiguousarray(sym(q)), "lu": np.ascontiguousarray(sym(lu))}


def _contiguous(z0, u, lc):
    c = lambda x: np.ascontiguousarray(x, dtype=np.float64)  # noqa: E731
    return c(z0), c(u), c(lc.a), c(lc.b)


if __name__ == "__main__":
    LIBRARY.main("Build (or --check) REAP's compiled hot path (csrc/reap.c).")
