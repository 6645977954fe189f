"""The sensing a real robot has, from Drake's own parts, between the plant and every
block that reads its state.

Positions: the true q goes through ``RotaryEncoders`` (quantization to
``ticks_per_revolution``), plus Gaussian noise (``RandomSource`` → ``Gain`` → ``Adder``),
sampled by a ``ZeroOrderHold`` at ``rate``. Velocities are *estimated from the measured
positions* (``StateInterpolatorWithDiscreteDerivative``: (q_k − q_{k−1}) h⁻¹), never the true
velocity plus noise. The controller's command is sampled at ``rate`` too, and the
actuation the monitor reads is that command plus Gaussian torque noise (a current
measurement's).

What each reader sees:

- the controller: [q_meas; v̂ low-passed at ``controller_cutoff``] (a derivative of noisy
  positions needs a filter; a slow one would destabilize a stiff PID);
- the monitor: [q_meas; v̂; u_meas] through one first-order low-pass at
  ``monitor_cutoff``, the *same* filter on all three so that they stay aligned in time.

The filters are discrete, at the sensors' rate, as a robot's would be (a ``LinearSystem``
with period h: y_k = a y_{k−1} + (1 − a) u_k, a = exp(−2π f_c h)). Measured: continuous
``FirstOrderLowPassFilter``s fed by 1 kHz holds made the error-controlled integrator take
six times the steps and cost 14× the wall time of the noise-free run (measured with
drake_fdi 0.2.0). Measured by an
earlier study (exact model, offline, 1 s window, σ = 1e-5 rad): a filter on the velocity
alone leaves a floor of 0.31–0.54 J, mostly from its lag against q and u; the aligned
filter 0.09 J at 10 Hz.

What changes in the residual and the threshold: the monitor's energy balance now holds
only up to the sensing error (quantization, noise, the filter's smoothing and the
sampling), so the fault-free residual has a noise floor; the threshold's floor must cover
it — calibrate it on nominal runs (:func:`~drake_fdi.calibration.calibrate_threshold`, or
a campaign's ROC). Every random source draws from the diagram's random context: seed it
explicitly (``diagram.SetRandomContext(context, RandomGenerator(seed))``,
:meth:`~drake_fdi.experiment.ExperimentDiagram.create_simulator` does it from the
scenario's seed): Drake's default seeds repeat across processes.
"""

from dataclasses import dataclass

import numpy as np
from pydrake.common import RandomDistribution
from pydrake.systems.primitives import (
    Adder,
    Demultiplexer,
    Gain,
    LinearSystem,
    MatrixGain,
    Multiplexer,
    RandomSource,
    StateInterpolatorWithDiscreteDerivative,
    ZeroOrderHold,
)
from pydrake.systems.sensors import RotaryEncoders

from drake_fdi._validation import check_finite_nonnegative, check_range

__all__ = ["Sensing", "SensingConfig", "add_sensing"]


@dataclass
class SensingConfig:
    """A robot's sensing (see :mod:`drake_fdi.sensing`).

    Args:
        rate: sampling rate (Hz) of the encoders, the torque measurement and the
            controller.
        ticks_per_revolution: encoder resolution (e.g. 2**18); 0: no quantization.
        position_noise: σ (rad) of the Gaussian noise on the measured positions.
        torque_noise: σ (N m) of the Gaussian noise on the actuation the monitor reads.
        controller_cutoff: cutoff (Hz) of the low-pass on the estimated velocity the
            controller reads.
        monitor_cutoff: cutoff (Hz) of the aligned low-pass on [q, v̂, u] the monitor
            reads; 0: none.
    """

    rate: float = 1000.0
    ticks_per_revolution: int = 2**18
    position_noise: float = 1e-5
    torque_noise: float = 0.0
    controller_cutoff: float = 100.0
    monitor_cutoff: float = 10.0

    def validate(self) -> None:
        """ValueError naming the first bad field."""
        self.rate = check_range("rate", self.rate, 0.0, 1e5)
        ticks = self.ticks_per_revolution
        if (
            isinstance(ticks, bool)
            or not isinstance(ticks, int | np.integer)
            or not (0 <= ticks <= 2**40)
        ):
            raise ValueError(
                f"ticks_per_revolution must be an integer in [0, 2**40], got {ticks!r}"
            )
        self.position_noise = check_range(
            "position_noise", self.position_noise, 0.0, 1.0, low_open=False
        )
        self.torque_noise = check_finite_nonnegative("torque_noise", self.torque_noise)
        nyquist = 0.5 * self.rate
        self.controller_cutoff = check_range(
            "controller_cutoff",
            self.controller_cutoff,
            0.0,
            nyquist,
            why="at most the Nyquist rate",
        )
        self.monitor_cutoff = check_range(
            "monitor_cutoff",
            self.monitor_cutoff,
            0.0,
            nyquist,
            low_open=False,
            why="at most the Nyquist rate",
        )


