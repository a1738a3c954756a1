"""The configuration dataclasses: typed, frozen, each validating itself.

Each dataclass checks in ``__post_init__`` every field's type and choices against its annotation, then
the ranges, and names the offending field in its error. Leaf names are unique across the whole tree,
since each becomes one flag (:mod:`csd.config.flags`).

Physical quantities are SI (m, s, rad, N·m) unless a name says otherwise.
"""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass, field
from typing import Any, Literal, get_args, get_origin

from kernels.layout import NUM_JOINTS
from kernels.rewards import TERMS

Method = Literal["ours", "lsd", "metra", "ase", "cassi", "dominic"]
Variant = Literal["full", "intrinsic-only", "termination", "contact-avoidance"]
METHODS: tuple[str, ...] = get_args(Method)


def opt(default: Any, help: str) -> Any:
    """A dataclass field with a default and its ``--help`` text."""
    if isinstance(default, (list, dict, set)):
        raise TypeError("mutable defaults are not allowed in frozen configs; use a tuple")
    return field(default=default, metadata={"help": help})


def _require(cond: bool, cls: str, name: str, msg: str) -> None:
    if not cond:
        raise ValueError(f"{cls}.{name}: {msg}")


def _expected(hint: Any) -> str:
    """What a value of type ``hint`` looks like, for error messages."""
    if get_origin(hint) is tuple:
        return f"a list of {_expected(get_args(hint)[0])}s"
    if dataclasses.is_dataclass(hint):
        return f"a {hint.__name__}"
    return {bool: "true or false", int: "an integer", float: "a number", str: "a string"}.get(hint, str(hint))


def _conforms(value: Any, hint: Any) -> bool:
    if hint is bool:
        return isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if hint is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if hint is str:
        return isinstance(value, str)
    if get_origin(hint) is tuple:
        return isinstance(value, tuple) and all(_conforms(v, get_args(hint)[0]) for v in value)
    if dataclasses.is_dataclass(hint):
        return isinstance(value, hint)
    return True


def leaves(cls: type, prefix: tuple[str, ...] = ()) -> list[tuple[tuple[str, ...], dataclasses.Field, Any]]:
    """``(path, field, type)`` of every leaf field of ``cls``, depth first in declaration order."""
    hints = typing.get_type_hints(cls)
    out = []
    for f in dataclasses.fields(cls):
        hint = hints[f.name]
        if dataclasses.is_dataclass(hint):
            out += leaves(hint, prefix + (f.name,))
        else:
            out.append((prefix + (f.name,), f, hint))
    return out


def _check_fields(cfg: Any) -> None:
    """Every field of ``cfg`` against its annotation (so a JSON string where a number belongs, or a typo
    in a choice, is an error that names the field, not a TypeError deep inside the run)."""
    cls = type(cfg).__name__
    for name, hint in typing.get_type_hints(type(cfg)).items():
        value = getattr(cfg, name)
        if get_origin(hint) is Literal:
            choices = get_args(hint)
            _require(value in choices, cls, name, f"unknown {name} {value!r}; known: {', '.join(choices)}")
        else:
            _require(_conforms(value, hint), cls, name, f"must be {_expected(hint)}, got {value!r}")


