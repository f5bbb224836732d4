"""The servo's LeafSystems, one per piece of the method: thin shells around the cores.

Each system has one periodic update at the camera period T (offset 0) and outputs, for
frame k, the value its update latches at k T, computed from its state and this frame's
inputs (direct feedthrough), so that within a frame the order is the dataflow alone:

```
color_image -> FeatureExtractor -> features s_k, valid, visible_fraction
s_k, s* -> ServoSupervisor.error e_k, .directive (EstimatorDirective: skip / inflate)
s_k, directive -> JacobianEstimator -> jacobian J_k         (its dr input: for the update)
J_k, r_k-1 -> ServoSupervisor.motion (MotionRequest: mode, scripted dr), .active
J_k, e_k, active -> GainAdapter -> gain lambda_k
J_k, e_k, lambda_k, motion -> ShapeController -> dr_k; command r_k-1 (from state only)
```

Numeric state is discrete state and every output declares its real dependencies, so a
system can be tested alone with ``FixValue`` and ``EvalUniquePeriodicDiscreteUpdate`` and
logged with Drake's loggers (at publish_period T: a logger without a period evaluates its
port at every plant step, and a perception output then re-runs perception each time). A
log at k T records frame k.

Each constructor takes the cores' small settings objects (never a Scenario: the scenario is
mapped onto them by ``servo.loop.ServoSystems.from_scenario``, through config.build).
A system's numbers are Drake numeric Parameters (``system.settings``, a NumericSettings:
``settings.set(context, lambda0=...)`` changes them in one Context, no rebuild); sizes,
kinds and the period shape ports and state and stay constructor arguments. A state made
of several parts is kept as one named group per part (NamedState).
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, EventStatus, LeafSystem, ValueProducer
from pydrake.systems.sensors import ImageRgba8U

from drake_rodservo.core import gains, supervisor
from drake_rodservo.core.control import ERROR_POINTS, SERVO, ControlParams, frame_command
from drake_rodservo.core.end_rules import EndRuleParams, EndRules
from drake_rodservo.core.estimators import estimate_frame, latch_motion, predicted_features
from drake_rodservo.core.features import FeatureBasis
from drake_rodservo.core.perception import PerceptionParams
from drake_rodservo.core.servo import Observation, curve_length, observe

DEFAULT_PERIOD = 1.0 / 30.0  # s: the paper's 30 Hz camera


@dataclasses.dataclass(frozen=True)
class EstimatorDirective:
    """What the supervisor tells the estimator for this frame (its ``directive`` port)."""

    skip: bool = False
    """No update from this frame's jump (a probe's frame on another branch)."""
    inflation: float = 0.0
    """> 0: inflate the covariance by it after the update (a recovery starts)."""


@dataclasses.dataclass(frozen=True)
class MotionRequest:
    """What the supervisor asks of the controller for this frame (its ``motion`` port)."""

    mode: int = SERVO
    """core.control's HOLD (keep the command), SERVO (the control law) or SCRIPTED."""
    scripted: tuple[float, ...] = ()
    """The scripted motion dr (controller units; babbling, recovery, probe), q entries; empty
    unless SCRIPTED."""

    def motion(self, q: int) -> np.ndarray:
        """The scripted dr as a vector of q entries (zeros where none is given)."""
        return np.array(self.scripted, dtype=float) if self.scripted else np.zeros(q)


@dataclasses.dataclass(frozen=True)
class ServoProgress:
    """What the supervisor tells the end rules of this frame (its ``progress`` port)."""

    pixel_error: float = float("nan")
    """RMS px of B s to B s* (of the last valid features on a frame without a rod)."""
    valid: bool = False
    """The frame held a usable rod."""
    babbling: bool = False
    """Babbling (Remark 2): the end rules do not judge this frame."""
    recovering: bool = False
    """A recovery's motions."""
    probing: bool = False
    """A compass probe's motions (neither a stall nor a divergence)."""


def _cache(system: LeafSystem, description: str, calc, prerequisites) -> object:
    """A cache entry holding a Python object computed by calc(context)."""

    def fill(context, value):
        value.set_value(calc(context))

    return system.DeclareCacheEntry(
        description,
        ValueProducer(allocate=lambda: AbstractValue.Make(object()), calc=fill),
        prerequisites,
    )


def _vector_input(system: LeafSystem, name: str, default, required: bool = False) -> object:
    """A vector input whose model value (``Allocate()``) is `default`; `required`: the
    system cannot run without it (``check_wiring`` names it when left open)."""
    port = system.DeclareVectorInputPort(name, BasicVector(np.asarray(default, dtype=float)))
    return _require(system, port) if required else port


def _require(system: LeafSystem, port):
    """Declare `port` a required input of `system` (``required_inputs``); returns it."""
    if not hasattr(system, "_required_inputs"):
        system._required_inputs = []
    system._required_inputs.append(port.get_name())
    return port


def _vector_of(source, field):
    """The calc of a vector output: field(source.Eval(context)) (a port or a cache entry)."""

    def calc(context, output):
        output.SetFromVector(field(source.Eval(context)))

    return calc


def _message_input(system: LeafSystem, name: str, default) -> object:
    """An input carrying a message (a frozen dataclass) whose model value is `default`."""
    return system.DeclareAbstractInputPort(name, AbstractValue.Make(default))


def _message(port, context):
    """A message input's value: its model value when not connected."""
    if port.HasValue(context):
        return port.Eval(context)
    return port.Allocate().get_value()


