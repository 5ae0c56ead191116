"""The compiled control tick of the MuJoCo Go2 backend: csrc/go2_tick.c through ctypes.

Go2MujocoBackend.step in Python spends about as long around the physics as in it at N = 1
(pi_ll through ONNX Runtime, the observation, the trim, the readings: ~140 us against ~240 us
of mj_step per tick on the 2-core development CPU). go2_tick.c does the same steps for all N
robots in one call: the heading hold, the command slew and velocity trim, pi_ll's
observation, pi_ll itself (its Gemm/Elu chain in float32 C), the joint targets, the physics
substeps, the contact and fall checks. Everything but pi_ll is the same float64 arithmetic as
the Python path; pi_ll's float32 sums run in another order than ONNX Runtime's, so actions
agree to float32 rounding, not bit for bit (tests/test_go2_tick.py).

The library is built with the C compiler against the MuJoCo headers and library of the
installed `mujoco` wheel:

    python -m pripg_sim_node.go2_tick           # build (scripts/setup.sh does this), ~2 s
    python -m pripg_sim_node.go2_tick --check   # exit 0 if it loads

into $PRIPG_BUILD_DIR (default ~/.cache/pripg_rl) under a name hashed from the source, the
MuJoCo version and the compiler, so a stale build never loads. Go2Config.tick chooses:
"auto" (the compiled tick where it loads, else the Python one, logged once), "compiled"
(an error where it does not load) or "python".
"""

from __future__ import annotations

import ctypes
from pathlib import Path

import mujoco
import numpy as np

from pripg_core.c_library import CLibrary, arch_flags

from .go2_layout import NJ, OBS_DIM, RobotStruct, robot_struct
from .walking_policy import gemm_elu_layers

SOURCE = Path(__file__).resolve().parent / "csrc" / "go2_tick.c"
MAX_LAYERS, MAX_WIDTH = 8, 1024  # pi_ll's depth and width, as in go2_tick.c


class PolicyStruct(ctypes.Structure):
    """go2_policy: pi_ll's layers, (in, out) transposed weights and biases, float32."""

    _fields_ = [("n_layers", ctypes.c_int),
                ("dims", ctypes.c_int * (MAX_LAYERS + 1)),
                ("weights_t", ctypes.POINTER(ctypes.c_float) * MAX_LAYERS),
                ("biases", ctypes.POINTER(ctypes.c_float) * MAX_LAYERS)]


# ------------------------------------------------------------------------------ build
def _mujoco_dir() -> Path:
    return Path(mujoco.__file__).resolve().parent


def _mujoco_library() -> Path:
    libs = sorted(_mujoco_dir().glob("libmujoco.so*")) or sorted(_mujoco_dir().glob("libmujoco*"))
    if not libs:
        raise RuntimeError(f"no libmujoco in {_mujoco_dir()}")
    return libs[-1]


def _flags(output: Path) -> list[str]:
    # fp-contract off: the float64 controller arithmetic rounds as the Python path's does (no
    # fused multiply-adds).
    lib = _mujoco_library()
    return ["-O3", *arch_flags(), "-ffp-contract=off", "-fno-math-errno", "-shared", "-fPIC",
            f"-I{_mujoco_dir() / 'include'}", str(SOURCE), "-o", str(output),
            f"-L{lib.parent}", f"-l:{lib.name}", f"-Wl,-rpath,{lib.parent}", "-lm"]


def _configure(lib: ctypes.CDLL) -> None:
    vp = ctypes.c_void_p
    lib.go2_step.argtypes = [ctypes.c_int, vp, vp, vp, ctypes.POINTER(PolicyStruct), vp, vp, vp,
                             vp]
    lib.go2_step.restype = None
    lib.go2_policy_eval.argtypes = [ctypes.POINTER(PolicyStruct), vp, vp]
    lib.go2_policy_eval.restype = None
    lib.go2_observation.argtypes = [vp, vp, vp, vp]
    lib.go2_observation.restype = None
    lib.go2_yaw_hold.argtypes = [vp, vp]
    lib.go2_yaw_hold.restype = ctypes.c_double


LIBRARY = CLibrary("go2_tick", SOURCE, _flags, f"mujoco {mujoco.__version__}", _configure,
                   "python -m pripg_sim_node.go2_tick")
