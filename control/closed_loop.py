"""The closed-loop period, once: sense -> calibrate -> control -> condition -> actuate -> advance.

:func:`period` composes the signal chain's steps (:func:`ballbeam.models.chain.chain_steps`, floats
or numpy arrays) with a controller, into the two functions every closed loop runs:

- ``decide(counts, ai_V, reference_m, excitation_V) -> (x_m, theta_rad, command_V, board_V)``: the
  calibration to metres and radians, the controller (plus any excitation), the motor volts over the
  amplifier's gain and the board's command limit and low-pass. The part a board's loop runs between
  its read and its write;
- ``run(x_true, theta_true, position_noise_V, angle_noise_rad, reference_m, excitation_V) ->
  (counts, ai_V, x_m, theta_rad, command_V, board_V, motor_V)``: the chain's sensors, ``decide``, and
  the converter and amplifier: one period of a twin, up to the plant (the caller advances it with
  ``motor_V``, plus the input noise and any computation delay).

Its users: :class:`ClosedLoop` (the 1 kHz twin of :func:`ballbeam.twin.sim.simulate`, the closed-loop
twin, identification's closed-loop fit) and :func:`ballbeam.twin.batch_loop.run_loop` (Monte Carlo and
the robustness studies over ``mujoco.batch``). The Gymnasium twins (``gym/_twin.py``) step the same
chain steps in the same order with the agent's action in the controller's place (the agent acts
between ``calibrate`` and ``condition``), and so does the rig's period (``hardware/period.py``, the
board's safety check after ``calibrate`` and its soft start before ``condition``).

:class:`ChainedPlant` is the plant behind the rig's signal chain as a board sees it:
:meth:`~ChainedPlant.sense` (encoder counts and analog-input volts of the plant's state),
:meth:`~ChainedPlant.actuate` (board output through the converter and the amplifier) and
:meth:`~ChainedPlant.advance` (one control period with a motor voltage held, plus the chain's input
noise). The virtual board is this half behind the board interface.

Any plant with ``reset(x_m, theta_rad)``, ``observe() -> (x, theta)`` and
``step(motor_V, push_N) -> (x, theta)`` will do (the twin's, the nonlinear and linear
models, identification's discretised model).
"""

from __future__ import annotations

from typing import Callable, NamedTuple

from ballbeam.models.chain import Chain, ChainConstants, ChainSteps, SignalChain

__all__ = ["Period", "period", "ChainedPlant", "ClosedLoop", "RECORD"]


class Period(NamedTuple):
    """The closed-loop period of :func:`period`: its controller half and the whole of it."""

    decide: Callable   #: (counts, ai_V, reference_m, excitation_V) -> (x_m, theta_rad, command_V, board_V)
    run: Callable      #: (x, theta, position_noise_V, angle_noise_rad, reference_m, excitation_V) -> 7 columns


def period(steps: ChainSteps, control: Callable, amplifier_gain) -> Period:
    """The closed-loop period over a chain's ``steps`` (its backend: floats or arrays) and
    ``control(x_m, theta_rad, reference_m) -> motor V``; ``amplifier_gain`` turns motor volts into
    the board's command. See the module's docstring."""
    sense, calibrate, condition, actuate = steps.sense, steps.calibrate, steps.condition, steps.actuate
    amp = amplifier_gain

    def decide(counts, ai_V, reference_m, excitation_V):
        x, th = calibrate(counts, ai_V)
        u = control(x, th, reference_m) + excitation_V
        return x, th, u, condition(u / amp)

    def run(x_true, theta_true, position_noise_V, angle_noise_rad, reference_m, excitation_V):
        counts, ai_V = sense(x_true, theta_true, position_noise_V, angle_noise_rad)
        x, th, u, b = decide(counts, ai_V, reference_m, excitation_V)
        b_out, motor_V = actuate(b)
        return counts, ai_V, x, th, u, b_out, motor_V

    return Period(decide, run)


class ChainedPlant:
    """A plant behind the rig's signal chain: what the board reads and what its output drives.

    Parameters
    ----------
    spec : RigSpec
    plant : object
        ``reset``, ``observe``, ``step`` (see the module's docstring).
    dt_s : float
        Control period (s).
    chain : Chain
        Which elements are on (the command path's: for :class:`ClosedLoop`).
    seed : int
        Seed of the chain's noise.
    noise_samples : int
        Noise is pre-drawn for this many samples and then repeats.
    constants : ChainConstants, optional
        The chain's numbers directly (then ``spec``, ``dt_s`` and ``chain`` are not read).
    sensor_gain_factor : float
        The plant's position sensor relative to the nominal one (the calibration keeps the nominal).
    """

    def __init__(self, spec, plant, dt_s: float, chain: Chain = Chain(), seed: int = 0,
                 noise_samples: int = 1 << 16, *, constants: ChainConstants | None = None,
                 sensor_gain_factor: float = 1.0):
        self.plant = plant
        c = ChainConstants.from_spec(spec, dt_s, chain) if constants is None else constants
        self.sc = SignalChain.from_constants(c, int(noise_samples), seed, sensor_gain_factor=sensor_gain_factor)

    def reset(self, x0_m: float = 0.0, theta0_rad: float = 0.0) -> None:
        """The plant at rest at (x0, theta0), the chain's filters settled there, the encoder at zero."""
        self.plant.reset(x0_m, theta0_rad)
        self.sc.reset(x0_m, theta0_rad)

    def sense(self) -> tuple[int, float]:
        """(encoder counts, analog-input volts) of the plant's state now; the next noise sample."""
        sc = self.sc
        if sc.k >= sc.n:
            sc.k = 0
        x, th = self.plant.observe()
        return sc.sense(x, th)

    def actuate(self, board_V: float) -> tuple[float, float]:
        """(board output after the converter, motor voltage after the amplifier) for a board command."""
        return self.sc.actuate(board_V)

    def advance(self, motor_V: float, push_N: float = 0.0) -> tuple[float, float]:
        """One control period with ``motor_V`` (plus the input noise of the sample sensed last) held."""
        return self.plant.step(motor_V + self.sc.input_noise(), push_N)