def _entry_output(system: LeafSystem, name: str, kind, entry, calc):
    """An output computed as calc(entry.Eval(context)) from a cache entry, depending on it
    alone: a vector of `kind` entries (an int), or a message of class `kind` (a frozen
    dataclass) on an abstract port."""
    ticket = {entry.ticket()}
    if isinstance(kind, int):
        return system.DeclareVectorOutputPort(name, kind, _vector_of(entry, calc),
                                              prerequisites_of_calc=ticket)  # fmt: skip
    return system.DeclareAbstractOutputPort(
        name, lambda: AbstractValue.Make(kind()),
        lambda context, out: out.set_value(calc(entry.Eval(context))),
        prerequisites_of_calc=ticket)  # fmt: skip


def _frame_features(features_port, valid_port, context) -> np.ndarray | None:
    """This frame's features, or None when the frame gave no usable rod (not valid, or
    not finite)."""
    s_k = features_port.Eval(context)
    usable = valid_port.Eval(context)[0] > 0.5 and np.isfinite(s_k).all()
    return np.array(s_k) if usable else None


class NumericSettings:
    """Numbers of a settings dataclass (a core's) held as one numeric Parameter of a
    system, so that a Context can change them without a rebuild (Drake's Parameters).

    `names`: the dataclass's fields kept (floats, or float vectors of a fixed size; default
    every float field). ``of(context)`` is the dataclass with the Context's values
    (``dataclasses.replace``, so its own checks run: a bad value raises the core's error);
    the default Context gives back the constructor's object itself. Sizes, kinds and
    periods stay constructor arguments: they shape ports and state.
    """

    def __init__(self, system: LeafSystem, settings, names: tuple[str, ...] | None = None):
        if names is None:
            names = tuple(
                f.name for f in dataclasses.fields(settings) if f.type in ("float", float)
            )
        self.settings, self.names = settings, tuple(names)
        parts = [np.atleast_1d(np.asarray(getattr(settings, n), dtype=float)) for n in self.names]
        self._sizes = [len(v) for v in parts]
        default = np.concatenate(parts) if parts else np.zeros(0)
        self.index = system.DeclareNumericParameter(BasicVector(default))
        self._memo = (default.tobytes(), settings)

    def labels(self) -> list[str]:
        """One label per entry of the parameter vector: "name" or "name[i]"."""
        return [n if size == 1 and np.ndim(getattr(self.settings, n)) == 0 else f"{n}[{i}]"
                for n, size in zip(self.names, self._sizes, strict=True)
                for i in range(size)]  # fmt: skip

    def of(self, context):
        v = context.get_numeric_parameter(self.index).get_value()
        key = v.tobytes()
        if key != self._memo[0]:
            values, start = {}, 0
            for name, size in zip(self.names, self._sizes, strict=True):
                part, start = np.array(v[start : start + size]), start + size
                old = getattr(self.settings, name)
                values[name] = float(part[0]) if np.ndim(old) == 0 else type(old)(part) if (
                    isinstance(old, tuple)) else part  # fmt: skip
            self._memo = (key, dataclasses.replace(self.settings, **values))
        return self._memo[1]

    def set(self, context, **values) -> None:
        """Set named settings in a Context (this system's or a containing one's)."""
        unknown = sorted(set(values) - set(self.names))
        if unknown:
            raise KeyError(f"not a numeric setting: {', '.join(unknown)} (these are: "
                           f"{', '.join(self.names)})")  # fmt: skip
        vector = context.get_mutable_numeric_parameter(self.index)
        start = 0
        for name, size in zip(self.names, self._sizes, strict=True):
            if name in values:
                vector.get_mutable_value()[start : start + size] = np.atleast_1d(values[name])
            start += size
        self.of(context)  # the core's checks, now: a bad value is named at once


class NamedState:
    """A core's flat state vector kept as one discrete state group per named part: the
    Context shows each part by name (``index(name)``), the core still sees one vector."""

    def __init__(self, system: LeafSystem, slices: dict[str, slice], initial: np.ndarray,
                 prefix: str = ""):  # fmt: skip
        initial = np.asarray(initial, dtype=float)
        self.slices = dict(slices)
        self.groups = {f"{prefix}{name}": system.DeclareDiscreteState(initial[part])
                       for name, part in self.slices.items()}  # fmt: skip
        self._order = list(self.groups.values())
        self.size = len(initial)

    def index(self, name: str):
        return self.groups[name]

    def get(self, context) -> np.ndarray:
        return np.concatenate([context.get_discrete_state(i).get_value() for i in self._order])

    def write(self, state, x) -> None:
        """Into a DiscreteValues (an update's `state`)."""
        for i, part in zip(self._order, self.slices.values(), strict=True):
            state.get_mutable_vector(i).SetFromVector(x[part])

    def set(self, context, x) -> None:
        """Into a (mutable) Context."""
        x = np.asarray(x, dtype=float)
        for i, part in zip(self._order, self.slices.values(), strict=True):
            context.SetDiscreteState(int(i), x[part])


@dataclasses.dataclass(frozen=True)
class _Visibility:
    min_visible_fraction: float  # no estimator update from a view showing less of the rod


class WiringError(ValueError):
    """A system's required input is connected to nothing; the message names it."""


def required_inputs(system: LeafSystem) -> list[str]:
    """The input ports a system declared required (``_vector_input(..., required=True)``):
    an unconnected one would silently read its model value. A system of one's own declares
    its own the same way (or has none)."""
    return list(getattr(system, "_required_inputs", []))