build, load, load_error, library_path = LIBRARY.build, LIBRARY.load, LIBRARY.load_error, LIBRARY.path


# ------------------------------------------------------------------------ the tick
class CompiledPolicy:
    """pi_ll's Gemm/Elu chain as float32 arrays for the C evaluation (kept alive here)."""

    def __init__(self, onnx_path: str | Path) -> None:
        layers = gemm_elu_layers(Path(onnx_path).read_bytes())
        if len(layers) > MAX_LAYERS:
            raise ValueError(f"pi_ll has {len(layers)} layers, the compiled tick takes "
                             f"{MAX_LAYERS}")
        self._arrays = [(np.ascontiguousarray(w.T, np.float32), np.ascontiguousarray(b, np.float32))
                        for w, b in layers]
        s = PolicyStruct()
        s.n_layers = len(layers)
        s.dims[0] = layers[0][0].shape[1]
        fp = ctypes.POINTER(ctypes.c_float)
        for k, (wt, b) in enumerate(self._arrays):
            s.dims[k + 1] = wt.shape[1]
            s.weights_t[k] = wt.ctypes.data_as(fp)
            s.biases[k] = b.ctypes.data_as(fp)
        self.struct = s
        self.obs_dim, self.action_dim = int(s.dims[0]), int(s.dims[len(layers)])
        widths = [int(s.dims[k]) for k in range(len(layers) + 1)]
        if (self.obs_dim, self.action_dim) != (OBS_DIM, NJ) or max(widths) > MAX_WIDTH:
            raise ValueError(f"pi_ll layer widths {widths}: the compiled tick takes {OBS_DIM} "
                             f"inputs, {NJ} outputs and at most {MAX_WIDTH} units a layer")

    def __call__(self, obs: np.ndarray, lib: ctypes.CDLL) -> np.ndarray:
        """pi_ll on (N, obs_dim) observations (clipped to +-100 first, as WalkingPolicy)."""
        x = np.clip(np.asarray(obs, np.float32), -100.0, 100.0)
        out = np.empty((len(x), self.action_dim), np.float32)
        for i in range(len(x)):
            lib.go2_policy_eval(ctypes.byref(self.struct), x[i].ctypes.data,
                                out[i].ctypes.data)
        return out.astype(np.float64)


class CompiledTick:
    """go2_step over the robots of a Go2MujocoBackend: one C call per control tick.

    Each Go2Sim (go2_mujoco.py) gets its RobotStruct, built from its public layout and
    tick_params (go2_layout.py) and handed over with sim.attach_robot, which then holds its
    controller state; step(u_body) writes positions (N, 2), collided (N,) and fallen (N,) into
    self.pos, self.hit and self.fell. task: the TaskConfig of the heading hold.
    """

    def __init__(self, lib: ctypes.CDLL, model: mujoco.MjModel, sims: list, policy_path,
                 task) -> None:
        self.lib, self.model = lib, model
        self.policy = CompiledPolicy(policy_path)
        self.robots: list[RobotStruct] = [
            sim.attach_robot(robot_struct(sim.layout, sim.tick_params, task.yaw_hold_gain,
                                          task.yaw_rate_limit)) for sim in sims]
        n = len(sims)
        self._datas = (ctypes.c_void_p * n)(*[sim.data._address for sim in sims])
        self._robot_ptrs = (ctypes.c_void_p * n)(*[ctypes.addressof(r) for r in self.robots])
        self._n = n
        self._u = np.zeros((n, 2))
        self.pos = np.zeros((n, 2))
        self.hit = np.zeros(n, dtype=bool)
        self.fell = np.zeros(n, dtype=bool)
        self._args = (n, model._address, ctypes.addressof(self._datas),
                      ctypes.addressof(self._robot_ptrs), ctypes.byref(self.policy.struct),
                      self._u.ctypes.data, self.pos.ctypes.data, self.hit.ctypes.data,
                      self.fell.ctypes.data)

    def step(self, u_body: np.ndarray) -> None:
        self._u[:] = u_body
        self.lib.go2_step(*self._args)


def main() -> None:
    LIBRARY.main(__doc__.splitlines()[0])


if __name__ == "__main__":
    main()
