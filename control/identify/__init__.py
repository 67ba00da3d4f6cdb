"""System identification of the rig from a run (Ch. 5): grey box, structured and black box.

Data are plain arrays sampled evenly: time ``t`` (s), the voltage into the plant ``u`` (V),
the measured ball position ``x`` (m) and beam angle ``theta`` (rad), and for closed-loop runs
the excitation ``e`` (V) added to the controller's output. :func:`identify` returns an
:class:`IdentificationResult` with the continuous-time ``A``, ``B`` in the physical state
basis ``[x, x_dot, theta, theta_dot]``, the estimates' standard errors and the fit per output.

How the plant is estimated
--------------------------
The model's kinematic rows are fixed (``x' = x_dot``, ``theta' = theta_dot``), so the plant
splits into a ball block (states x, x_dot, driven by theta) and a beam block (theta,
theta_dot, driven by x and u). Each block is fitted by prediction error with the *measured*
output of the other block as its input ("decoupled" prediction error): the beam block sees
the logged voltage and ball position, the ball block the logged angle. Neither block is
unstable on its own (the instability of the open loop lives in the coupling), so the same
estimator works for open-loop twin runs, for state feedback and for observer-based loops
(Sec. 5.3-5.5) without knowing the controller. Each block has an ARMAX-type disturbance
model ``a(q) y = b_u(q) u + b_o(q) y_other + c(q) w`` whose ``c`` (a stable second-order
polynomial, two parameters) is estimated with the dynamics, so unmeasured input noise is
whitened like a Kalman predictor would (``noise="oe"`` fixes ``c = a``: output error; the
default "auto" uses output error for the ball block and the estimated ``c`` for the beam).
Initial conditions and a constant bias per block (sensor offset, amplifier offset) enter
linearly and are projected out (variable projection). The criterion is minimised by
``scipy.optimize.least_squares``; standard errors are ``sqrt(diag(s^2 (J^T J)^-1))`` from its
Jacobian. The continuous-time blocks are discretised exactly: zero-order hold for ``u``
(what the board does), first-order hold for the measured, smooth coupling signals.

Methods
-------
``grey``
    The physical parameters: rolling factor ``rf`` (``A[1,2] = g/rf``), ``J_bm``, motor
    damping ``b`` and ``K/R``, given g, the ball's mass M and ``Ke``: ``A[3,0] = M g/J_bm``,
    ``A[3,3] = -((K/R) Ke + b)/J_bm``, ``B[3] = (K/R)/J_bm``; and the coupling length ``c``
    of a ball whose centre rides above the hinge axis, ``rf x'' = g theta - c theta''``
    (``c = d + 2/5 Rb^2/a1``, d the centre's height above the axis; 13.9 mm in the MJCF
    model), which puts ``A[1,j] = -c A[3,j]/rf`` (j = 0, 3) and ``B[1] = -c B[3]/rf`` into the
    ball row. The ball block is fitted in its direct form ``x = g/(rf s^2) theta_e - (c/rf)
    theta`` (no beam parameters in it), by default with the exact kinematics ``theta_e =
    sin(theta) + x theta'^2/g`` (``ball_model``). All five are identifiable from closed-loop
    data; any can be fixed (``c = 0`` is the thesis' 4-state structure).
``structured``
    idss-style: every entry of rows 1 and 3 of A and B free (10 entries), the rest fixed.
``black``
    A subspace estimate (PI-MOESP, implemented here with numpy) of order 4: in closed loop
    the joint input-output system from ``e`` to ``(x, theta, u)``, from which the plant
    follows without knowing the controller (for state feedback this is the thesis'
    ``A = A_cl + B k``, eq. 5.5); in open loop ``u -> (x, theta)``. It is converted to
    continuous time, transformed into the physical basis ``[x, x', theta, theta']`` with
    ``T^-1 = [C_x; C_x A; C_theta; C_theta A]`` (possible because both outputs are
    positions), then refined by the same prediction error with rows 1 and 3 of A and B[0],
    B[1], B[3] free (11 entries; B[2] = 0, see ``_black``). Each block's refinement starts
    from the better (by output error) of the subspace estimate and a state-variable-filter
    equation-error estimate (``_svf_estimate``): with the runtime controller's filters and
    the sensor and command filters in the loop the closed loop is of higher order than 4,
    and the order-4 subspace estimate is then often far off (on twin data it is never the
    better start).

``ball`` (:func:`identify_ball`, :mod:`.ball`)
    The ball row alone, from the beam angle to the ball position, for any lab's log (no voltage needed):
    ``x'' = k sin(alpha - alpha0) - c x'`` (a delay, a position term where the data need it) by the
    prediction error of a steady-state Kalman predictor (innovations form), which works on the unstable ball
    in open or closed loop; the held-out k-step-ahead prediction fit, beside the same predictor without the
    angle.

Every result carries ``warnings`` (:mod:`.checks`): a fit under 50 %, a parameter outside its physical range,
a parameter the log does not determine, a log too slow for the model; numerical failures inside a method are
an :class:`IdentificationError` (one line).

sippy-unipi (PARSIM-K) was not used: the joint input-output form makes a plain open-loop
subspace method consistent on closed-loop data, and PI-MOESP is 60 lines of numpy.

Fit and coherence
-----------------
:func:`fit_percent` is Ch. 5's ``100 (1 - |y - yhat| / |y - mean(y)|)``. The fit of a result
is a *simulation*: with the feedback gain (``u = -K x + e``) the identified closed loop is
simulated from ``e`` (and the reference), with a runtime controller object the loop is
simulated step by step with it (and with a :class:`LoopChain`, with the position sensor's
low-pass and the command path the controller sees on the rig; with ``friction`` the plant is the
grey box as fitted, :class:`~.plant.GreyPlant`, friction and exact ball kinematics included); with
neither, each block is simulated from the other's measured output. With ``friction`` every one of these
simulations runs the grey box with its friction (:class:`~.plant.GreyPlant`, :func:`~.simulation.
simulate_grey_state_feedback`, the beam block's Coulomb law), and the linear model's fit by the same
simulation is reported beside it. Where a closed-loop log has noise inside the loop and a small excitation
no free run follows it: benchmarks/study_identify_ceiling.py measures that ceiling.
:func:`fit_ceiling_percent` is the fit a perfect model reaches through white measurement noise,
``100 (1 - sigma_n / std(y))``. :func:`coherence` follows MATLAB mscohere (symmetric Hann window of 1024, 75 %
overlap, no detrending) with the window halved until Welch's averaging has 8 segments or more: with one the
coherence is 1 whatever the signals; a log too short for a 64-sample window gets none.

The package: :mod:`.data` (preparing a run, fit measures, coherence), :mod:`.ball` (the ball row),
:mod:`.checks` (the warnings), :mod:`.chain`
(:class:`LoopChain`), :mod:`.blocks` (the decoupled block fits), :mod:`.simulation`
(closed-loop and decoupled simulation, :func:`validate`), :mod:`.plant` (the grey box with friction as a plant), :mod:`.subspace` (PI-MOESP),
:mod:`.methods` (grey, structured, black; :func:`identify`), :mod:`.result` and
:mod:`.overlay` (the spec overlay).
"""

from .data import (STATES, MIN_SAMPLES, GREY_PARAMETERS, SPEC_GREY_PARAMETERS, IdentificationError, IdData,
                   prepare_data, fit_percent, fit_ceiling_percent, coherence)
from .chain import LoopChain
from .blocks import _c2d, grey_entries  # noqa: F401  (_c2d: tested directly)
from .result import IdentificationResult
from .simulation import simulate_closed_loop, validate
from .subspace import moesp
from .methods import identify
from .ball import BallOptions, BallResult, identify_ball
from .overlay import overlay_values, overlay_text, ball_overlay_text

__all__ = ["IdentificationError", "IdData", "IdentificationResult", "prepare_data", "identify",
           "fit_percent", "coherence", "simulate_closed_loop", "validate", "overlay_values", "overlay_text",
           "GREY_PARAMETERS", "SPEC_GREY_PARAMETERS", "MIN_SAMPLES", "STATES", "LoopChain",
           "fit_ceiling_percent", "moesp", "grey_entries", "identify_ball", "BallOptions", "BallResult",
           "ball_overlay_text"]
