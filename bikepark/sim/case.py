"""One closed-loop experiment: a plant configuration plus a controller configuration.

A :class:`Case` holds the start ``(x0, y0, theta0, v0)``, the controller
(:mod:`bikepark.controllers`), the plant (:class:`bikepark.plant.Plant`), how the
controller senses the car (:class:`Sensing`), the target pose, the horizon, the output
step and what "parked" means (:class:`ParkTolerance`). Every field is validated at
construction with a :class:`~bikepark.errors.ParameterError` that names it.

Which closed loop a case runs (:attr:`Case.loop`):

``"normalized"``
    The paper's setting: the paper's law, the ideal plant with the law's own wheelbase,
    continuous control without noise. Integrated in ``(ln rho, bar_delta, bar_z,
    bar_v)`` (``docs/numerics.md``, trap 4), where Theorem 1 applies, so the case gets
    Theorem 1's columns.
``"cartesian"``
    Everything else: the Cartesian plant with its actuator chain and the controller in
    the loop, under continuous or sampled-data control (``docs/realism.md``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..controllers import ControllerParams, controller_type
from ..controllers.polar_bicycle import PAPER_GAINS  # noqa: F401 (re-exported)
from ..errors import ParameterError, check_finite
from ..params import Parameter, ParameterSet
from ..plant import Plant, bicycle
from ..plant.body import Body
from ..plant.scene import Rectangle, Scene, Slot, slot_scene

LOOP_NORMALIZED = "normalized"
LOOP_CARTESIAN = "cartesian"

#: Where a Cartesian-loop case stops as ``diverged``: ``|v| > DIVERGED_SPEED`` or
#: ``rho > DIVERGED_RANGE_FACTOR rho0 + DIVERGED_RANGE_OFFSET`` [m/s, -, m].
DIVERGED_SPEED = 50.0
DIVERGED_RANGE_FACTOR = 10.0
DIVERGED_RANGE_OFFSET = 100.0
#: Cap on the steps (accepted and rejected) of one case, in both engines (the scipy engine
#: counts ``MAX_STEPS * 12`` right-hand-side evaluations, DOP853's per step): a case that
#: needs more fails with the cap named, instead of running for hours
#: (``docs/numerics.md``, "edges of the state space").
MAX_STEPS = 200_000

#: Commands still in flight at most (``delay / sample_time``), which bounds the memory
#: of the dead-time queue.
MAX_PENDING_COMMANDS = 4096

#: Noise channels of :class:`Sensing`, in the order of ``Sensing.noise``.
NOISE_CHANNELS = ("x", "y", "theta", "v")

#: How the controller senses the car: the sample time and the seed of :class:`Sensing`
#: (the keys of a spec's ``sensing`` section beside ``noise``).
SAMPLE_TIME = Parameter("sample_time", "s", "zero-order-hold period Ts; none: continuous "
                        "control", nullable=True, greater_than=0.0)
SEED = Parameter("seed", "-", "seed of the noise; with the case's id it gives the case its "
                 "own stream", default=0, at_least=0, less_than=2**63, kind="int")
#: The standard deviations of the measurement noise, one per channel of
#: :data:`NOISE_CHANNELS` (the keys of a spec's ``sensing.noise``).
NOISE_PARAMETERS = tuple(
    Parameter(channel, unit, f"standard deviation of the measurement noise on {channel} "
              "(needs sample_time)", default=0.0, at_least=0.0, angle=channel == "theta",
              label="noise std")
    for channel, unit in zip(NOISE_CHANNELS, ("m", "m", "rad", "m/s"), strict=True))


@dataclass(frozen=True)
class Sensing:
    """How the controller sees the car.

    Parameters
    ----------
    sample_time : float or None
        Zero-order-hold period Ts [s] > 0; None: continuous control.
    noise : tuple of float
        Standard deviations of the measurement noise on ``x``, ``y`` [m], ``theta``
        [rad] and ``v`` [m/s], each >= 0 (needs ``sample_time``; :data:`NOISE_PARAMETERS`).
    seed : int
        Seed of the noise [-], in ``[0, 2**63)``; with the case's id it gives the case
        its own stream.
    """

    sample_time: float | None = None
    noise: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    seed: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "sample_time", SAMPLE_TIME.check(self.sample_time))
        noise = tuple(self.noise)
        if len(noise) != len(NOISE_CHANNELS):
            raise ParameterError("noise", noise, f"expected {len(NOISE_CHANNELS)} values "
                                 f"({', '.join(NOISE_CHANNELS)}), received {len(noise)}")
        object.__setattr__(self, "noise", tuple(
            p.check(value, "noise.") for p, value in zip(NOISE_PARAMETERS, noise, strict=True)))
        object.__setattr__(self, "seed", SEED.check(self.seed))
        if self.noisy and self.sample_time is None:
            raise ParameterError("noise", self.noise, "measurement noise needs sampled "
                                 "control (sensing.sample_time)")

    @property
    def sampled(self) -> bool:
        return self.sample_time is not None

    @property
    def noisy(self) -> bool:
        return any(s > 0 for s in self.noise)

    def canonical(self) -> dict:
        return {"sample_time": self.sample_time,
                "noise": dict(zip(NOISE_CHANNELS, self.noise, strict=True)),
                "seed": self.seed}


#: What "parked" means: the fields of :class:`ParkTolerance` (a spec's
#: ``park_tolerance`` keys).
PARK_TOLERANCE_PARAMETERS = (
    Parameter("rho", "m", "distance to the target position", default=0.01,
              greater_than=0.0),
    Parameter("theta", "rad", "heading error |wrap(theta - theta*)|",
              default=math.radians(1.0), greater_than=0.0, angle=True),
    Parameter("v", "m/s", "speed", default=0.01, greater_than=0.0),
)


@dataclass(frozen=True)
class ParkTolerance(ParameterSet):
    """What "parked" means: within ``rho`` of the target position, ``theta`` of its
    heading and ``v`` of rest, from ``t_park`` to the end."""

    PARAMETERS = PARK_TOLERANCE_PARAMETERS
    ERROR_PREFIX = "park_tolerance."


#: The default :class:`ParkTolerance`: 1 cm, 1 degree, 1 cm/s.
DEFAULT_PARK_TOLERANCE = ParkTolerance()


@dataclass(frozen=True)
class Case:
    """One closed-loop experiment.

    Parameters
    ----------
    x0, y0, theta0, v0 : float
        The start: position [m], heading [rad] and velocity [m/s].
    controller : ControllerParams
        The controller and its parameters (its own wheelbase among them).
    plant : Plant, optional
        The car; default the ideal plant with the controller's wheelbase.
    target : tuple of float
        ``(x*, y*, theta*)`` [m, m, rad].
    horizon : float
        Horizon T [s], > 0 and a multiple of ``dt``.
    dt : float
        Output step [s], ``0 < dt <= T``.
    sensing : Sensing
        Continuous (default) or sampled control, and measurement noise.
    park_tolerance : ParkTolerance
        What "parked" means.
    body : Body, optional
        The car's body (eq. body_rectangle); needed by a scene.
    slot : Slot, optional
        A parallel-parking slot around the target (eq. scene_slot).
    obstacles : tuple of Rectangle
        Extra obstacles (world frame).
    """

    x0: float
    y0: float
    theta0: float
    v0: float
    controller: ControllerParams
    plant: Plant | None = None
    target: tuple[float, float, float] = (0.0, 0.0, 0.0)
    horizon: float = 20.0
    dt: float = 0.01
    sensing: Sensing = field(default_factory=Sensing)
    park_tolerance: ParkTolerance = DEFAULT_PARK_TOLERANCE
    n_samples: int = field(init=False, repr=False, compare=False)
    body: Body | None = None
    slot: Slot | None = None
    obstacles: tuple[Rectangle, ...] = ()

    def __post_init__(self) -> None:
        for name in ("x0", "y0", "theta0", "v0"):
            object.__setattr__(self, name, check_finite(name, getattr(self, name)) + 0.0)
        if not isinstance(self.controller, ControllerParams):
            raise ParameterError("controller", self.controller,
                                 "must be a controller's parameters (bikepark.controllers)")
        if self.plant is None:
            object.__setattr__(self, "plant", Plant(self.controller.wheelbase))
        if not isinstance(self.plant, Plant):
            raise ParameterError("plant", self.plant, "must be a bikepark.plant.Plant")
        if not isinstance(self.sensing, Sensing):
            raise ParameterError("sensing", self.sensing, "must be a bikepark.sim.Sensing")
        if not isinstance(self.park_tolerance, ParkTolerance):
            raise ParameterError("park_tolerance", self.park_tolerance,
                                 "must be a bikepark.sim.ParkTolerance")
        if len(self.target) != 3:
            raise ParameterError(
                "target", self.target,
                f"expected 3 values (x, y, theta), received {len(self.target)}",
            )
        target = tuple(
            check_finite(f"target.{k}", v) + 0.0
            for k, v in zip(("x", "y", "theta"), self.target, strict=True)
        )
        object.__setattr__(self, "target", target)
        horizon = check_finite("horizon", self.horizon)
        dt = check_finite("dt", self.dt)
        if not horizon > 0:
            raise ParameterError("horizon", horizon, "horizon T > 0")
        if not dt > 0:
            raise ParameterError("dt", dt, "dt > 0")
        if dt > horizon:
            raise ParameterError("dt", dt, f"dt <= horizon ({horizon})")
        steps = round(horizon / dt)
        if abs(steps * dt - horizon) > 1e-9 * horizon:
            raise ParameterError("dt", dt, f"horizon ({horizon}) must be a multiple of dt")
        object.__setattr__(self, "horizon", horizon)
        object.__setattr__(self, "dt", dt)
        object.__setattr__(self, "n_samples", steps + 1)
        self._check_scene()
        self._check_loop()

    def _check_scene(self) -> None:
        """The body, the slot and the obstacles: their types, and a body under a scene."""
        if self.body is not None and not isinstance(self.body, Body):
            raise ParameterError("body", self.body, "must be a bikepark.plant.body.Body")
        if self.slot is not None and not isinstance(self.slot, Slot):
            raise ParameterError("slot", self.slot, "must be a bikepark.plant.scene.Slot")
        obstacles = tuple(self.obstacles)
        for ob in obstacles:
            if not isinstance(ob, Rectangle):
                raise ParameterError("obstacles", ob, "rectangles "
                                     "(bikepark.plant.scene.Rectangle)")
        object.__setattr__(self, "obstacles", obstacles)
        if self.body is None and (self.slot is not None or obstacles):
            raise ParameterError("body", None, "a scene (a slot or obstacles) needs the "
                                 "car's body (plant.body: length, width, rear_overhang)")

    def _check_loop(self) -> None:
        """Refuse combinations that cannot be integrated faithfully."""
        plant, sensing = self.plant, self.sensing
        if sensing.sampled:
            if sensing.sample_time > self.horizon:
                raise ParameterError("sample_time", sensing.sample_time,
                                     f"sample_time <= horizon ({self.horizon})")
            pending = plant.delay / sensing.sample_time
            if pending > MAX_PENDING_COMMANDS:
                raise ParameterError("delay", plant.delay,
                                     f"delay / sample_time <= {MAX_PENDING_COMMANDS} "
                                     "(commands in flight)")
            return
        if plant.delay > 0:
            raise ParameterError("delay", plant.delay, "a dead time needs sampled control "
                                 "(sensing.sample_time): continuous control with delay is a "
                                 "delay differential equation, which bikepark does not solve")
        for name, lag in (("steer", plant.steer_lag), ("accel", plant.accel_lag)):
            if getattr(plant, f"{name}_rate_limit") is not None and lag == 0.0:
                raise ParameterError(
                    f"{name}_rate_limit", getattr(plant, f"{name}_rate_limit"),
                    f"a rate limit under continuous control needs a lag ({name}_lag > 0) or "
                    "sampled control (sensing.sample_time): without either the applied input "
                    "would chatter on the limit")

    @property
    def times(self) -> np.ndarray:
        """Output times ``0, dt, ..., T`` [s]."""
        return np.arange(self.n_samples) * self.dt

    @property
    def loop(self) -> str:
        """:data:`LOOP_NORMALIZED` or :data:`LOOP_CARTESIAN` (see the module docstring)."""
        has_normalized = controller_type(self.controller).normalized
        ideal = (self.plant.ideal and self.plant.wheelbase == self.controller.wheelbase
                 and not self.sensing.sampled)
        return LOOP_NORMALIZED if (has_normalized and ideal) else LOOP_CARTESIAN

    @property
    def scene(self) -> Scene | None:
        """The obstacles and the curb around the target (eq. scene_slot), in the world
        frame; None without a slot and obstacles."""
        if self.slot is not None:
            return slot_scene(self.body, self.target, self.slot, self.obstacles)
        if self.obstacles:
            return Scene(self.obstacles)
        return None

    @property
    def lam(self) -> float | None:
        """The guaranteed rate of the controller's CLF [1/s] where it applies (a type that
        declares one, on the normalized loop: Theorem 1), else None."""
        if self.loop != LOOP_NORMALIZED:
            return None
        return controller_type(self.controller).lam(self.controller)

    def canonical(self) -> dict:
        """Every parameter of the case by name: what ``case_id`` hashes (the body and
        the scene only where there are, so the ids of cases without them stay)."""
        out = {
            "initial": {"x": self.x0, "y": self.y0, "theta": self.theta0, "v": self.v0},
            "controller": self.controller.canonical(),
            "plant": self.plant.canonical(),
            "sensing": self.sensing.canonical(),
            "target": {"x": self.target[0], "y": self.target[1], "theta": self.target[2]},
            "horizon": self.horizon, "dt": self.dt,
            "park_tolerance": self.park_tolerance.canonical(),
        }
        if self.body is not None:
            out["body"] = self.body.canonical()
        scene = {}
        if self.slot is not None:
            scene["slot"] = self.slot.canonical()
        for k, ob in enumerate(self.obstacles):
            scene[f"obstacle{k}"] = ob.canonical()
        if scene:
            out["scene"] = scene
        return out


@dataclass(frozen=True)
class InitialState:
    """A case's initial condition in polar and range-normalized coordinates.

    ``parked`` is true for a car on the target, aligned and at rest; the
    normalized coordinates are then undefined (NaN) and the car stays put.
    ``theta_shift`` is the multiple of 2 pi to subtract from
    ``delta - gamma + theta*`` so that the output theta starts at ``theta0``.
    """

    rho: float
    delta: float
    gamma: float
    v: float
    bar_delta: float
    bar_z: float
    bar_v: float
    parked: bool
    theta_shift: float


def excluded_message(case: Case) -> str:
    """Why ``case`` starts on the excluded set (the message of :class:`ExcludedSetError`)."""
    return ("initial condition on the excluded set {rho = 0}: the car is on the target "
            f"(x0={case.x0}, y0={case.y0}) but not aligned and at rest "
            f"(theta0={case.theta0}, theta*={case.target[2]}, v0={case.v0}); the law is "
            "undefined there")


def initial_state(case: Case) -> InitialState:
    """Polar and range-normalized (a type with the normalized loop: its ``k1, k2``) initial
    state.

    Raises
    ------
    ExcludedSetError
        If ``rho0 = 0`` and the car is not aligned and at rest.
    """
    from ..controllers.polar_bicycle import polar_to_normalized
    from ..errors import ExcludedSetError

    kind, *polar = bicycle.initial_polar(case.x0, case.y0, case.theta0, case.v0, case.target)
    rho, delta, gamma, theta_shift = (float(c) for c in polar)
    if kind == bicycle.KIND_PARKED:
        nan = float("nan")
        return InitialState(0.0, 0.0, 0.0, 0.0, nan, nan, nan, True, theta_shift)
    if kind == bicycle.KIND_EXCLUDED:
        raise ExcludedSetError(excluded_message(case))
    if controller_type(case.controller).normalized:
        k1, k2 = case.controller.k1, case.controller.k2
        _, bd, bz, bv = polar_to_normalized(rho, delta, gamma, case.v0, k1, k2)
    else:
        bd = bz = bv = float("nan")
    return InitialState(rho, delta, gamma, case.v0, float(bd), float(bz), float(bv), False,
                        theta_shift)


def paper_cases(horizon: float = 20.0, dt: float = 0.01) -> dict[str, Case]:
    """The paper's parallel-parking benchmark (Sec. V): four cases, L = 4.5 m.

    Forward: ``v0 = 0``, gains 0.6, 1.4, 1, 2. Reverse: ``v0 = -1.6``, gains
    1.2, 1.5, 0.4, 0.8. Each from ``x0 = 0, y0 = +1`` and ``-1``, ``theta0 = 0``.
    """
    from ..controllers import PolarBicycle
    cases = {}
    for label, v0 in (("forward", 0.0), ("reverse", -1.6)):
        gains = PAPER_GAINS[label]
        for y0 in (1.0, -1.0):
            cases[f"{label} y0={y0:+g}"] = Case(0.0, y0, 0.0, v0, PolarBicycle(*gains, 4.5),
                                                 target=(0.0, 0.0, 0.0), horizon=horizon,
                                                 dt=dt)
    return cases


def controller_parameters(case: Case) -> tuple[np.ndarray, float]:
    """``(p, seconds)``: the controller's ``p`` for this case and the wall time its
    planning took (0 for a controller that does not plan;
    :meth:`bikepark.controllers.ControllerType.case_parameters`)."""
    return controller_type(case.controller).case_parameters(
        case.controller, (case.x0, case.y0, case.theta0, case.v0), case.target, case.plant,
        scene=case.scene, body=case.body)


def noise_key(case: Case) -> int:
    """A case's default noise stream: 63 bits of the SHA-256 of its canonical form
    (the runner passes the case id instead, so equal cases of two groups differ)."""
    import hashlib
    import json

    text = json.dumps(case.canonical(), sort_keys=True, separators=(",", ":"))
    return int(hashlib.sha256(text.encode()).hexdigest()[:15], 16)


def measurement_noise(case: Case, key: int) -> np.ndarray:
    """The measurement noise of a sampled case, ``std * N(0, 1)`` per control sample and
    channel ``x, y, theta, v``: shape (n_control_samples, 4). Seeded by
    ``(sensing.seed, key)``, so it depends on neither the worker nor the chunk."""
    n_control = control_samples(case)
    rng = np.random.default_rng(np.random.SeedSequence([case.sensing.seed, key]))
    return rng.standard_normal((n_control, 4)) * np.asarray(case.sensing.noise)


def control_samples(case: Case) -> int:
    """Sampling instants ``k Ts <= T`` of a sampled case (0 under continuous control)."""
    ts = case.sensing.sample_time
    if ts is None:
        return 0
    return int(math.floor(case.horizon / ts * (1.0 + 1e-12))) + 1