@dataclass
class Sensing:
    """The output ports of :func:`add_sensing` and its filters (to initialize).

    Attributes:
        controller_state: the output port of [q_meas; v̂ low-passed at
            ``controller_cutoff``] (nq + nv), for the controller's estimated state.
        monitor_state: the output port of [q_meas; v̂] (nq + nv) the monitor reads,
            through the aligned filter when ``monitor_cutoff`` > 0.
        monitor_actuation: the output port of u_meas (nu), the command held at ``rate``
            plus torque noise, through the same filter.
        commanded_actuation: the output port of the command held at ``rate`` (nu), for
            the actuators.
        systems: the blocks :meth:`initialize` sets, by role: ``"position_hold"``,
            ``"velocity"``, ``"controller_filter"`` and, with ``monitor_cutoff`` > 0,
            ``"monitor_filter"``.
    """

    controller_state: object
    monitor_state: object
    monitor_actuation: object
    commanded_actuation: object
    systems: dict

    def initialize(self, root_context, q0, nv: int, u0=None) -> None:
        """Starts the filters, the holds and the differentiator at rest at ``q0`` (else
        their zero initial states read as a jump that the monitor sees as energy).

        Args:
            root_context: the root context of the diagram holding the sensing (the
                Simulator's), changed in place.
            q0: the initial positions (nq,), where the plant starts.
            nv: the plant's number of velocities (the filtered v̂ starts at 0).
            u0: the actuation holding the robot at rest at ``q0`` (its gravity torque;
                None: zeros, right for the paper's arm hanging down). The command hold
                and the monitor's torque filter start there: a torque filter starting at
                0 under a 30 N m gravity torque reads as a 30 N m step, which the
                momentum observer sees as a fault.
        """
        q0 = np.asarray(q0, dtype=float)
        s = self.systems
        nu = s["command_hold"].get_input_port().size()
        u0 = np.zeros(nu) if u0 is None else np.asarray(u0, dtype=float).reshape(nu)
        s["command_hold"].SetVectorState(
            s["command_hold"].GetMyMutableContextFromRoot(root_context), u0
        )
        s["position_hold"].SetVectorState(
            s["position_hold"].GetMyMutableContextFromRoot(root_context), q0
        )
        s["velocity"].set_initial_position(
            s["velocity"].GetMyMutableContextFromRoot(root_context), q0
        )
        s["controller_filter"].GetMyMutableContextFromRoot(root_context).SetDiscreteState(
            np.zeros(nv)
        )
        if "monitor_filter" in s:
            s["monitor_filter"].GetMyMutableContextFromRoot(root_context).SetDiscreteState(
                np.concatenate([q0, np.zeros(nv), u0])
            )