def check_wiring(builder, systems) -> None:
    """Raise WiringError naming every required input of `systems` that is neither connected
    nor exported in `builder` (call it before ``builder.Build()``)."""
    missing = [f"{s.get_name()}.{name}" for s in systems for name in required_inputs(s)
               if not builder.IsConnectedOrExported(s.GetInputPort(name))]  # fmt: skip
    if missing:
        raise WiringError(f"required inputs connected to nothing: {', '.join(missing)} "
                          "(connect them, or export them as the diagram's inputs)")  # fmt: skip


def _value(port, context) -> np.ndarray:
    """An optional input's value: its model value (``Allocate()``) when not connected."""
    if port.HasValue(context):
        return port.Eval(context)
    return port.Allocate().get_value().get_value()


class FeatureExtractor(LeafSystem):
    """Camera image -> the frame's Observation: centerline (eq. 1), features s (eq. 7).

    ``core.servo.observe``: perception (Section IV-A) and the regression features. The
    observation output is this frame's (computed from the image); the update latches it
    in the Context (``last_observation``) for readers after the frame. Vector outputs:
    ``features`` (p), ``valid`` (1: 1.0 when the frame gave features), ``visible_fraction``
    (1: of the rod's length in view), ``centerline`` (2 N px, first point at the held end),
    ``rho`` (N) and ``seen`` (ERROR_POINTS: 1 where the curve at uniform rho was seen, 0
    where a partial view was completed from the prior).

    .. pydrake_system::

        name: feature_extractor
        input_ports:
        - color_image
        - prior (optional)
        - target (optional)
        output_ports:
        - observation
        - features
        - valid
        - visible_fraction
        - centerline
        - rho
        - seen
        - last_observation
    """

    def __init__(
        self, perception: PerceptionParams, basis: FeatureBasis, period: float = DEFAULT_PERIOD
    ):
        """`perception`, `basis`: the cores' settings; `period`: the camera's (s)."""
        super().__init__()
        self.set_name("feature_extractor")
        self._basis = basis
        self._length_memo = (None, None)  # (s* bytes, its curve's length)
        p, n = basis.size, perception.num_points
        # the perception's tolerances as Parameters; sizes, kernels and colours stay fixed
        self.settings = NumericSettings(self, perception, (
            "max_gap", "smoothing", "max_gap_fraction", "min_visible_fraction",
            "prior_std_px", "point_std_px"))  # fmt: skip
        self.image_port = _require(self, self.DeclareAbstractInputPort(
            "color_image", AbstractValue.Make(ImageRgba8U())))  # fmt: skip
        # The features this frame is expected to show (NaN or unconnected: no prior).
        self.prior_port = _vector_input(self, "prior", np.full(p, np.nan))
        # s*: its curve's length is the rod's length in the image (for partial views).
        self.target_port = _vector_input(self, "target", np.full(p, np.nan))
        self._latched = self.DeclareAbstractState(
            AbstractValue.Make(Observation.invalid(p, n, "no frame yet"))
        )
        inputs = {port.ticket() for port in (self.image_port, self.prior_port, self.target_port)}
        self.observation_port = self.DeclareAbstractOutputPort(
            "observation",
            lambda: AbstractValue.Make(Observation.invalid(p, n, "")),
            self._calc_observation,
            prerequisites_of_calc=inputs | {self.all_parameters_ticket()},
        )
        seen = {self.observation_port.cache_entry().ticket()}
        for name, size, field in (
            ("features", p, lambda o: o.features),
            ("valid", 1, lambda o: [float(o.valid)]),
            ("visible_fraction", 1, lambda o: [o.visible_fraction]),
            ("centerline", 2 * n, lambda o: o.centerline.reshape(-1)),
            ("rho", n, lambda o: o.rho),
            ("seen", ERROR_POINTS, lambda o: o.seen_mask()),
        ):
            self.DeclareVectorOutputPort(
                name, size, _vector_of(self.observation_port, field), prerequisites_of_calc=seen
            )
        self.DeclareStateOutputPort("last_observation", self._latched)
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._latch)

    def _calc_observation(self, context, output):
        image = self.image_port.Eval(context)
        if not isinstance(image, ImageRgba8U):
            raise TypeError(f"feature_extractor: color_image must be an ImageRgba8U, got "
                            f"{type(image).__name__}")  # fmt: skip
        prior = _value(self.prior_port, context)
        length = self._target_length(_value(self.target_port, context))
        prior = prior if np.isfinite(prior).all() else None
        perception = self.settings.of(context)
        output.set_value(observe(image.data, perception, self._basis, prior, length))

    def _target_length(self, target) -> float | None:
        """The target curve's length (px; None without a target), computed once per s*."""
        key = np.asarray(target).tobytes()
        if self._length_memo[0] != key:
            finite = np.isfinite(target).all()
            self._length_memo = (key, curve_length(target, self._basis) if finite else None)
        return self._length_memo[1]

    def _latch(self, context, state):
        obs = self.observation_port.Eval(context)
        state.get_mutable_abstract_state(int(self._latched)).set_value(obs)


