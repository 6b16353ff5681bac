"""The compiled fixed-step integrators of the indirect method (``optimal.kernels``).

References: the order of a Runge-Kutta method shows in how its error falls when the step is halved
(2^p for order p), measured against the same method on a 64 times finer grid; one step across a kink of
the saturated control, which the kernel splits at the kink, must agree with many small steps.
"""
import numpy as np
import pytest

from lander_guidance.optimal.kernels import INTEGRATORS, kernels_for
from lander_guidance.optimal.shooting import ShootingConfig
from lander_sim.problems import get_problem

QUAD = get_problem('quad-qc').model
SSC = get_problem('ssc-moc').model

# A QUAD-QC state-costate (model units = SI) one step before the end of an extremal, where the
# unconstrained u2 falls through its lower bound -1 at about 95 % of a step of DT_AT_KINK seconds.
NEAR_SATURATION = np.array([1.4133443155868116e-05, 0.0008366494469409596, -0.0031388585725967803,
                            -0.12647940175516398, 0.02348067433855155, 3.9831284645153757,
                            15.114757693641021, -4.166860802660747, -38.61740162820367,
                            3.0991717672100325])
DT_AT_KINK = 0.013215557569803485
# An SSC state-costate (model units) where the mass-optimal (α = 1) thrust switches off: σ falls from
# 1.1e-3 through 0 at about 0.008 model time units (the state of an extremal's switch, perturbed by 1e-7).
SSC_NEAR_SWITCH = np.array([-0.021158588688907853, 0.4909362380971722, -0.06727382644989788,
                            -0.46089527367844196, 1.124274186783495, -0.0136202019820936,
                            0.013062107292598251, -0.016614028512875956, -0.031449753541968786,
                            0.033665412864296695])

QUAD_KERNELS = {name: kernels_for(QUAD, name) for name in INTEGRATORS}


def _smooth_start():
    """The start of NEAR_SATURATION's step, 0.05 s earlier: over 0.04 s no control meets a bound."""
    return QUAD_KERNELS['rk8'].propagate(NEAR_SATURATION, -0.05, 64, 0.0)[:10]


@pytest.mark.parametrize(('integrator', 'order', 'coarse'), [('rk4', 4, 4), ('rk8', 8, 1)])
def test_the_steppers_converge_at_their_order(integrator, order, coarse):
    """Errors of ``coarse`` and 2 ``coarse`` steps over 0.04 s (both well above rounding)."""
    kernels = QUAD_KERNELS[integrator]
    start, duration = _smooth_start(), 0.04
    grid = kernels.sample(start, duration, 64, 0.0, 1)
    switching = np.array([kernels.switching(row, 0.0) for row in grid])
    assert np.all(np.sign(switching) == np.sign(switching[0])), 'the arc must not meet a control bound'
    reference = kernels.propagate(start, duration, 256, 0.0)
    errors = [np.abs(kernels.propagate(start, duration, steps, 0.0) - reference).max()
              for steps in (coarse, 2 * coarse)]
    measured = np.log2(errors[0] / errors[1])
    # an observed order within one of the nominal one (measured: 3.9 and 7.9)
    assert order - 1.0 < measured < order + 1.0, (errors, measured)


def test_a_step_across_a_saturation_is_split_at_the_kink():
    """One rk8 step of 400 lengths around the kink against 64 steps of the same length. Regression: the
    root finder used to stall when a switching function evaluated to exactly 0.0 on its low side,
    returning the far end of its bracket; 6 of these 400 steps then missed by up to 1.1e-8 (measured
    now: at most 4.6e-10, median 2.4e-10, the error of a single 8th-order step of this length)."""
    kernels = QUAD_KERNELS['rk8']
    assert kernels.switching(NEAR_SATURATION, 0.0)[2] > 0.0
    assert kernels.switching(kernels.propagate(NEAR_SATURATION, DT_AT_KINK, 64, 0.0), 0.0)[2] < 0.0
    errors = []
    for duration in DT_AT_KINK * np.linspace(0.97, 1.5, 400):
        one = kernels.propagate(NEAR_SATURATION, duration, 1, 0.0)
        many = kernels.propagate(NEAR_SATURATION, duration, 64, 0.0)
        errors.append(np.abs(one - many).max())
    assert max(errors) < 2e-9, (max(errors), int(np.sum(np.array(errors) >= 2e-9)))


def test_a_step_across_a_thrust_switch_ends_its_first_arc_past_the_switch():
    """α = 1: the thrust is held at its arc's bang-bang value within a step, so the sub-step that reaches a
    switch must end just past it, where the next arc's value is read. One RK4 step of 200 lengths across the
    switch against 64 steps: measured at most 9.9e-14. Before, 87 of them missed by more than 1e-11 (up to
    3.6e-7: the stalled bracket, above); ending on the surface instead of past it missed in 157 (up to 4.6e-3:
    the old arc's thrust read on the surface and held for the rest of the step)."""
    kernels = kernels_for(SSC, 'rk4')
    assert kernels.switching(SSC_NEAR_SWITCH, 1.0)[0] > 0.0
    assert kernels.switching(kernels.propagate(SSC_NEAR_SWITCH, 0.0105, 64, 1.0), 1.0)[0] < 0.0
    errors = [np.abs(kernels.propagate(SSC_NEAR_SWITCH, duration, 1, 1.0)
                     - kernels.propagate(SSC_NEAR_SWITCH, duration, 64, 1.0)).max()
              for duration in np.linspace(0.0105, 0.0215, 200)]
    assert max(errors) < 1e-11, (max(errors), int(np.sum(np.array(errors) >= 1e-11)))


def test_an_unknown_integrator_is_refused():
    with pytest.raises(ValueError, match='unknown integrator'):
        kernels_for(QUAD, 'euler')
    with pytest.raises(ValueError, match='unknown integrator'):
        ShootingConfig(integrator='rk5')