@dataclass(frozen=True)
class SceneConfig:
    """The Newton world: which robot, from which USD, and the MuJoCo solver settings.

    ``contact_gap`` departs from Newton's default of 0.1 m. Contacts that are detected but not touching
    make no constraint rows, so they change nothing in the dynamics (trajectories are bit-identical to
    those at 0.1 m, tests/test_env.py), but each costs narrowphase and contact-update work. A foot would
    have to move faster than gap / substep to reach the ground from outside the gap within one substep.

    The contact and constraint buffers are sized for what a robot meets, not for every collider
    touching the ground at once, because MuJoCo's solver runs kernels over the whole row buffer every
    iteration. A world that overflows its buffers is counted in the log
    (``/solver/overflow_worlds_max``): its extra contacts are dropped for that step. The contacts and
    rows measured against both sizes are in docs/PERFORMANCE.md ("Contact and constraint buffers").
    """

    robot: str = opt("anymal_c", "the robot, one of robots/ (anymal_c, anymal_d, go2)")
    usd: str = opt("", "scene USD to load; empty = the robot's committed scene in robots/")
    solver_iterations: int = opt(10, "MuJoCo solver (Newton) iterations per substep")
    ls_iterations: int = opt(10, "MuJoCo line-search iterations per substep")
    cone: Literal["pyramidal", "elliptic"] = opt("pyramidal", "friction cone model")
    contact_capacity: int = opt(64, "per-world contact buffer (nconmax); 0 = the worst case counted from the model")
    constraint_capacity: int = opt(
        256, "per-world constraint-row buffer (njmax); 0 = the worst case counted from the model"
    )
    contact_margin_factor: float = opt(1.5, "the worst-case buffers (capacity 0) are this × the count from the model")
    contact_gap: float = opt(0.01, "contact detection distance beyond touching [m], every shape and the ground")

    def __post_init__(self) -> None:
        _check_fields(self)
        c = "SceneConfig"
        _require(self.contact_gap >= 0.0, c, "contact_gap", f"must be >= 0, got {self.contact_gap}")
        _require(self.contact_capacity >= 0, c, "contact_capacity", f"must be >= 0, got {self.contact_capacity}")
        _require(self.constraint_capacity >= 0, c, "constraint_capacity", f"must be >= 0, got {self.constraint_capacity}")
        _require(self.solver_iterations > 0, c, "solver_iterations", f"must be > 0, got {self.solver_iterations}")
        _require(self.ls_iterations > 0, c, "ls_iterations", f"must be > 0, got {self.ls_iterations}")
        _require(self.contact_margin_factor >= 1.0, c, "contact_margin_factor", "must be >= 1")


@dataclass(frozen=True)
class ControlConfig:
    """50 Hz joint-position actions tracked by a 400 Hz PD loop through the robot's drives.

    ``actuator`` "dc" (default) clips each PD torque to the drive's DC-motor torque–speed curve, as the
    paper's framework (Isaac Lab's ``DCMotor``; its ANYdrive 3 LSTM net clips to the same curve) does;
    the numbers are each joint's drive's (``robots/``). A drive can then push a joint only a little
    past its velocity limit. "ideal" is a flat ±effort_limit clip at any speed, what csd did before.

    The gains, armature and action scale belong to the robot: the defaults here are the ANYmal-C's, and a run
    takes its robot's own where no flag gives them (:func:`csd.config.robot.with_robot_defaults`). The
    ANYmal-C's kp = 150 N·m/rad, kd = 5 N·m·s/rad (Newton's ANYmal-C walking example), not the framework DC
    actuator's kp = 40, which holds the knees' load at the nominal stance only by sagging until the shanks
    touch the ground (measured in docs/TRAINING.md, with tools/gains.py). The framework trains the ANYmal-C
    with its LSTM actuator net, which holds the stance; kp = 150 is the stiff PD that does the same here,
    and keeps the explicit 400 Hz PD loop well inside its stability bound (docs/TRAINING.md).
    """

    action_scale: float = opt(0.5, "joint-position offset [rad] per unit action; default: the robot's")
    substeps: int = opt(8, "physics substeps per policy step")
    sim_dt: float = opt(0.0025, "physics substep [s] (400 Hz)")
    kp: float = opt(150.0, "PD stiffness [N·m/rad] of every joint; default: the robot's")
    kd: float = opt(5.0, "PD damping [N·m·s/rad] of every joint; default: the robot's")
    actuator: Literal["dc", "ideal"] = opt(
        "dc", "joint drive: the robot's DC-motor torque–speed limit (Isaac Lab's DCMotor), or an ideal "
              "±effort-limit clip at any speed")
    armature: float = opt(0.06, "joint armature [kg·m²] (reflected rotor inertia); default: the robot's")

    def __post_init__(self) -> None:
        _check_fields(self)
        c = "ControlConfig"
        _require(self.substeps > 0, c, "substeps", f"must be > 0, got {self.substeps}")
        _require(self.sim_dt > 0, c, "sim_dt", f"must be > 0, got {self.sim_dt}")
        _require(self.kp >= 0, c, "kp", f"gains must be non-negative, got {self.kp}")
        _require(self.kd >= 0, c, "kd", f"gains must be non-negative, got {self.kd}")
        _require(self.action_scale > 0, c, "action_scale", f"must be > 0, got {self.action_scale}")
        _require(self.armature >= 0, c, "armature", f"must be >= 0, got {self.armature}")

    @property
    def dt(self) -> float:
        """Policy step [s]."""
        return self.substeps * self.sim_dt