#: The columns :meth:`ClosedLoop.stepper` records, in order.
RECORD = ("x_true", "theta_true", "x", "theta", "command_V", "board_V", "u", "raw_ai_V", "raw_counts")


class ClosedLoop:
    """A runtime controller on a :class:`ChainedPlant`, one control period (:func:`period`) per step.

    After :meth:`reset`, :meth:`stepper` gives ``run(k0, k1)``: samples ``k0 .. k1 - 1`` of the
    given reference, excitation and push, their columns (:data:`RECORD`) written to
    ``record[c][k]``, the plant advanced one period after each. :func:`ballbeam.twin.sim.simulate`
    runs a whole run in one call; a live twin runs ``k = 0`` of one-sample lists (:meth:`step_one`).

    Parameters
    ----------
    controller : Controller
        ``reset()`` and ``step(x_m, theta_rad, reference_m) -> V``.
    rig : ChainedPlant
        The plant and its chain; the command path (limit, low-pass) is the chain's too.
    """

    def __init__(self, controller, rig: ChainedPlant):
        self.controller = controller
        self.rig = rig
        self._one = None

    def reset(self, x0_m: float = 0.0, theta0_rad: float = 0.0) -> None:
        """Start over from rest at (x0, theta0): the controller, the plant and the chain (its filters).
        Steppers made before a reset are stale: make new ones."""
        self.controller.reset()
        self.rig.reset(x0_m, theta0_rad)
        self._one = None

    def step_one(self, reference_m: float, excitation_V: float = 0.0, push_N: float = 0.0) -> tuple:
        """One sample: the :data:`RECORD` columns of this sample as a tuple; then the plant advances.
        The noise repeats after the chain's ``noise_samples``."""
        if self._one is None:
            io = ([0.0], [0.0], [0.0])
            rec = [[0.0] for _ in RECORD]
            self._one = (io, rec, self.stepper(*io, rec))
        (ref, exc, push), rec, run = self._one
        sc = self.rig.sc
        if sc.k >= sc.n:
            sc.k = 0
        ref[0], exc[0], push[0] = reference_m, excitation_V, push_N
        run(0, 1)
        return tuple(c[0] for c in rec)

    def stepper(self, reference_m, excitation_V, push_N, record, *, estimates=None, extras=None):
        """``run(k0, k1)``: samples ``k0 .. k1 - 1`` over indexable ``reference_m``, ``excitation_V``,
        ``push_N`` (per sample) and ``record`` (9 lists, the :data:`RECORD` columns, written at ``k``);
        the plant advanced one period after each. Call after :meth:`reset`.

        ``estimates``: a pair ``(values, rows)``: ``rows.append(values())`` after each sample's
        control step (the controller's estimates). ``extras``: a pair ``(values, rows)``:
        ``rows.append(values())`` before each sample (a plant's extra columns). One loop body for a
        whole run and for a live twin's single sample (:meth:`step_one`); the period is :func:`period`'s."""
        rig = self.rig
        sc = rig.sc
        run_period = period(sc.steps, self.controller.step, sc.constants.amplifier_gain).run
        pos_n, ang_n, in_n = sc.position_noise_V, sc.angle_noise_rad, sc.input_noise_V
        pstep = rig.plant.step
        ref_l, exc_l, push_l = reference_m, excitation_V, push_N
        cxt, ctht, cx, cth, ccmd, cb, cu, cai, ccnt = record
        est_values, est_rows = estimates if estimates is not None else (None, None)
        ext_values, ext_rows = extras if extras is not None else (None, None)
        state = list(rig.plant.observe())

        def run(k0: int, k1: int) -> None:
            xt, tht = state
            j = sc.k                     # the noise's sample
            for k in range(k0, k1):
                if ext_values is not None:
                    ext_rows.append(ext_values())
                counts, v_ai, x_meas, th_meas, u_cmd, b_out, u_motor = run_period(
                    xt, tht, pos_n[j], ang_n[j], ref_l[k], exc_l[k])
                if est_values is not None:
                    est_rows.append(est_values())
                cxt[k] = xt
                ctht[k] = tht
                xt, tht = pstep(u_motor + in_n[j], push_l[k])
                j += 1
                cx[k] = x_meas
                cth[k] = th_meas
                ccmd[k] = u_cmd
                cb[k] = b_out
                cu[k] = u_motor
                cai[k] = v_ai
                ccnt[k] = counts
            sc.k = j
            state[0], state[1] = xt, tht

        return run