class JacobianEstimator(LeafSystem):
    """Features s_k -> the Jacobian estimate J_k (eq. 15-21: UKF, linear KF or RLS).

    Discrete state: the estimator's flat state (vec J and its covariance), the last valid
    features s_prev (NaN before any) and the motion commanded since they were seen. The
    update reads ``dr`` (this frame's motion dr_k, from the controller) to latch it; no
    output depends on it. ``directive`` (from the supervisor, an EstimatorDirective;
    default: neither): skip this frame's update (a probe's jump), inflate the covariance by
    `inflation` after it (a recovery). ``true_jacobian`` (optional, default NaN): the
    simulator's true J (sim.oracle.TrueJacobian), taken as the estimate by the ``oracle``
    kind and ignored by every other. Outputs: ``jacobian`` J_k (p q, rows of J),
    ``diagnostics`` [updated, a priori T2, a posteriori T2] (eq. 24; NaN without a ds),
    ``prediction`` s_prev + J dr_since (from state only; NaN before any valid frame).

    .. pydrake_system::

        name: jacobian_estimator
        input_ports:
        - features
        - valid
        - visible_fraction (optional)
        - directive (optional)
        - true_jacobian (optional)
        - dr
        output_ports:
        - jacobian
        - diagnostics
        - prediction
    """

    def __init__(
        self,
        estimator,
        J0: np.ndarray | None = None,
        period: float = DEFAULT_PERIOD,
        min_visible_fraction: float = 0.0,
    ):
        """`estimator`: a core.estimators UKF, LinearKF or RLS (``make_estimator``); `J0`:
        the initial estimate (default zeros); `min_visible_fraction`: no update from a view
        showing less of the rod."""
        super().__init__()
        self.set_name("jacobian_estimator")
        p, q = estimator.p, estimator.q
        self._est = estimator
        # the estimator's float settings (noises, scaling, floors) as Parameters, and the
        # least visible fraction that updates it
        self.settings = NumericSettings(self, estimator)
        self.visibility = NumericSettings(
            self, _Visibility(float(min_visible_fraction)), ("min_visible_fraction",)
        )
        J0 = np.zeros((p, q)) if J0 is None else np.asarray(J0, dtype=float)
        self.features_port = _vector_input(self, "features", np.zeros(p), required=True)
        self.valid_port = _vector_input(self, "valid", [0.0], required=True)
        self.visible_port = _vector_input(self, "visible_fraction", [1.0])
        self.directive_port = _message_input(self, "directive", EstimatorDirective())
        self.true_jacobian_port = _vector_input(self, "true_jacobian", np.full(p * q, np.nan))
        self.dr_port = _vector_input(self, "dr", np.zeros(q), required=True)
        self._x = self.DeclareDiscreteState(estimator.initial_state(J0))
        self._s_prev = self.DeclareDiscreteState(np.full(p, np.nan))
        self._dr_since = self.DeclareDiscreteState(np.zeros(q))
        frame_inputs = [self.features_port, self.valid_port, self.visible_port,
                        self.directive_port, self.true_jacobian_port]  # fmt: skip
        self._estimate = _cache(
            self, "estimate", self._calc_estimate,
            {port.ticket() for port in frame_inputs} | {self.xd_ticket(),
                                                         self.all_parameters_ticket()},
        )  # fmt: skip
        ticket = {self._estimate.ticket()}
        self.DeclareVectorOutputPort("jacobian", p * q, self._calc_jacobian,
                                     prerequisites_of_calc=ticket)  # fmt: skip
        self.DeclareVectorOutputPort("diagnostics", 3, self._calc_diagnostics,
                                     prerequisites_of_calc=ticket)  # fmt: skip
        state_and_settings = {self.xd_ticket(), self.all_parameters_ticket()}
        self.DeclareVectorOutputPort("prediction", p, self._calc_prediction,
                                     prerequisites_of_calc=state_and_settings)  # fmt: skip
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)

    @property
    def estimator(self):
        return self._est

    @property
    def uses_true_jacobian(self) -> bool:
        """True where the estimate is the simulator's true J (the oracle kind): the closed
        loop then connects a station's ``true_jacobian`` to it."""
        return bool(getattr(self._est, "uses_truth", False))

    def set_state(self, root_context, x, s_prev=None, dr_since_prev=None) -> None:
        """Set the estimator's flat state x, the last valid features (None: none) and the
        motion commanded since they were seen (default zeros)."""
        context = self.GetMyMutableContextFromRoot(root_context)
        p, q = self._est.p, self._est.q
        context.SetDiscreteState(int(self._x), np.asarray(x, dtype=float))
        context.SetDiscreteState(int(self._s_prev), np.full(p, np.nan) if s_prev is None
                                 else np.asarray(s_prev, dtype=float))  # fmt: skip
        context.SetDiscreteState(int(self._dr_since), np.zeros(q) if dr_since_prev is None
                                 else np.asarray(dr_since_prev, dtype=float))  # fmt: skip

    def get_state(self, root_context) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
        """(x, s_prev or None, dr_since_prev) of a Context."""
        context = self.GetMyContextFromRoot(root_context)
        return (np.array(context.get_discrete_state(self._x).get_value()),
                self._last_valid(context),
                np.array(context.get_discrete_state(self._dr_since).get_value()))  # fmt: skip

    def _frame_features(self, context) -> np.ndarray | None:
        return _frame_features(self.features_port, self.valid_port, context)

    def _last_valid(self, context) -> np.ndarray | None:
        s = context.get_discrete_state(self._s_prev).get_value()
        return np.array(s) if np.isfinite(s).all() else None

    def _calc_estimate(self, context):
        directive = _message(self.directive_port, context)
        return estimate_frame(
            self.settings.of(context),
            np.array(context.get_discrete_state(self._x).get_value()),
            self._last_valid(context),
            np.array(context.get_discrete_state(self._dr_since).get_value()),
            self._frame_features(context),
            float(_value(self.visible_port, context)[0]),
            self.visibility.of(context).min_visible_fraction,
            skip=directive.skip,
            inflation=directive.inflation,
            true_jacobian=_value(self.true_jacobian_port, context),
        )  # eq. (15)-(21)

    def _calc_jacobian(self, context, output):
        output.SetFromVector(self._estimate.Eval(context).jacobian.reshape(-1))

    def _calc_diagnostics(self, context, output):
        e = self._estimate.Eval(context)
        output.SetFromVector([float(e.updated), e.prediction_error, e.posterior_error])

    def _calc_prediction(self, context, output):
        s = predicted_features(self.settings.of(context),
                               context.get_discrete_state(self._x).get_value(),
                               self._last_valid(context),
                               context.get_discrete_state(self._dr_since).get_value())  # fmt: skip
        output.SetFromVector(np.full(self._est.p, np.nan) if s is None else s)

    def _update(self, context, state):
        estimate = self._estimate.Eval(context)
        s_prev, dr_since = latch_motion(
            self._last_valid(context),
            context.get_discrete_state(self._dr_since).get_value(),
            self._frame_features(context),
            self.dr_port.Eval(context),
        )
        state.get_mutable_vector(self._x).SetFromVector(estimate.state)
        state.get_mutable_vector(self._s_prev).SetFromVector(
            np.full(self._est.p, np.nan) if s_prev is None else s_prev
        )
        state.get_mutable_vector(self._dr_since).SetFromVector(dr_since)


