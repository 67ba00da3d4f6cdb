"""The batched closed loop's parts: the delay line against a reference queue, the friction
mapping against the compiled model, the physics step's check."""

from collections import deque

import numpy as np
import pytest

from ballbeam.models.spec import load_spec
from ballbeam.twin.batch_loop import BatchRig, DelayLine, LoopOptions, RigDraws, substeps

#: the physics step of the bundled spec (sampling.physics_dt_s), every plant's default
PHYSICS_DT_S = load_spec().sampling.physics_dt_s


def _queues(delays):
    return [deque([0.0] * d) for d in delays]


def _push(queues, u):
    out = []
    for q, v in zip(queues, u):
        q.append(v)
        out.append(q.popleft())
    return np.array(out)


def test_the_delay_line_returns_the_input_of_d_periods_ago():
    rng = np.random.default_rng(0)
    delays = np.array([0, 1, 3, 5])
    line, ref = DelayLine(delays), _queues(delays)
    for _ in range(12):
        u = rng.standard_normal(4)
        assert np.array_equal(line.push(u), _push(ref, u))


def test_a_longer_delay_on_some_lines_keeps_the_others_history():
    rng = np.random.default_rng(1)
    line, ref = DelayLine(np.array([1, 2, 0])), _queues([1, 2, 0])
    for _ in range(5):
        u = rng.standard_normal(3)
        line.push(u)
        _push(ref, u)
    line.set_delay([2], [4])          # sim 2 restarts with 4 periods; 0 and 1 go on
    ref[2] = deque([0.0] * 4)
    for _ in range(8):
        u = rng.standard_normal(3)
        assert np.array_equal(line.push(u), _push(ref, u))
    ids = np.array([0, 2])            # a push for some sims only advances their clocks alone
    u = rng.standard_normal(2)
    want = _push([ref[0], ref[2]], u)
    assert np.array_equal(line.push(u, ids), want)


def test_a_rig_at_the_specs_friction_is_the_compiled_model(spec):
    from ballbeam.models.friction import FrictionLaw
    law = FrictionLaw.from_spec(spec)
    one = np.ones(3)
    draws = RigDraws(one, one, one, one, law.coulomb_positive_N_m * np.array([1.0, 1.5, 0.5]),
                     law.coulomb_negative_N_m * np.array([1.0, 0.5, 1.5]))
    rig = BatchRig(spec, draws, 1e-3, LoopOptions())
    ix = rig.ix
    loss = rig.batch.expand("dof_frictionloss")[:, ix.hinge_dof]
    applied = rig.batch.bind("qfrc_applied")[:, ix.hinge_dof]
    assert loss[0] == rig.model.dof_frictionloss[ix.hinge_dof] and applied[0] == 0.0
    # the others: symmetric level (c+ + c-)/2 and the change of -(c+ - c-)/2 from the compiled law
    cp, cn = draws.coulomb_pos_N_m, draws.coulomb_neg_N_m
    np.testing.assert_allclose(loss, 0.5 * (cp + cn), rtol=1e-12)
    np.testing.assert_allclose(applied, -0.5 * (cp - cn) - law.bias_N_m, rtol=1e-12)
    assert rig.physics_dt_s == PHYSICS_DT_S and rig.nsub == round(1e-3 / PHYSICS_DT_S)


def test_the_physics_step_must_divide_the_control_period():
    assert substeps(1e-3, 2.5e-4) == 4 and substeps(1e-3, 1e-3) == 1
    with pytest.raises(ValueError, match="whole number"):
        substeps(1e-3, 3e-4)
