"""Configuration dataclasses of the learner: the paper's values as defaults (Section VI-C).

Every run writes the resolved configuration next to its outputs (``config.json`` in the run
folder: ``RunConfig.to_dict()``, and `train` adds the planner's ReapConfig and the task's
TaskConfig under ``reap`` and ``task``), and ``RunConfig.from_dict`` reads it back. Files,
overrides and checks are pripg_core.config_io's; the training protocols are config/*.yaml.

Values the paper states (Section VI-C, "Compared Algorithms and Hyperparameters"):
    2 x 256 ReLU networks, Adam lr 3e-4 (all methods);
    P2P-SAC: beta_0 = beta_f = 10, T_p = 1e5, T_d = 0, tau_g = 1, C_P = 1e6, C = 2e6;
    Accelerated SAC: T_p = 1e5, T_d = 5e4, beta_0 = 10 (decaying to 0), single buffer;
    PPO: clip ratio 0.2.
Values the paper leaves open and that we chose (the usual SAC values of Haarnoja et al. 2018,
which are also Stable-Baselines3's and CleanRL's defaults):
    batch B = 256, discount gamma = 0.99, Polyak rho_poly = 0.995 (tau = 0.005),
    target entropy H_bar = -dim(U), initial temperature alpha = 1, planner-logit margin
    epsilon = 1e-4 (the authors' code clamps the normalized action to +-0.9999, i.e. L = 1 - eps).

Time convention: the schedule time t of Definition (Schedule) counts environment steps summed
over all parallel environments (one vector step of B envs advances t by B). The schedule is
evaluated once per vector step, at the t of the first transition of that step.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from pripg_core import config_io

ALGORITHMS = ("sac", "p2p_sac", "accel_sac", "ppo")
GATE_VALUES = ("soft", "q")  # P2PSACConfig.gate_value: the paper's eq. (SoftValue), the authors' code


@dataclass
class NetworkConfig:
    """Actor and critic networks (paper: "two hidden layers of 256 units (ReLU)").

    Attributes:
        hidden_sizes: units of each hidden layer (paper: 256, 256).
        activation: "relu" | "tanh" | "elu" (paper: ReLU).
        log_std_min, log_std_max: clamp of the actor's log standard deviation (CleanRL values).
    """

    hidden_sizes: tuple[int, ...] = (256, 256)
    activation: str = "relu"
    log_std_min: float = -5.0
    log_std_max: float = 2.0


@dataclass
class SACConfig:
    """Soft Actor-Critic (Section II-E).

    Attributes:
        lr: Adam learning rate of actor, critics and temperature (paper: 3e-4).
        batch_size: mini-batch size B (chosen: 256).
        gamma: discount (chosen: 0.99).
        polyak: rho_poly of phi_targ <- rho phi_targ + (1 - rho) phi (chosen: 0.995).
        init_alpha: initial entropy temperature alpha (chosen: 1.0).
        target_entropy: H_bar; None means -dim(U) (the usual choice).
        autotune_alpha: learn alpha by minimizing L_alpha (Section V-E).
        buffer_capacity: C, total replay capacity (paper: 2e6).
        learning_starts: env steps (total over envs) before the first gradient update; until
            then the learner's own actions are uniform random (the planner's are used as usual).
        gradient_steps: gradient updates per vector step once learning has started (the
            Stable-Baselines3 convention train_freq = 1 step, gradient_steps = 1).
        update_kernel: who runs the same update: "autograd" (algorithms/sac.py, the reference),
            "manual" (hand-written backward), "compiled" (C, CPU only) or "auto" (compiled
            where it applies, else manual); "python" is the old name of "manual".
    """

    lr: float = 3e-4
    batch_size: int = 256
    gamma: float = 0.99
    polyak: float = 0.995
    init_alpha: float = 1.0
    target_entropy: float | None = None
    autotune_alpha: bool = True
    buffer_capacity: int = 2_000_000
    learning_starts: int = 5_000
    gradient_steps: int = 1
    update_kernel: str = "auto"


@dataclass
class ScheduleConfig:
    """Three-phase maturity schedule, Definition (Schedule). Paper (P2P-SAC): T_p = 1e5, T_d = 0,
    beta_0 = beta_f = 10.

    Attributes:
        plateau_steps: T_p, env steps of the plateau phase (weight beta_0).
        anneal_steps: T_d, env steps of the annealing phase (0 collapses it).
        beta_0: weight of the planner-guidance loss during the plateau.
        beta_f: weight after the annealing (the maturity phase).
    """

    plateau_steps: int = 100_000
    anneal_steps: int = 0
    beta_0: float = 10.0
    beta_f: float = 10.0


@dataclass
class P2PSACConfig:
    """P2P-SAC specific parameters (Section V).

    Attributes:
        planner_capacity: C_P, capacity of the write-once planner buffer D_P (paper: 1e6); the
            FIFO online buffer D_O gets C - C_P (C = SACConfig.buffer_capacity).
        gate_temperature: tau_g of eq. (SigmoidGate) (paper: 1.0).
        gate_value: the value V(s) that the planner's advantage eq. (PlannerAdvantage) is taken
            against: "soft" (the paper, eq. SoftValue: min_j Q_j(s, u~) - alpha log pi(u~|s))
            or "q" (the authors' code: min_j Q_j(s, u~), without the entropy term).
        logit_margin: epsilon of eq. (PlannerLogit), L = 1 - epsilon (authors: 0.9999 clamp).
        schedule: the three-phase maturity schedule.
    """

    planner_capacity: int = 1_000_000
    gate_temperature: float = 1.0
    gate_value: str = "soft"
    logit_margin: float = 1e-4
    schedule: ScheduleConfig = field(default_factory=ScheduleConfig)


@dataclass
class AccelSACConfig:
    """Accelerated SAC (Beikmohammadi et al. 2024) as configured in Section VI-C: output-space
    pseudo-label loss, plateau-then-decay T_p = 1e5, T_d = 5e4, beta_0 = 10 decaying to 0, one
    FIFO buffer of capacity C.

    Attributes:
        schedule: the plateau-then-decay weight beta_t of the pseudo-label loss.
        substitute_during_plateau: execute the planner's action (where h = 1) during the
            plateau, a reading of Beikmohammadi et al.'s prior-policy data collection; off by
            default, as the paper describes the baseline by its loss and schedule only.
    """

    schedule: ScheduleConfig = field(
        default_factory=lambda: ScheduleConfig(plateau_steps=100_000, anneal_steps=50_000,
                                               beta_0=10.0, beta_f=0.0))
    substitute_during_plateau: bool = False


@dataclass
class PPOConfig:
    """PPO (Schulman et al. 2017); paper: clip 0.2. Others are the usual Stable-Baselines3
    defaults.

    Attributes:
        lr: Adam learning rate of the policy and value networks.
        rollout_steps: steps per environment of one rollout (it holds rollout_steps * B
            transitions).
        epochs: optimization passes over each rollout.
        minibatch_size: transitions per gradient step.
        gamma: discount.
        gae_lambda: lambda of generalized advantage estimation.
        clip_ratio: epsilon of the clipped surrogate objective (paper: 0.2).
        value_coef: weight of the value loss.
        entropy_coef: weight of the entropy bonus.
        max_grad_norm: gradient-norm clip.
    """

    lr: float = 3e-4
    rollout_steps: int = 256
    epochs: int = 10
    minibatch_size: int = 256
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_ratio: float = 0.2
    value_coef: float = 0.5
    entropy_coef: float = 0.0
    max_grad_norm: float = 0.5


@dataclass
class RunConfig:
    """One training run.

    Attributes:
        algo: "sac" | "p2p_sac" | "accel_sac" | "ppo".
        total_steps: env steps (total over envs) to train for.
        seed: seeds python, numpy, torch and the envs.
        device: "auto" (CUDA when present), "cpu" or "cuda".
        num_envs: parallel environments B of the vector env.
        eval_every: env steps between deterministic evaluations (0 disables).
        eval_episodes: episodes per evaluation.
        checkpoint_every: env steps between "last" checkpoints (0: only at the end).
        log_every: env steps between training-metric rows.
        run_dir: the run folder (config, metrics CSV, TensorBoard, checkpoints).
        control_dt: seconds per env step for the runtime metric (paper: 0.02 s).
        torch_threads: torch.set_num_threads (0 leaves torch's default).
        flush_denormals: torch.set_flush_denormal(True) on the training thread: float values
            below 1.2e-38 compute as 0 (Adam's decaying moments of silent ReLU units otherwise
            slow the CPU); False keeps IEEE subnormals.
        update_thread: in-process, run the SAC family's update on a second thread while the env
            steps (runners/update_thread.py), in the same order; False runs it on the main
            thread. Through ROS the update stays on the main thread.
        progress: show a tqdm progress bar.
        tensorboard: also write TensorBoard events.
        model_card: at the end of a finished run (`train`), evaluate its policy file and write
            <run_dir>/checkpoints/MODEL_CARD.md (runners/model_card.py).
        network: the actor and critic networks.
        sac: SAC, the base of every off-policy learner here.
        p2p: what P2P-SAC adds (Section V).
        accel: the Accelerated SAC baseline.
        ppo: the PPO baseline.
    """

    algo: str = "p2p_sac"
    total_steps: int = 1_000_000
    seed: int = 0
    device: str = "auto"
    num_envs: int = 1
    eval_every: int = 50_000
    eval_episodes: int = 10
    checkpoint_every: int = 50_000
    log_every: int = 1_000
    run_dir: str = "runs/p2p_sac"
    control_dt: float = 0.02
    torch_threads: int = 0
    flush_denormals: bool = True
    update_thread: bool = True
    progress: bool = True
    tensorboard: bool = True
    model_card: bool = True
    network: NetworkConfig = field(default_factory=NetworkConfig)
    sac: SACConfig = field(default_factory=SACConfig)
    p2p: P2PSACConfig = field(default_factory=P2PSACConfig)
    accel: AccelSACConfig = field(default_factory=AccelSACConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)

    def __post_init__(self) -> None:
        validate(self)

    def to_dict(self) -> dict[str, Any]:
        """Plain (JSON/YAML/weights_only-safe) nested dict."""
        return config_io.to_dict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RunConfig:
        """Inverse of to_dict (keys it leaves out keep their defaults); an unknown key or a
        value of the wrong type raises config_io.ConfigError (a ValueError) naming the key."""
        return config_io.from_dict(cls, data)


BACKENDS = ("mujoco", "kinematic")
EXECUTOR_KINDS = ("events", "single")
PIN_MODES = ("auto", "on", "off")


@dataclass
class GraphConfig:
    """How `train` runs: the backend, the node graph it drives or starts, or no graph at all.

    Attributes:
        backend: "mujoco" (the MuJoCo Go2) or "kinematic" (the fast model of the same interface).
        in_process: no ROS: the env and the REAP planner run in the learner's process.
        planner: use the REAP planner (false: h = 0 at every step, and no planner is started).
        sim_namespaces: namespaces of the sim nodes to train on ("" is the root namespace).
        discovery_timeout: seconds to look for running sim and planner nodes before starting them.
        step_timeout: seconds a sim may take to answer one step before training stops (exit 3).
        plan_timeout: seconds to wait for the planner's answer; a later answer counts as h = 0.
        pin_cpus: "auto" (on a 2-CPU machine with one sim), "on" or "off": pin the training
            thread to one CPU and the nodes train starts, and the learner's other threads, to the others.
        executor: rclpy executor of the learner and of the nodes it starts: "events" or "single".
        record: record the graph's topics to an MCAP bag in this folder ("" : <run>/bag; unset: no bag).
    """

    backend: str = "mujoco"
    in_process: bool = False
    planner: bool = True
    sim_namespaces: tuple[str, ...] = ("",)
    discovery_timeout: float = 3.0
    step_timeout: float = 30.0
    plan_timeout: float = 0.5
    pin_cpus: str = "auto"
    executor: str = "events"
    record: str | None = None

    def __post_init__(self) -> None:
        for name, allowed in (("backend", BACKENDS), ("pin_cpus", PIN_MODES), ("executor", EXECUTOR_KINDS)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"graph.{name} must be one of {', '.join(allowed)}, got {getattr(self, name)!r}")
        if not self.sim_namespaces:
            raise ValueError("graph.sim_namespaces needs at least one namespace ('' is the root)")
        for name in ("discovery_timeout", "step_timeout", "plan_timeout"):
            if getattr(self, name) <= 0:
                raise ValueError(f"graph.{name} must be > 0, got {getattr(self, name)}")


def validate(cfg: RunConfig) -> None:
    """Raise ValueError (one line) for an inconsistent configuration."""
    if cfg.algo not in ALGORITHMS:
        raise ValueError(f"algo must be one of {ALGORITHMS}, got {cfg.algo!r}")
    if cfg.device not in ("auto", "cpu", "cuda") and not str(cfg.device).startswith("cuda:"):
        raise ValueError(f"device must be auto, cpu or cuda, got {cfg.device!r}")
    for name in ("total_steps", "eval_every", "checkpoint_every", "log_every"):
        if int(getattr(cfg, name)) < 0:
            raise ValueError(f"{name} must be >= 0, got {getattr(cfg, name)}")
    if cfg.num_envs < 1:
        raise ValueError(f"num_envs must be >= 1, got {cfg.num_envs}")
    s = cfg.sac
    if s.batch_size < 1 or s.buffer_capacity < 1:
        raise ValueError("sac.batch_size and sac.buffer_capacity must be >= 1")
    if not 0.0 <= s.polyak <= 1.0 or not 0.0 <= s.gamma <= 1.0:
        raise ValueError("sac.polyak and sac.gamma must be in [0, 1]")
    if s.lr <= 0 or s.init_alpha <= 0:
        raise ValueError("sac.lr and sac.init_alpha must be > 0")
    if s.update_kernel not in ("autograd", "manual", "compiled", "auto", "python"):
        raise ValueError(f"sac.update_kernel must be autograd, manual, compiled or auto, got "
                         f"{s.update_kernel!r}")
    p = cfg.p2p
    if cfg.algo == "p2p_sac" and not 0 < p.planner_capacity < s.buffer_capacity:
        raise ValueError(f"need 0 < C_P < C, got C_P={p.planner_capacity}, C={s.buffer_capacity}")
    if p.gate_temperature <= 0:
        raise ValueError(f"gate_temperature tau_g must be > 0, got {p.gate_temperature}")
    if p.gate_value not in GATE_VALUES:
        raise ValueError(f"p2p.gate_value must be one of {', '.join(GATE_VALUES)}, got "
                         f"{p.gate_value!r}")
    if not 0.0 < p.logit_margin < 1.0:
        raise ValueError(f"logit_margin epsilon must be in (0, 1), got {p.logit_margin}")
    for sched in (p.schedule, cfg.accel.schedule):
        validate_schedule(sched)
    if cfg.algo == "p2p_sac" and p.schedule.beta_f <= 0:
        raise ValueError("P2P-SAC needs beta_f > 0 (Definition Schedule)")
    if cfg.ppo.rollout_steps < 1 or cfg.ppo.minibatch_size < 1 or cfg.ppo.epochs < 1:
        raise ValueError("ppo.rollout_steps, minibatch_size and epochs must be >= 1")


def validate_schedule(sched: ScheduleConfig) -> None:
    if sched.plateau_steps < 0 or sched.anneal_steps < 0:
        raise ValueError("schedule: T_p and T_d must be >= 0")
    if sched.beta_0 < 0 or sched.beta_f < 0:
        raise ValueError("schedule: beta_0 and beta_f must be >= 0")