class GainAdapter(LeafSystem):
    """J_k, e_k -> the gain lambda_k: eq. (33) with the ISE, IAE or JEU gradient (eq. 40,
    43, 35), or a fixed lambda (FIX). It adapts only while ``active`` (default 1: the
    supervisor says the control law runs on a valid frame). Discrete state: [lambda_k-1, d,
    active_k-1] (core.gains.GainAdapter.frame; d and the flag serve the scaling "bound").

    .. pydrake_system::

        name: gain_adapter
        input_ports:
        - jacobian
        - error
        - active (optional)
        output_ports:
        - gain
    """

    def __init__(self, adapter: gains.GainAdapter, p: int, q: int, period: float = DEFAULT_PERIOD):
        """`adapter`: the core's settings (criterion, lambda0, d, eps, w1, w2), for p
        features and q motion coordinates."""
        super().__init__()
        self.set_name("gain_adapter")
        self._p, self._q = p, q
        # eq. (33)'s numbers as Parameters (the criterion and the scaling stay fixed);
        # lambda0 and d are read where they enter the state (the first active frame
        # under scaling "bound"; the initial state under "fixed")
        self.settings = NumericSettings(self, adapter, ("lambda0", "d", "eps", "w1", "w2",
                                                       "margin"))  # fmt: skip
        self.jacobian_port = _vector_input(self, "jacobian", np.zeros(p * q), required=True)
        self.error_port = _vector_input(self, "error", np.zeros(p), required=True)
        self.active_port = _vector_input(self, "active", [1.0])
        self._lam = self.DeclareDiscreteState(adapter.initial_state())  # [lambda, d, active]
        self._gain = _cache(
            self, "gain", self._calc_gain,
            {self.jacobian_port.ticket(), self.error_port.ticket(), self.active_port.ticket(),
             self.xd_ticket(), self.all_parameters_ticket()},
        )  # fmt: skip
        self.DeclareVectorOutputPort(
            "gain", 1, lambda c, o: o.SetAtIndex(0, self._gain.Eval(c)[0]),
            prerequisites_of_calc={self._gain.ticket()},
        )  # fmt: skip
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)

    def set_state(self, root_context, x) -> None:
        """Set the state [lambda_k-1, d, active_k-1]."""
        self.GetMyMutableContextFromRoot(root_context).SetDiscreteState(
            int(self._lam), np.asarray(x, dtype=float))  # fmt: skip

    def get_state(self, root_context) -> np.ndarray:
        return np.array(self.GetMyContextFromRoot(root_context).get_discrete_state(
            self._lam).get_value())  # fmt: skip

    def get_gain(self, root_context) -> float:
        """lambda_k-1."""
        return float(self.get_state(root_context)[0])

    def _calc_gain(self, context) -> np.ndarray:
        J = self.jacobian_port.Eval(context).reshape(self._p, self._q)
        active = _value(self.active_port, context)[0] > 0.5
        x = np.array(context.get_discrete_state(self._lam).get_value())
        adapter = self.settings.of(context)
        return adapter.frame(x, J, self.error_port.Eval(context), active)  # (33)

    def _update(self, context, state):
        state.get_mutable_vector(self._lam).SetFromVector(self._gain.Eval(context))


