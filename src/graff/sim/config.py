"""Configuration of the grasping environment: observation streams, reward terms, noise.

Every option of ``gym.make("graff/Grasp-v0", **kwargs)`` is a field here; unknown or
out-of-range values raise :class:`ConfigError` with a one-line message saying what is
allowed.
"""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import asdict, dataclass, field, fields, is_dataclass

from graff.objects.asset import AssetError, ObjectAsset, check_yaw_range
from graff.sim.task import HELD_RULES

PRIORS = ("graff", "com", "none")
"""Which prior guides the policy: affordances (GRAFF), object centre of mass, or nothing."""

OBS_STREAMS = ("image", "proprio", "distances", "targets")
"""Observation streams; the paper's are ``image``, ``proprio`` and ``distances``. ``targets``
(the actuators' position targets) is an addition, off unless named: in ``delta`` mode the
targets are state the other streams do not show (how hard the fingers squeeze)."""
STATE_OBS = ("proprio", "distances")
"""The state-only streams: the env's default, and what the CPU presets train on."""
AFFORDANCE_SOURCES = ("ground_truth", "predicted", "oracle_mask", "surface")
MASK_SOURCES = ("predicted", "oracle_mask")
"""Sources that render the first egocentric frame and back-project a mask of it (Stage I's
layer builds them: :mod:`graff.affordance.source`)."""
REWARD_POINTS = ("observed", "ground_truth")
"""Which points ``R_aff`` (the Chamfer term) measures the hand against: ``observed``, the
affordance points the policy is given (the default: one set for both); ``ground_truth``,
the object's whole true region whatever the policy observes (a privileged training reward,
for training on predicted or oracle-mask points, which show one side of the region)."""
ACTION_MODES = ("delta", "absolute")
"""``delta``: each action moves the actuators' position targets by up to ``action_delta`` of
their control range per step (the paper's "delta angles"); ``absolute``: each action is the
target itself, mapped linearly onto the control range (the authors' released code)."""
PHYSICS = ("fast", "paper")
"""``fast``: elliptic friction cones with a high impedance ratio and no noslip solver;
``paper``: Adroit's own solver settings (pyramidal cones, 20 noslip iterations)."""


class ConfigError(ValueError):
    """An environment option is unknown or out of range."""


def check_choice(
    name: str, value: object, allowed: Collection[str], error: type[ValueError] = ConfigError
) -> None:
    """Raise ``error("unknown NAME VALUE; allowed: ...")`` unless ``value`` is in ``allowed``."""
    if value not in allowed:
        raise error(f"unknown {name} {value!r}; allowed: {', '.join(allowed)}")


@dataclass(frozen=True)
class RewardScales:
    """Scales of the named reward terms (the paper's alpha and beta are both 1)."""

    success: float = 1.0
    affordance: float = 1.0
    com: float = 1.0


NOISE_CONDITIONS = ("paper", "tracking")
"""Named noise conditions (``EnvConfig(noise=NAME)``): the paper's whole noisy condition, or
its tracking failures alone (points freeze; no Gaussian noise)."""


@dataclass(frozen=True)
class NoiseConfig:
    """Sensing and actuation noise (all off by default; the paper's noisy condition is ``on``)."""

    proprio_std: float = 0.0
    points_std: float = 0.0
    action_std: float = 0.0
    pixel_amplitude: float = 0.0
    tracking_failure_rate: float = 0.0
    """Probability per step that tracking starts failing (points freeze)."""
    tracking_failure_steps: int = 20

    @classmethod
    def paper(cls) -> NoiseConfig:
        """The paper's noisy condition (Sec. IV): std 0.01, pixels ±5, 20-step freezes."""
        return cls(
            proprio_std=0.01,
            points_std=0.01,
            action_std=0.01,
            pixel_amplitude=5.0,
            tracking_failure_rate=0.02,
            tracking_failure_steps=20,
        )

    @classmethod
    def named(cls, name: str) -> NoiseConfig:
        """The noise condition ``name``, one of :data:`NOISE_CONDITIONS`."""
        check_choice("noise condition", name, NOISE_CONDITIONS)
        paper = cls.paper()
        if name == "tracking":
            return cls(
                tracking_failure_rate=paper.tracking_failure_rate,
                tracking_failure_steps=paper.tracking_failure_steps,
            )
        return paper