@dataclass(frozen=True)
class EnvConfig:
    """The vectorized legged-robot environment (its spawn and base-height target default to the robot's)."""

    num_envs: int = opt(4096, "parallel worlds (environments)")
    episode_length: int = opt(300, "policy steps per episode (of ControlConfig.dt each)")
    terminate_on_base_contact: bool = opt(True, "end an episode when the base touches the ground")
    spawn_height: float = opt(0.6, "base height at reset [m]; default: the robot's")
    spawn_xy_range: float = opt(0.0, "uniform ± offset of the spawn xy [m]")
    spawn_yaw_range: float = opt(3.141592653589793, "uniform ± spawn yaw [rad]")
    joint_noise: float = opt(0.0, "uniform ± noise on the nominal joint angles at reset [rad]")
    contact_threshold: float = opt(1.0, "a contact group touches the ground above this normal force [N]")
    base_height_target: float = opt(0.6, "base height the base_height term pulls towards [m]; default: the robot's")
    air_time_target: float = opt(0.5, "feet air time that scores 0 in feet_air_time [s]")
    joint_vel_excess_max: float = opt(
        1.0, "cap on each joint's speed above its limit in joint_vel_limits [rad/s], as Isaac Lab and "
             "legged_gym compute the term; 0: no cap, the paper's table read literally")
    unique_quat: bool = opt(
        False, "the base quaternion φ and the policy see: off, the simulator's as it integrates, continuous along an "
               "episode (Isaac Lab's root_quat_w); on, flipped to w >= 0, one per attitude but with a jump of 2 "
               "wherever a level base turns through yaw ±π (Isaac Lab's make_quat_unique)")
    reward_terms: tuple[str, ...] = opt(
        TERMS,
        "extrinsic reward terms that are computed (see kernels/rewards.py)",
    )
    reward_weights: tuple[float, ...] = opt(
        (30.0, 10.0, 10.0, 2.5e-7, 5e-2, 1e-3, 2.0, 10.0, 5.0),
        "magnitude of each term's weight, in reward_terms order; multiplied by the policy step dt",
    )
    scene: SceneConfig = field(default_factory=SceneConfig)
    control: ControlConfig = field(default_factory=ControlConfig)

    def __post_init__(self) -> None:
        _check_fields(self)
        c = "EnvConfig"
        _require(self.num_envs > 0, c, "num_envs", f"must be > 0, got {self.num_envs}")
        _require(self.episode_length > 0, c, "episode_length", f"must be > 0, got {self.episode_length}")
        for t in self.reward_terms:
            _require(t in TERMS, c, "reward_terms", f"unknown reward term {t!r}; known: {', '.join(TERMS)}")
        _require(
            len(self.reward_weights) == len(self.reward_terms),
            c,
            "reward_weights",
            f"needs one weight per term: {len(self.reward_terms)} terms, {len(self.reward_weights)} weights",
        )
        _require(all(w >= 0 for w in self.reward_weights), c, "reward_weights", "weights are magnitudes (>= 0)")
        _require(self.spawn_height > 0, c, "spawn_height", f"must be > 0, got {self.spawn_height}")
        for name in ("spawn_xy_range", "spawn_yaw_range", "joint_noise", "contact_threshold", "air_time_target",
                     "joint_vel_excess_max"):
            _require(getattr(self, name) >= 0, c, name, f"must be >= 0, got {getattr(self, name)}")