class ShapeController(LeafSystem):
    """J_k, e_k, lambda_k -> the motion dr_k and the held command r_k.

    Law ``clip``: eq. (30), dr = -(lambda I + J^T J)^-1 J^T e, clipped per coordinate to
    |dr_i| <= v_max T; law ``qp``: the minimiser of eq. (28) under that bound and the
    workspace (``core.control.frame_command``). ``motion`` (from the supervisor, a MotionRequest;
    default servo): the mode HOLD / SERVO / SCRIPTED of core.control and a scripted dr.
    Discrete state: the command r (metres, radians); ``command`` is that state (r_k-1 at
    frame k, r_k after its update), so it breaks the loop through the plant. Outputs
    ``dr`` (q, controller units) and ``status`` [saturated, hold] are this frame's;
    ``seen_dr`` is the motion the next frame will show against this one (the estimator's
    dr): ``dr`` itself unless the arm model (params.arm, core.latency) is on, when the
    law also runs on e + J in_flight and a second state group holds the model's poses.

    .. pydrake_system::

        name: shape_controller
        input_ports:
        - jacobian
        - error
        - gain
        - motion (optional)
        output_ports:
        - dr
        - status
        - command
        - seen_dr
    """

    def __init__(self, params: ControlParams, p: int):
        """`params`: the core's settings (bound, motion units, start command r0, period,
        law, workspace), for p features."""
        super().__init__()
        self.set_name("shape_controller")
        self._p = p
        q = self._q = len(params.bound)
        self.settings = NumericSettings(self, params, ("bound",))  # |dr_i| <= bound_i
        self.jacobian_port = _vector_input(self, "jacobian", np.zeros(p * q), required=True)
        self.error_port = _vector_input(self, "error", np.zeros(p), required=True)
        self.gain_port = _vector_input(self, "gain", [1.0], required=True)
        self.motion_port = _message_input(self, "motion", MotionRequest())
        self._command = self.DeclareDiscreteState(np.asarray(params.r0, dtype=float))
        self._arm = None if params.arm.off else self.DeclareDiscreteState(
            params.arm.initial(params.r0))  # fmt: skip
        inputs = {port.ticket() for port in (self.jacobian_port, self.error_port,
                                             self.gain_port, self.motion_port)}  # fmt: skip
        self._frame = _cache(self, "frame command", self._calc_frame,
                             inputs | {self.xd_ticket(), self.all_parameters_ticket()})  # fmt: skip
        ticket = {self._frame.ticket()}
        self.DeclareVectorOutputPort("dr", q, lambda c, o: o.SetFromVector(
            self._frame.Eval(c).dr), prerequisites_of_calc=ticket)  # fmt: skip
        self.DeclareVectorOutputPort("status", 2, self._calc_status, prerequisites_of_calc=ticket)
        self.DeclareStateOutputPort("command", self._command)
        self.DeclareVectorOutputPort("seen_dr", q, lambda c, o: o.SetFromVector(
            self._frame.Eval(c).seen_dr), prerequisites_of_calc=ticket)  # fmt: skip
        self.DeclarePeriodicDiscreteUpdateEvent(params.period, 0.0, self._update)

    @property
    def params(self) -> ControlParams:
        """The settings it was built with (a Context's: ``settings.of(context)``)."""
        return self.settings.settings

    def set_command(self, root_context, r, arm_state=None) -> None:
        """Set the held command r (metres, radians); the arm model's state (if on) to
        `arm_state`, default the arm at rest at r."""
        context = self.GetMyMutableContextFromRoot(root_context)
        context.SetDiscreteState(int(self._command), np.asarray(r, dtype=float))
        if self._arm is not None:
            context.SetDiscreteState(int(self._arm), self.params.arm.initial(r) if arm_state
                                     is None else np.asarray(arm_state, dtype=float))  # fmt: skip

    def get_arm_state(self, root_context) -> np.ndarray | None:
        """The arm model's state (core.latency), None while it is off."""
        if self._arm is None:
            return None
        return np.array(self.GetMyContextFromRoot(root_context).get_discrete_state(
            self._arm).get_value())  # fmt: skip

    def get_command(self, root_context) -> np.ndarray:
        return np.array(self.GetMyContextFromRoot(root_context).get_discrete_state(
            self._command).get_value())  # fmt: skip

    def _calc_frame(self, context):
        motion = _message(self.motion_port, context)
        return frame_command(
            self.settings.of(context),
            np.array(context.get_discrete_state(self._command).get_value()),
            self.jacobian_port.Eval(context).reshape(self._p, self._q),
            self.error_port.Eval(context),
            float(self.gain_port.Eval(context)[0]),
            motion.mode,
            motion.motion(self._q),
            None if self._arm is None else context.get_discrete_state(self._arm).get_value(),
        )  # eq. (30) / (28)

    def _calc_status(self, context, output):
        frame = self._frame.Eval(context)
        output.SetFromVector([float(frame.saturated), float(frame.hold)])

    def _update(self, context, state):
        frame = self._frame.Eval(context)
        state.get_mutable_vector(self._command).SetFromVector(frame.command)
        if self._arm is not None:
            state.get_mutable_vector(self._arm).SetFromVector(frame.arm_state)


