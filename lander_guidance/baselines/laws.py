"""The guidance laws by name, for the offline flights (``lander robustness``), ``lander run``/``campaign --law`` and
the guidance node's ``law`` parameter: the trained network and the baselines of this package."""
from __future__ import annotations

from typing import Callable

from lander_sim.dispersions import DispersionSet
from lander_sim.problems import Problem

LAWS = ('dnn', 'zem-zev', 'mpc', 'convex')
CONVEX_PROBLEMS = ('ssc-moc',)  # lossless convexification is written for the mass-optimal SSC
STATEFUL_LAWS = ('mpc', 'convex')  # they keep a plan and count control periods: one fresh policy per landing


def check_law(law: str, *, problem: str) -> str:
    """``law`` itself; ValueError naming an unknown law, or convex outside SSC-MOC."""
    if law not in LAWS:
        raise ValueError(f'unknown guidance law {law!r}; known: {", ".join(LAWS)}')
    if law == 'convex' and problem not in CONVEX_PROBLEMS:
        raise ValueError(f'the convex law is for {", ".join(CONVEX_PROBLEMS)} only, not {problem}')
    return law


def parse_laws(text: str, *, problem: str) -> tuple[str, ...]:
    """'dnn,zem-zev' -> ('dnn', 'zem-zev'); ValueError naming an unknown law, or convex outside SSC-MOC."""
    laws = tuple(part.strip() for part in text.split(',') if part.strip())
    unknown = [law for law in laws if law not in LAWS]
    if unknown or not laws:
        raise ValueError(f'unknown guidance law(s) {", ".join(unknown) or repr(text)}; known: {", ".join(LAWS)}')
    for law in laws:
        check_law(law, problem=problem)
    if len(set(laws)) != len(laws):
        raise ValueError(f'a law named twice in {text!r}')
    return laws


def keeps_landing_state(*, law: str, compensated_delay_s: float = 0.0,
                        navigation_filter: DispersionSet | None = None, thrust_margin: float = 0.0,
                        thrust_margin_rule: str = 'stateless', thrust_estimate: DispersionSet | None = None,
                        terminal_radius_tu: float = 0.0, terminal_hold: bool = False,
                        terminal_reach_s: float = 0.0, terminal_decay_per_s: float = 0.0,
                        terminal_stall_s: float = 0.0, fallback_model: str = '') -> bool:
    """Whether ``make_policy`` with these settings gives a policy that keeps state over a landing (a plan, the
    commands in flight, a filter's estimate, a thrust estimate, the phase of the final-burn margin, the terminal
    regulator's held share or its reach, the domain guard's choice), so that a caller flying several landings needs
    a fresh one for each."""
    return (law in STATEFUL_LAWS or bool(compensated_delay_s) or navigation_filter is not None or bool(fallback_model)
            or thrust_estimate is not None or (bool(thrust_margin) and thrust_margin_rule == 'final-burn')
            or (bool(terminal_radius_tu) and (bool(terminal_hold) or bool(terminal_reach_s)
                                              or bool(terminal_stall_s))))