@dataclass(frozen=True)
class SkillConfig:
    """The skill distribution and the encoder φ."""

    skill_dim: int = opt(2, "skill (and latent) dimension of the continuous methods: 2 (disc) or 3 (ball)")
    skill_radius: float = opt(50.0, "skills are uniform in the disc/ball of this radius (the paper prior)")
    skill_prior: Literal["paper", "native"] = opt(
        "paper", "skill distribution of ours, lsd and metra: the paper's disc of radius skill_radius for every "
                 "method, or each method's own (lsd: N(0, I); metra: the unit circle/sphere; ours: the disc); "
                 "ase (unit sphere), cassi and dominic (one-hot) always draw from their own"
    )
    num_skills: int = opt(6, "number of discrete skills (cassi, dominic); z is one-hot")
    encoder_input: Literal["full", "xy", "velocity"] = opt(
        "full", "what the encoder/discriminator reads of the state: all of it, the base x, y only, or the "
                "base linear velocity only"
    )
    encoder_hidden: tuple[int, ...] = opt((256, 128, 64), "encoder MLP hidden sizes")
    # Departs from the paper's ReLU: while the motion carries nothing of z, Ours' loss is least at Δφ = 0, which a
    # ReLU φ reaches in the first updates by switching every unit off, and it never learns again (docs/RESULTS.md).
    encoder_activation: Literal["relu", "lrelu"] = opt(
        "lrelu", "the encoder's hidden activation: leaky ReLU (slope 0.01), whose units never stop passing a "
                 "gradient, or the paper's ReLU, under which φ of Ours turns constant in the first updates and "
                 "never learns again (Skill/encoder_live_units)"
    )

    def __post_init__(self) -> None:
        _check_fields(self)
        c = "SkillConfig"
        _require(self.skill_dim in (2, 3), c, "skill_dim", f"must be 2 or 3, got {self.skill_dim}")
        _require(self.skill_radius > 0, c, "skill_radius", "must be > 0")
        _require(self.num_skills >= 2, c, "num_skills", f"must be >= 2, got {self.num_skills}")
        _require(bool(self.encoder_hidden) and all(h > 0 for h in self.encoder_hidden), c, "encoder_hidden",
                 f"one or more sizes, each > 0, got {list(self.encoder_hidden)}")


@dataclass(frozen=True)
class ObjectiveConfig:
    """Skill-discovery objective, its Lagrangian constraint and the encoder optimiser."""

    method: Method = opt("ours", "skill-discovery objective")
    sigma: float = opt(
        1e-3, "intrinsic reward scale σ in 1/(1+σe) (ours); the paper gives no value, so this is csd's choice, "
              "scaled to the skill radius (docs/TRAINING.md says why)"
    )
    smooth_l1_beta: float = opt(5.0, "Smooth L1 β of the encoder loss (ours)")
    lambda_init: float = opt(30.0, "initial Lagrange multiplier")
    lambda_lr: float = opt(1e-4, "Lagrange multiplier learning rate")
    slack: float = opt(1e-6, "constraint slack")
    encoder_lr: float = opt(5e-3, "encoder Adam learning rate")
    encoder_epochs: int = opt(15, "encoder epochs per rollout")
    encoder_mini_batches: int = opt(4, "encoder mini-batches per epoch")
    intrinsic_weight: float = opt(1.0, "weight of the intrinsic reward in the PPO reward")
    positive_rewards: bool = opt(
        False,
        "clip each step's PPO reward (intrinsic + extrinsic) at 0 from below, as legged_gym's "
        "only_positive_rewards (not in the paper's text): without it, penalties larger than the intrinsic "
        "reward make ending an episode early by a fall pay",
    )
    norm: Literal["l2", "mean"] = opt(
        "l2", "constraint norms: full Euclidean (the paper) or per-dimension means (public LSD/METRA code)"
    )
    lipschitz: Literal["dual", "spectral"] = opt(
        "dual", "how ‖Δφ‖ ≤ ‖s′ − s‖ is kept (ours, lsd): the Lagrange multiplier, or spectral normalisation "
                "of every layer of φ (the public LSD code)"
    )
    ensemble_size: int = opt(8, "discriminators in cassi's DISDAIN ensemble")
    disdain_weight: float = opt(1.0, "weight of cassi's DISDAIN ensemble-disagreement bonus")
    successor_feature_rate: float = opt(
        0.01, "dominic: rate of the successor features' moving average, per encoder mini-batch"
    )
    diversity_l0: float = opt(
        0.0, "dominic: Van der Waals distance l0 between successor features (attraction beyond it); "
             "0 = repulsion only"
    )

    def __post_init__(self) -> None:
        _check_fields(self)
        c = "ObjectiveConfig"
        _require(self.lipschitz == "dual" or self.method in ("ours", "lsd"), c, "lipschitz",
                 f"spectral normalisation bounds φ by the Euclidean distance (ours, lsd); {self.method} has "
                 f"{'the temporal distance' if self.method == 'metra' else 'no latent-distance constraint'}")
        _require(self.ensemble_size >= 1, c, "ensemble_size", f"must be >= 1, got {self.ensemble_size}")
        _require(self.disdain_weight >= 0, c, "disdain_weight", f"must be >= 0, got {self.disdain_weight}")
        _require(0 < self.successor_feature_rate <= 1, c, "successor_feature_rate",
                 f"must be in (0, 1], got {self.successor_feature_rate}")
        _require(self.diversity_l0 >= 0, c, "diversity_l0", f"must be >= 0, got {self.diversity_l0}")
        _require(self.lambda_lr > 0, c, "lambda_lr", "must be > 0")
        _require(self.slack >= 0, c, "slack", "must be >= 0")
        _require(self.encoder_lr > 0, c, "encoder_lr", "must be > 0")
        _require(self.intrinsic_weight >= 0, c, "intrinsic_weight", "must be >= 0")
        _require(self.sigma > 0, c, "sigma", "must be > 0")
        _require(self.smooth_l1_beta > 0, c, "smooth_l1_beta", "must be > 0")
        _require(self.lambda_init > 0, c, "lambda_init", "must be > 0 (it is log-parameterised)")
        _require(self.encoder_epochs > 0, c, "encoder_epochs", "must be > 0")
        _require(self.encoder_mini_batches > 0, c, "encoder_mini_batches", "must be > 0")