class ServoSupervisor(LeafSystem):
    """The servo's motion modes beyond the paper (core.supervisor): the babbling of Remark
    2, recovery, the compass probe and holding.

    Outputs of frame k: ``error`` e_k = s_k - s* (p; of the last valid features on a frame
    without a rod), ``pixel_error`` (RMS px of B s to B s*), ``directive`` (an
    EstimatorDirective: skip, inflation) for the estimator, ``motion`` (a MotionRequest:
    mode, scripted dr) for the controller, ``active`` (1: the control law runs, lambda
    adapts) and ``progress`` (a ServoProgress: this frame's error, whether it held a rod,
    and the mode) for the end rules (EndRuleMonitor). Inputs ``jacobian`` (J_k) and
    ``command`` (r_k-1, the controller's state) serve the motion plan only. Discrete state,
    one group per named part (``state_index(name)``): core.supervisor.SupervisorLayout's
    (kind, pos, ..., s_ref). Numeric Parameters: ``settings`` (the recovery's and the
    probe's numbers).

    .. pydrake_system::

        name: servo_supervisor
        input_ports:
        - features
        - valid
        - target
        - jacobian
        - command
        - seen (optional)
        output_ports:
        - error
        - pixel_error
        - directive
        - motion
        - active
        - progress
    """

    def __init__(self, params: supervisor.SupervisorParams, r0):
        """`params`: the core's settings; `r0`: the start command (the first best pose)."""
        super().__init__()
        self.set_name("servo_supervisor")
        p, q = params.p, params.q
        self._layout = supervisor.SupervisorLayout(p, q)
        self.settings = NumericSettings(self, params, (
            "recovery_ratio", "recovery_px", "covariance_inflation", "floor_px",
            "probe_radius", "hidden_weight"))  # fmt: skip
        self.features_port = _vector_input(self, "features", np.zeros(p), required=True)
        self.valid_port = _vector_input(self, "valid", [0.0], required=True)
        self.target_port = _vector_input(self, "target", np.zeros(p), required=True)
        self.jacobian_port = _vector_input(self, "jacobian", np.zeros(p * q), required=True)
        self.command_port = _vector_input(self, "command", r0, required=True)
        self.seen_port = _vector_input(self, "seen", np.ones(ERROR_POINTS))
        self._x = NamedState(
            self, self._layout.slices, self._layout.initial(params, np.asarray(r0, dtype=float))
        )
        frame = {port.ticket() for port in (self.features_port, self.valid_port,
                                            self.target_port, self.seen_port)} | {
            self.xd_ticket(), self.all_parameters_ticket()}  # fmt: skip
        self._assessment = _cache(self, "assessment", self._calc_assessment, frame)
        self._plan = _cache(
            self,
            "plan",
            self._calc_plan,
            {
                self._assessment.ticket(),
                self.jacobian_port.ticket(),
                self.command_port.ticket(),
                self.all_parameters_ticket(),
            },
        )
        seen, planned = self._assessment, self._plan
        for name, kind, entry, calc in (
            ("error", p, seen, lambda a: a.error),
            ("pixel_error", 1, seen, lambda a: [a.pixel_error]),
            ("directive", EstimatorDirective, seen, _directive),
            ("motion", MotionRequest, planned, lambda m: _motion_request(m[1])),
            ("active", 1, planned, lambda m: [float(m[1].mode == SERVO)]),
        ):
            _entry_output(self, name, kind, entry, calc)
        self.DeclareAbstractOutputPort(
            "progress", lambda: AbstractValue.Make(ServoProgress()), self._calc_progress,
            prerequisites_of_calc={planned.ticket()})  # fmt: skip
        self.DeclarePeriodicDiscreteUpdateEvent(params.period, 0.0, self._update)

    def state_index(self, name: str):
        """The discrete state group of a named part (the class docstring lists them)."""
        if name not in self._x.groups:
            raise KeyError(f"servo_supervisor has no state {name!r}; it has: "
                           f"{', '.join(self._x.groups)}")  # fmt: skip
        return self._x.groups[name]

    def _frame_features(self, context):
        return _frame_features(self.features_port, self.valid_port, context)

    def _calc_assessment(self, context):
        x = self._x.get(context)
        return supervisor.assess(self.settings.of(context), self._layout, x,
                                 self._frame_features(context), self.target_port.Eval(context),
                                 _value(self.seen_port, context))  # fmt: skip

    def _calc_plan(self, context):
        a = self._assessment.Eval(context)
        x = self._x.get(context)
        params = self.settings.of(context)
        J = self.jacobian_port.Eval(context).reshape(params.p, params.q)
        s_k = self._frame_features(context) if a.valid else None
        return supervisor.plan(params, self._layout, x, a, J,
                               np.array(self.command_port.Eval(context)), s_k)  # fmt: skip

    def _calc_progress(self, context, output):
        a, plan = self._assessment.Eval(context), self._plan.Eval(context)[1]
        output.set_value(ServoProgress(float(a.pixel_error), bool(a.valid), bool(plan.babbling),
                                       bool(plan.recovering), bool(plan.probing)))  # fmt: skip

    def _update(self, context, state):
        x, _ = self._plan.Eval(context)
        self._x.write(state, x)

    def set_state(self, root_context, x) -> None:
        """Set the supervisor's flat state x (core.supervisor.SupervisorLayout)."""
        self._x.set(self.GetMyMutableContextFromRoot(root_context), x)

    def get_state(self, root_context) -> np.ndarray:
        """The supervisor's flat state x of a Context."""
        return self._x.get(self.GetMyContextFromRoot(root_context))