def make_policy(*, law: str, problem: Problem, dnn: Callable | None, optimal, control_rate_hz: float,
                thrust_margin: float = 0.0, compensated_delay_s: float = 0.0,
                navigation_filter: DispersionSet | None = None, thrust_margin_rule: str = 'stateless',
                terminal_radius_tu: float = 0.0, thrust_estimate: DispersionSet | None = None,
                terminal_hold: bool = False, thrust_estimate_delay_s: float | None = None,
                terminal_reach_s: float = 0.0, terminal_decay_per_s: float = 0.0, terminal_stall_s: float = 0.0,
                terminal_stall_radius_tu: float = 0.0, terminal_reach_pace_s: float = 0.0,
                fallback_model: str = '', fallback_radius_tu: float = 0.0,
                fallback_window_s: float = 0.0) -> Callable:
    """A fresh policy of ``law`` for one landing, SI state -> control (the stateful laws keep their plan; ``dnn``,
    the loaded network, keeps none). MPC starts from ``optimal``, the extremal from the true initial state, when
    there is one (None: it solves its first plan itself); ``control_rate_hz`` [Hz] is the rate it is called at.
    ``thrust_margin`` (a fraction of the thrust): the DNN flown with that margin on its final burn
    (``learning.margin.ThrustMarginPolicy``; 0: the network itself), by ``thrust_margin_rule``: 'stateless' (that
    one) or 'final-burn' (``learning.final_burn.FinalBurnMarginPolicy``, latched over the landing, its stop band half
    the problem's position tolerance; a fresh one per landing); ``compensated_delay_s`` [s], the known state
    latency plus control delay: the law (any law: the DNN and the baselines alike) asked at the state predicted that
    far ahead (``learning.prediction.DelayCompensatedPolicy``, a fresh one per landing; 0: off); ``navigation_filter``, the
    dispersion set the navigation filter is designed for (its ``navigation_sigma`` [SI] the measurement noise, its
    thrust, mass, steering, gravity and Isp σ the process noise): the DNN asked at the filtered state, which the
    compensation then predicts ahead (``learning.filtering.NavigationFilterPolicy``, a fresh one per landing;
    None: off); ``terminal_radius_tu`` [tolerance units]: the network handing over to a linear-quadratic regulator
    about hover at the target within that distance of it (``learning.terminal.TerminalHandoverPolicy``, stateless,
    asked at the state the filter and the compensation give; 0: off), with ``terminal_hold`` its share of the command
    never decreasing over the landing (stateful: a fresh one per landing; False: stateless) and with
    ``terminal_reach_s`` [s] the regulator taking the landing over from the first state its own model lands within
    that time (the reach, ``learning.terminal``; stateful; 0: off) and with ``terminal_reach_pace_s`` [s] the reach
    flown by a regulator with that attitude pace (its angular-rate weight relaxed so that one tolerance unit of
    attitude is worth nulling in that time; the radius's blend keeps Bryson's; ``learning.terminal``, "The attitude
    pace"; 0: Bryson's weights throughout), with ``terminal_decay_per_s`` [1/s] the
    regulator's gain designed for that degree of stability (its closed-loop eigenvalues within exp(−α T); 0: the
    Bryson design alone) and with ``terminal_stall_s`` [s] the regulator taking the landing over from the first
    state within ``terminal_stall_radius_tu`` of the target whose closest approach has not improved for that long
    (the stall, ``learning.terminal``; stateful; 0: off); ``fallback_model``, a problem whose shipped network (or
    a model directory) flies a landing that starts farther than ``fallback_radius_tu`` [tolerance units] from the
    network's data domain, decided on the mean state shown over the first ``fallback_window_s`` [s]
    (``learning.domain_guard.DomainGuardPolicy``; stateful; '': off), the guard choosing between the network's own
    chain (its terminal regulator, the QUAD's thrust estimate, its margin) and the fallback's (the same regulator
    settings, no margin), the delay compensation, the lander's thrust estimate and the filter wrapping both;
    ``thrust_estimate``, the
    dispersion set the thrust estimate is designed for (its thrust, mass, Isp and gravity σ the prior, its navigation
    σ of the velocities and the mass the noise), paired over ``thrust_estimate_delay_s`` [s] of known latency plus
    delay (None: ``compensated_delay_s``): the thrust acceleration estimated from the states shown and the commands
    given (``learning.thrust_estimate``, a fresh one per landing; None: off). On the QUAD the network's thrust is
    divided by it and, on the time-optimal problem, the network asked at the state whose braking matches it; on a
    lander (``learning.lander_thrust_estimate``) the chain inside the filter (compensation, margin, regulator,
    network) is shown the mass whose nominal engine is the estimated one, the filter the mass as shown. ValueError for any of them but the
    compensated delay on another law, or for a bad setting."""
    check_law(law, problem=problem.name)
    from lander_guidance.learning.final_burn import check_margin_rule

    check_margin_rule(thrust_margin_rule)
    if terminal_hold and not terminal_radius_tu:
        raise ValueError('the terminal hold needs a terminal radius')
    if terminal_reach_s and not terminal_radius_tu:
        raise ValueError('the terminal reach needs a terminal radius')
    if terminal_reach_pace_s and not terminal_reach_s:
        raise ValueError('the terminal reach pace needs a terminal reach')
    if terminal_decay_per_s and not terminal_radius_tu:
        raise ValueError('the terminal decay rate needs a terminal radius')
    if terminal_stall_s and not terminal_radius_tu:
        raise ValueError('the terminal stall needs a terminal radius')
    if (fallback_radius_tu or fallback_window_s) and not fallback_model:
        raise ValueError('a fallback radius and window need a fallback model')
    if (thrust_margin or navigation_filter is not None or terminal_radius_tu
            or thrust_estimate is not None or fallback_model) and law != 'dnn':
        raise ValueError(f'a thrust margin, a navigation filter, a terminal regulator, a thrust estimate and a '
                         f'fallback network are settings of the dnn law, not of {law}')
    if law != 'dnn':
        baseline = _baseline_policy(law=law, problem=problem, optimal=optimal, control_rate_hz=control_rate_hz)
        if not compensated_delay_s:
            return baseline
        from lander_guidance.learning.prediction import DelayCompensatedPolicy

        return DelayCompensatedPolicy(policy=baseline, model=problem.model, delay_s=compensated_delay_s,
                                      control_rate_hz=control_rate_hz)
    if dnn is None:
        raise ValueError('the dnn law needs its loaded network')
    estimator, lander_estimate = None, False
    if thrust_estimate is not None:
        from lander_guidance.learning.lander_thrust_estimate import is_lander
        from lander_guidance.learning.thrust_estimate import make_thrust_estimate

        estimate = dict(problem=problem, dispersions=thrust_estimate, control_rate_hz=control_rate_hz,
                        delay_s=compensated_delay_s if thrust_estimate_delay_s is None else thrust_estimate_delay_s)
        lander_estimate = is_lander(problem.model)  # the lander's correction wraps the compensation, below

    def network_chain(network: Callable, *, own: bool) -> Callable:
        """The network with its terminal regulator and, where it is the problem's ``own`` network, the QUAD's thrust
        estimate and the final-burn margin (the fallback has neither: the guard takes only landers, and the margin
        is made for the network's burn)."""
        nonlocal estimator
        policy = network
        if terminal_radius_tu:
            from lander_guidance.learning.terminal import TerminalHandoverPolicy

            policy = TerminalHandoverPolicy(policy=policy, problem=problem, control_rate_hz=control_rate_hz,
                                            radius_tu=terminal_radius_tu, hold=terminal_hold,
                                            reach_horizon_s=terminal_reach_s, decay_rate_per_s=terminal_decay_per_s,
                                            stall_s=terminal_stall_s, stall_radius_tu=terminal_stall_radius_tu,
                                            reach_pace_s=terminal_reach_pace_s)
        if own and thrust_estimate is not None and not lander_estimate:
            estimator, policy = make_thrust_estimate(policy=policy, **estimate)
        if own and thrust_margin and thrust_margin_rule == 'final-burn':
            from lander_guidance.learning.final_burn import FinalBurnMarginPolicy

            policy = FinalBurnMarginPolicy(policy=policy, model=problem.model, margin=thrust_margin,
                                           stop_band_m=problem.tolerances.position_m / 2.0)
        elif own and thrust_margin:
            from lander_guidance.learning.margin import ThrustMarginPolicy

            policy = ThrustMarginPolicy(policy=policy, model=problem.model, margin=thrust_margin)
        return policy

    policy = network_chain(dnn, own=True)
    if fallback_model:
        from lander_guidance.learning.domain_guard import DomainGuardPolicy, load_fallback

        policy = DomainGuardPolicy(primary=policy, fallback=network_chain(load_fallback(fallback_model, like=dnn),
                                                                          own=False),
                                   problem=problem, radius_tu=fallback_radius_tu, control_rate_hz=control_rate_hz,
                                   window_s=fallback_window_s)
    if compensated_delay_s:
        from lander_guidance.learning.prediction import DelayCompensatedPolicy

        policy = DelayCompensatedPolicy(policy=policy, model=problem.model, delay_s=compensated_delay_s,
                                        control_rate_hz=control_rate_hz)
    if thrust_estimate is not None and lander_estimate:  # inside the filter, which sees the mass as shown
        estimator, policy = make_thrust_estimate(policy=policy, **estimate)
    if navigation_filter is not None:
        from lander_guidance.learning.filtering import NavigationFilterPolicy

        policy = NavigationFilterPolicy(policy=policy, model=problem.model, dispersions=navigation_filter,
                                        control_rate_hz=control_rate_hz, delay_s=compensated_delay_s)
    if estimator is not None:
        from lander_guidance.learning.thrust_estimate import ThrustEstimatingPolicy

        policy = ThrustEstimatingPolicy(policy=policy, estimator=estimator)
    return policy


def _baseline_policy(*, law: str, problem: Problem, optimal, control_rate_hz: float) -> Callable:
    """A fresh ZEM/ZEV, MPC or convex policy (``make_policy``'s baselines, as they are given the state)."""
    if law == 'zem-zev':
        from lander_guidance.baselines.zem_zev import ZemZevPolicy

        return ZemZevPolicy(problem=problem)
    if law == 'mpc':
        from lander_guidance.baselines.mpc import MpcGuidance

        return MpcGuidance(problem=problem, control_rate_hz=control_rate_hz, initial_solution=optimal)
    from lander_guidance.baselines.convex import ConvexGuidance

    return ConvexGuidance(problem=problem, control_rate_hz=control_rate_hz)