@dataclass(frozen=True)
class EnvConfig:
    """All options of the grasping environment.

    Attributes:
        object: object name (built-in, ``contactdb:NAME``, exported folder or mesh path),
            or a list of them (each episode samples one).
        obs: observation streams, a subset of :data:`OBS_STREAMS`.
        prior: ``"graff"`` (affordance inputs and reward), ``"com"`` or ``"none"``.
        affordance_source: ``"ground_truth"``, ``"predicted"`` (needs ``affordance_checkpoint``),
            ``"oracle_mask"`` (the true mask of the first frame in place of Stage I's) or
            ``"surface"`` (points spread over the whole object: no affordance knowledge,
            for objects without a contact map).
        reward_points: what ``R_aff`` measures the hand against (see :data:`REWARD_POINTS`).
        held_rule: what "held" means at a step, for the success reward, episode success and
            the stability test (:data:`graff.sim.task.HELD_RULES`: ``grip``, graff's, or
            ``contact``, the authors' code's).
        yaw_range_deg: (low, high) yaw range in degrees for reset, overriding each object's
            own range (``None``: the object's, which turns its functional part to the hand).
        action_mode: ``"delta"`` or ``"absolute"`` (see :data:`ACTION_MODES`).
        action_delta: in ``delta`` mode, the largest target change per step, as a fraction
            of each actuator's control range.
        physics: solver settings, ``"fast"`` or ``"paper"`` (see :data:`PHYSICS`).
        image_size: (height, width) of the egocentric image.
        num_hand_points: M, fixed at 10 by the hand (5 tips, 4 proximal phalanges, palm).
        num_affordance_points: N, points sampled from the affordance region.
        distance_threshold: the prior reward is zero within this distance (m).
        lift_height: the object counts as lifted this far above its rest height (m).
    """

    object: str | ObjectAsset | tuple[str | ObjectAsset, ...] = "mug"
    obs: tuple[str, ...] = STATE_OBS
    prior: str = "graff"
    affordance_source: str = "ground_truth"
    affordance_checkpoint: str | None = None
    reward_points: str = "observed"
    held_rule: str = "grip"
    contactdb_root: str | None = None
    mass: float | None = None
    scale: float | None = None
    yaw_range_deg: tuple[float, float] | None = None
    action_mode: str = "delta"
    action_delta: float = 0.03
    physics: str = "fast"
    image_size: tuple[int, int] = (128, 128)
    frame_skip: int = 5
    timestep: float = 0.002
    num_hand_points: int = 10
    num_affordance_points: int = 20
    distance_threshold: float = 0.05
    lift_height: float = 0.01
    reward: RewardScales = field(default_factory=RewardScales)
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    fast_render: bool = True

    def __post_init__(self) -> None:
        obs = (self.obs,) if isinstance(self.obs, str) else tuple(self.obs)
        object.__setattr__(self, "obs", obs)
        if isinstance(self.object, list):
            object.__setattr__(self, "object", tuple(self.object))
        if isinstance(self.reward, dict):
            object.__setattr__(self, "reward", _from_dict(RewardScales, self.reward, "reward"))
        if isinstance(self.noise, dict):
            object.__setattr__(self, "noise", _from_dict(NoiseConfig, self.noise, "noise"))
        elif self.noise is True:
            object.__setattr__(self, "noise", NoiseConfig.paper())
        elif isinstance(self.noise, str):
            object.__setattr__(self, "noise", NoiseConfig.named(self.noise))
        elif self.noise is None or self.noise is False:
            object.__setattr__(self, "noise", NoiseConfig())
        object.__setattr__(self, "image_size", tuple(self.image_size))
        if self.yaw_range_deg is not None:
            object.__setattr__(self, "yaw_range_deg", tuple(self.yaw_range_deg))
        self.validate()

    def validate(self) -> None:
        check_choice("prior", self.prior, PRIORS)
        bad = [s for s in self.obs if s not in OBS_STREAMS]
        if bad or not self.obs or len(set(self.obs)) != len(self.obs):
            raise ConfigError(f"obs must be distinct streams from {OBS_STREAMS}, got {self.obs!r}")
        check_choice("affordance_source", self.affordance_source, AFFORDANCE_SOURCES)
        if self.affordance_source == "predicted" and not self.affordance_checkpoint:
            raise ConfigError("affordance_source='predicted' needs affordance_checkpoint=PATH")
        check_choice("held_rule", self.held_rule, HELD_RULES)
        check_choice("reward_points", self.reward_points, REWARD_POINTS)
        if self.reward_points == "ground_truth" and self.prior != "graff":
            raise ConfigError(
                f"reward_points='ground_truth' sets the affordance reward, which prior="
                f"{self.prior!r} does not have (only 'graff')"
            )
        if not self.object:
            raise ConfigError("object must name at least one object")
        if self.mass is not None and not self.mass > 0:
            raise ConfigError(f"mass must be > 0 kg, got {self.mass}")
        if self.scale is not None and not self.scale > 0:
            raise ConfigError(f"scale must be > 0, got {self.scale}")
        height, width = self.image_size
        if not (16 <= height <= 2048 and 16 <= width <= 2048):
            raise ConfigError(f"image_size must be within 16..2048 pixels, got {self.image_size}")
        if self.yaw_range_deg is not None:
            try:
                check_yaw_range(self.yaw_range_deg)
            except AssetError as err:
                raise ConfigError(str(err)) from None
        check_choice("action_mode", self.action_mode, ACTION_MODES)
        if not 0 < self.action_delta <= 1:
            raise ConfigError(f"action_delta must be in (0, 1], got {self.action_delta}")
        check_choice("physics", self.physics, PHYSICS)
        positive_ints = {
            "frame_skip": self.frame_skip,
            "num_affordance_points": self.num_affordance_points,
        }
        for name, value in positive_ints.items():
            if not (isinstance(value, int) and value > 0):
                raise ConfigError(f"{name} must be a positive integer, got {value!r}")
        if self.num_hand_points != 10:
            raise ConfigError("num_hand_points is fixed at 10 (5 tips, 4 proximal phalanges, palm)")
        if not self.timestep > 0:
            raise ConfigError(f"timestep must be > 0 s, got {self.timestep}")
        if self.distance_threshold < 0 or self.lift_height < 0:
            raise ConfigError("distance_threshold and lift_height must be >= 0")

    @property
    def objects(self) -> tuple[str | ObjectAsset, ...]:
        if isinstance(self.object, (list, tuple)):
            return tuple(self.object)
        return (self.object,)

    @property
    def uses_affordances(self) -> bool:
        return self.prior == "graff"

    def to_dict(self) -> dict:
        """JSON-friendly dict (objects given as assets are recorded by name)."""
        names = [o.name if isinstance(o, ObjectAsset) else str(o) for o in self.objects]
        values = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "object"}
        plain = {
            k: asdict(v) if is_dataclass(v) and not isinstance(v, type) else v
            for k, v in values.items()
        }
        return {"object": names, **plain}

    @classmethod
    def from_kwargs(cls, **kwargs) -> EnvConfig:
        """Build from ``gym.make`` keyword arguments, rejecting unknown ones."""
        return _from_dict(cls, kwargs, "graff/Grasp-v0")


def reset_yaw_range(
    asset: ObjectAsset, override: tuple[float, float] | None = None
) -> tuple[float, float]:
    """The yaw range (degrees) an episode of ``asset`` starts in: the ``yaw_range_deg``
    override when given, the object's own range otherwise."""
    low, high = override or asset.yaw_range_deg
    return (float(low), float(high))


def _from_dict(cls, values: dict, what: str):
    allowed = {f.name for f in fields(cls)}
    unknown = sorted(set(values) - allowed)
    if unknown:
        raise ConfigError(
            f"unknown {what} option(s) {unknown}; allowed: {', '.join(sorted(allowed))}"
        )
    return cls(**values)