class EndRuleMonitor(LeafSystem):
    """The run's end rules (core.end_rules): converged, drifted, stalled, diverged,
    lost_rod, workspace, max_steps; and the monitor that ends a simulation there.

    Input ``progress`` (the supervisor's ServoProgress of this frame) and
    ``command_clipped`` (the station's workspace guard; default 0). Output ``status``
    [babbling, recovering, probing, holding, end code] (end code: index of
    core.end_rules.END_REASONS, -1 while running; a run ends at the frame whose update
    sets it). Babbling frames are not judged. Discrete state, one group per named part
    (``state_index(name)``): the end rules' (prefixed ``end_``: end_steps, ..., end_code,
    end_recent), ``frames_done`` and ``last_pixel_error``. Numeric Parameters:
    ``settings`` (tolerance_px, stall_improvement, diverged_ratio, diverged_px).
    ``monitor`` ends a simulation at the end (``Simulator.set_monitor``).

    .. pydrake_system::

        name: end_rules
        input_ports:
        - progress
        - command_clipped (optional)
        output_ports:
        - status
    """

    def __init__(self, params: EndRuleParams, period: float = DEFAULT_PERIOD):
        """`params`: the end rules' thresholds (``config.build.end_rule_params`` maps a
        scenario's controller section onto them); `period`: the camera's (s)."""
        super().__init__()
        self.set_name("end_rules")
        if not isinstance(params, EndRuleParams):
            raise TypeError(f"end_rules: params must be a core.end_rules.EndRuleParams "
                            f"(config.build.end_rule_params maps a scenario's controller "
                            f"section), got {type(params).__name__}")  # fmt: skip
        rules = EndRules(params)
        self.settings = NumericSettings(self, params, (
            "tolerance_px", "stall_improvement", "diverged_ratio", "diverged_px"))  # fmt: skip
        self.progress_port = _require(self, _message_input(self, "progress", ServoProgress()))
        self.clipped_port = _vector_input(self, "command_clipped", [0.0])
        self._end = NamedState(self, rules.slices(), rules.initial(), prefix="end_")
        self._end_code = self._end.index("end_code")
        self._frames = self.DeclareDiscreteState([0.0])
        self._last_px = self.DeclareDiscreteState([np.nan])
        self._named = {**self._end.groups, "frames_done": self._frames,
                       "last_pixel_error": self._last_px}  # fmt: skip
        frame = {self.progress_port.ticket(), self.xd_ticket(), self.all_parameters_ticket()}
        self.DeclareVectorOutputPort("status", 5, self._calc_status, prerequisites_of_calc=frame)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)

    def state_index(self, name: str):
        """The discrete state group of a named part (the class docstring lists them)."""
        if name not in self._named:
            raise KeyError(f"end_rules has no state {name!r}; it has: "
                           f"{', '.join(self._named)}")  # fmt: skip
        return self._named[name]

    def _rules(self, context) -> EndRules:
        return _end_rules(self.settings.of(context))

    def _calc_status(self, context, output):
        m = _message(self.progress_port, context)
        end, rules = self._end.get(context), self._rules(context)
        holding, code = float(rules.holding(end)), rules.get(end, "code")
        output.SetFromVector([m.babbling, m.recovering, m.probing, holding, code])

    def _update(self, context, state):
        m = _message(self.progress_port, context)
        end = self._end.get(context)
        if not m.babbling:
            clipped = _value(self.clipped_port, context)[0] > 0.5
            end = self._rules(context).update(end, m.pixel_error, m.valid, clipped, m.probing)
        self._end.write(state, end)
        frames = context.get_discrete_state(self._frames).get_value()[0]
        state.get_mutable_vector(self._frames).SetFromVector([frames + 1])
        state.get_mutable_vector(self._last_px).SetFromVector([m.pixel_error])

    def set_state(self, root_context, end=None, frames: int = 0,
                  last_pixel_error: float = np.nan) -> None:  # fmt: skip
        """Set the end rules' state (default: initial), the count of frames done and the
        last frame's pixel error."""
        context = self.GetMyMutableContextFromRoot(root_context)
        self._end.set(context, self._rules(context).initial() if end is None else end)
        context.SetDiscreteState(int(self._frames), [float(frames)])
        context.SetDiscreteState(int(self._last_px), [last_pixel_error])

    # The run's end, read from a Context (this system's own or a containing one's).
    def frames(self, root_context) -> int:
        """Frames whose update ran."""
        context = self.GetMyContextFromRoot(root_context)
        return int(context.get_discrete_state(self._frames).get_value()[0])

    def last_pixel_error(self, root_context) -> float:
        """The pixel error of the last frame whose update ran (NaN before any)."""
        context = self.GetMyContextFromRoot(root_context)
        return float(context.get_discrete_state(self._last_px).get_value()[0])

    def end_reason(self, root_context) -> str | None:
        """Why the run ended (core.end_rules.END_REASONS), or None while it goes on."""
        context = self.GetMyContextFromRoot(root_context)
        # the monitor asks at every plant step: the end code's own group, not the whole
        return EndRules.reason_of(context.get_discrete_state(self._end_code).get_value()[0])

    def end_message(self, root_context) -> str:
        context = self.GetMyContextFromRoot(root_context)
        return self._rules(context).message(self._end.get(context))

    def monitor(self, root_context) -> EventStatus:
        """For ``Simulator.set_monitor``: ends the simulation once an end rule fired."""
        reason = self.end_reason(root_context)
        if reason is None:
            return EventStatus.Succeeded()
        return EventStatus.ReachedTermination(self, f"{reason}: {self.end_message(root_context)}")


def _directive(a: supervisor.Assessment) -> EstimatorDirective:
    return EstimatorDirective(skip=bool(a.found), inflation=float(a.inflation))


def _motion_request(plan: supervisor.Plan) -> MotionRequest:
    return MotionRequest(int(plan.mode), tuple(float(x) for x in plan.scripted))


@functools.lru_cache(maxsize=8)
def _end_rules(params: EndRuleParams) -> EndRules:
    return EndRules(params)