def add_sensing(
    builder, *, state, command, nq: int, nv: int, nu: int, config: SensingConfig
) -> Sensing:
    """Adds the sensing of ``config`` between the plant's ``state`` port and its readers.

    Args:
        builder: the DiagramBuilder.
        state: the plant's (true) state output port [q; v].
        command: the controller's output port (the commanded actuation, nu).
        nq, nv, nu: the plant's sizes (nq = nv: revolute and prismatic joints).
        config: a :class:`SensingConfig`.

    Returns:
        A :class:`Sensing` with ``controller_state`` (for the controller's estimated
        state), ``monitor_state`` and ``monitor_actuation`` (for the monitor) and
        ``commanded_actuation`` (the command held at ``rate``, for the actuators).
    """
    config.validate()
    h = 1.0 / config.rate
    add = builder.AddNamedSystem
    systems = {}
    select_q = add("select_positions", MatrixGain(np.hstack([np.eye(nq), np.zeros((nq, nv))])))
    builder.Connect(state, select_q.get_input_port())
    q_port = select_q.get_output_port()
    if config.ticks_per_revolution:
        encoders = add("encoders", RotaryEncoders([int(config.ticks_per_revolution)] * nq))
        builder.Connect(q_port, encoders.get_input_port())
        q_port = encoders.get_output_port()
    if config.position_noise > 0:
        q_port = _noisy(builder, "position_noise", q_port, nq, config.position_noise, h)
    hold = systems["position_hold"] = add("position_hold", ZeroOrderHold(h, nq))
    builder.Connect(q_port, hold.get_input_port())
    q_meas = hold.get_output_port()
    velocity = systems["velocity"] = add(
        "velocity_estimate",
        StateInterpolatorWithDiscreteDerivative(nq, h, suppress_initial_transient=True),
    )
    builder.Connect(q_meas, velocity.get_input_port())
    split = add("estimated_state", Demultiplexer([nq, nv]))
    builder.Connect(velocity.get_output_port(), split.get_input_port())
    v_hat = split.get_output_port(1)
    controller_filter = systems["controller_filter"] = add(
        "controller_velocity_filter", _low_pass(config.controller_cutoff, h, nv)
    )
    builder.Connect(v_hat, controller_filter.get_input_port())
    controller_state = add("controller_state", Multiplexer([nq, nv]))
    builder.Connect(q_meas, controller_state.get_input_port(0))
    builder.Connect(controller_filter.get_output_port(), controller_state.get_input_port(1))
    command_hold = systems["command_hold"] = add("command_hold", ZeroOrderHold(h, nu))
    builder.Connect(command, command_hold.get_input_port())
    u_meas = command_hold.get_output_port()
    if config.torque_noise > 0:
        u_meas = _noisy(builder, "torque_noise", u_meas, nu, config.torque_noise, h)
    measured = add("monitor_measurements", Multiplexer([nq, nv, nu]))
    builder.Connect(q_meas, measured.get_input_port(0))
    builder.Connect(v_hat, measured.get_input_port(1))
    builder.Connect(u_meas, measured.get_input_port(2))
    monitored = measured.get_output_port()
    if config.monitor_cutoff > 0:
        monitor_filter = systems["monitor_filter"] = add(
            "monitor_filter", _low_pass(config.monitor_cutoff, h, nq + nv + nu)
        )
        builder.Connect(monitored, monitor_filter.get_input_port())
        monitored = monitor_filter.get_output_port()
    to_monitor = add("monitor_signals", Demultiplexer([nq + nv, nu]))
    builder.Connect(monitored, to_monitor.get_input_port())
    return Sensing(
        controller_state=controller_state.get_output_port(),
        monitor_state=to_monitor.get_output_port(0),
        monitor_actuation=to_monitor.get_output_port(1),
        commanded_actuation=command_hold.get_output_port(),
        systems=systems,
    )


def _low_pass(cutoff: float, period: float, size: int) -> LinearSystem:
    """A discrete first-order low-pass y_k = a y_{k−1} + (1 − a) u_k, a = exp(−2π f_c h),
    state y_{k−1}: unit DC gain, its output includes the current sample."""
    a = float(np.exp(-2.0 * np.pi * cutoff * period))
    eye = np.eye(size)
    return LinearSystem(A=a * eye, B=(1 - a) * eye, C=a * eye, D=(1 - a) * eye, time_period=period)


def _noisy(builder, name, port, size, sigma, period):
    """``port`` + σ·N(0, 1), the noise drawn every ``period`` by a RandomSource."""
    source = builder.AddNamedSystem(
        f"{name}_source", RandomSource(RandomDistribution.kGaussian, size, period)
    )
    gain = builder.AddNamedSystem(f"{name}_gain", Gain(sigma, size))
    adder = builder.AddNamedSystem(name, Adder(2, size))
    builder.Connect(source.get_output_port(), gain.get_input_port())
    builder.Connect(port, adder.get_input_port(0))
    builder.Connect(gain.get_output_port(), adder.get_input_port(1))
    return adder.get_output_port()