@dataclass(frozen=True)
class PPOConfig:
    """rsl-rl PPO, with the paper's table as defaults."""

    actor_hidden: tuple[int, ...] = opt((512, 256, 128), "actor MLP hidden sizes (ELU)")
    critic_hidden: tuple[int, ...] = opt((512, 256, 128), "critic MLP hidden sizes (ELU)")
    init_noise_std: float = opt(1.0, "initial action noise std")
    obs_normalization: bool = opt(
        True, "running mean/std normalisation of the actor and critic inputs (z is raw, up to the skill radius)"
    )
    clip_param: float = opt(0.2, "PPO ratio clip")
    use_clipped_value_loss: bool = opt(True, "clip the value loss (value clip = clip_param)")
    # The paper's table names skrl's PPO keys (entropy/value loss scale, KL threshold, rollouts, mini-batches):
    # its 0.1 is skrl's entropy_loss_scale, on the entropy averaged over the action dims, where rsl-rl sums them.
    entropy_coef: float = opt(
        0.1 / NUM_JOINTS,
        "entropy bonus on the entropy summed over the action dims (rsl-rl's); the default is the paper's 0.1, "
        f"which is skrl's entropy_loss_scale on their mean, over the {NUM_JOINTS} actions",
    )
    value_loss_coef: float = opt(1.0, "value loss scale")
    learning_rate: float = opt(1e-3, "initial Adam learning rate")
    schedule: Literal["adaptive", "fixed"] = opt("adaptive", "learning-rate schedule")
    desired_kl: float = opt(8e-3, "KL target of the adaptive schedule")
    gamma: float = opt(0.99, "discount")
    lam: float = opt(0.95, "GAE λ")
    num_steps_per_env: int = opt(24, "rollout length per env per iteration")
    num_learning_epochs: int = opt(15, "PPO epochs per iteration")
    num_mini_batches: int = opt(4, "PPO mini-batches per epoch")
    max_grad_norm: float = opt(1.0, "gradient clip")
    fast_update: bool = opt(
        True,
        "PPO and encoder updates without host syncs in the epoch loop; on CUDA each mini-batch step replays as a "
        "CUDA graph and the encoder update runs on a second stream beside the PPO update (same maths; multi-GPU "
        "uses the stock path)",
    )
    tf32_updates: bool = opt(
        True,
        "TF32 tensor-core matmuls in the PPO and encoder updates (CUDA: inputs rounded to a 10-bit mantissa, "
        "accumulated in FP32), as the Orbit/Isaac Lab rsl-rl training scripts the paper's setup comes from "
        "set for the whole process; off: rsl-rl's own FP32; collection stays FP32 either way",
    )

    def __post_init__(self) -> None:
        _check_fields(self)
        c = "PPOConfig"
        _require(self.num_steps_per_env > 0, c, "num_steps_per_env", "must be > 0")
        _require(self.num_learning_epochs > 0, c, "num_learning_epochs", "must be > 0")
        _require(self.num_mini_batches > 0, c, "num_mini_batches", "must be > 0")
        _require(0 < self.gamma <= 1, c, "gamma", "must be in (0, 1]")
        _require(0 <= self.lam <= 1, c, "lam", f"must be in [0, 1], got {self.lam}")
        for name in ("actor_hidden", "critic_hidden"):
            sizes = getattr(self, name)
            _require(bool(sizes) and all(h > 0 for h in sizes), c, name, f"one or more sizes, each > 0, got {list(sizes)}")
        for name in ("init_noise_std", "clip_param", "learning_rate", "desired_kl", "max_grad_norm"):
            _require(getattr(self, name) > 0, c, name, f"must be > 0, got {getattr(self, name)}")
        for name in ("entropy_coef", "value_loss_coef"):
            _require(getattr(self, name) >= 0, c, name, f"must be >= 0, got {getattr(self, name)}")


@dataclass(frozen=True)
class TrainConfig:
    """One training run."""

    variant: Variant = opt(
        "full", "the paper's ablation: which extrinsic terms and terminations are on"
    )
    iterations: int = opt(
        4167, "PPO iterations; the default is the paper's '100k environmental steps' read as steps per world: "
              "100k / 24 steps per iteration")
    device: str = opt("auto", "cuda:N, cpu, or auto (CUDA when present, else a small CPU run)")
    run_dir: str = opt("", "run directory; empty = runs/<method>-<time>")
    save_interval: int = opt(100, "checkpoint every this many iterations")
    max_minutes: float = opt(
        0.0, "stop after the first iteration that ends past this many minutes of wall time, with a checkpoint; "
             "0 = no limit (a chunk of a run that is resumed later)"
    )
    keep_checkpoints: int = opt(0, "keep only the newest this many checkpoints (model_<k>.pt) of the run; 0 = all")
    seed: int = opt(0, "seed of torch, the skill sampler and the reset randomisation")
    video_interval: int = opt(0, "every this many iterations, a clip of the policy in worlds of its own, into "
                                 "<run>/videos and TensorBoard (needs the viewer extra and EGL); 0 = none")
    video_length: int = opt(250, "policy steps of each --video-interval clip")
    video_envs: int = opt(4, "worlds of each --video-interval clip, each with its own skill")
    init_from: str = opt(
        "", "start a new run from this checkpoint's policy, critic, φ and λ (not its optimisers, iteration or random "
            "streams), e.g. a second stage with other PPO settings, which --resume refuses; empty = from scratch")
    init_from_std: float = opt(
        0.0, "with --init-from: the action noise std that the policy starts from, in place of the checkpoint's (a "
             "second stage that narrows a wide policy at once rather than over its iterations); 0 = the checkpoint's")
    random_episode_start: bool = opt(
        True, "start the worlds at random points of their first episode, so resets spread over time "
              "(rsl-rl's init_at_random_ep_len); not on a resume that restores the env's episodes"
    )
    overrides: tuple[str, ...] = field(default=(), metadata={
        "help": "the fields of the variant's preset that the run sets otherwise (dotted paths), so that the variant's "
                "name stays true; written by the resolution (csd.config.resolve), not a flag",
        "flag": False})
    env: EnvConfig = field(default_factory=EnvConfig)
    skill: SkillConfig = field(default_factory=SkillConfig)
    objective: ObjectiveConfig = field(default_factory=ObjectiveConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)

    def __post_init__(self) -> None:
        _check_fields(self)
        c = "TrainConfig"
        _require(self.iterations >= 0, c, "iterations", "must be >= 0")
        _require(self.save_interval > 0, c, "save_interval", "must be > 0")
        _require(self.max_minutes >= 0, c, "max_minutes", f"must be >= 0, got {self.max_minutes}")
        _require(self.keep_checkpoints >= 0, c, "keep_checkpoints", f"must be >= 0, got {self.keep_checkpoints}")
        _require(self.video_interval >= 0, c, "video_interval", f"must be >= 0, got {self.video_interval}")
        _require(self.init_from_std >= 0, c, "init_from_std", f"must be >= 0, got {self.init_from_std}")
        _require(not self.init_from_std or self.init_from, c, "init_from_std", "needs --init-from, the checkpoint "
                 "whose policy it sets; a run from scratch starts from --init-noise-std")
        for name in ("video_length", "video_envs"):
            _require(getattr(self, name) > 0, c, name, f"must be > 0, got {getattr(self, name)}")
        paths = {".".join(path) for path, _, _ in leaves(TrainConfig)}
        for path in self.overrides:
            _require(path in paths, c, "overrides", f"{path!r} is not a field of TrainConfig")
