"""The DNN's corrections to fly under the documented default dispersion set, per problem: the options measured to
hold issue 14's targets at ×1 (RESULTS.md, "Where issue 14's targets stand"; ``lander_sim.dispersions.DEFAULT_SETS``).

Each problem's entry names the DNN law's options as ``lander robustness`` and ``lander campaign`` take them
(``--flight-options`` sets them all) and, for the default set, as ``dnn_node`` parameters
(``config/flight/<problem>.yaml``, a parameter file given after the problem's own). Where none is named the bare
network holds (SSC-QC, RWSC-QC). The filter and the thrust estimate are designed for the default set itself, the
delay compensation is its latency plus delay: a vehicle whose errors are not the default set's needs its own set,
given as a YAML file (``docs/robustness.md``).
"""
from __future__ import annotations

from dataclasses import dataclass, fields

from lander_sim.problems import Problem


@dataclass(frozen=True, kw_only=True)
class FlightOptions:
    """The DNN law's options of one problem (``baselines.laws.make_policy``'s, as the command line names them)."""

    compensate_delay: bool = False  # the state predicted over the set's latency plus delay
    filter_navigation: bool = False  # the navigation filter designed for the set
    estimate_thrust: bool = False  # the thrust acceleration estimated in flight (the QUAD; the landers' own estimate)
    terminal_radius_tu: float = 0.0  # [tolerance units] the terminal regulator's radius (0: off)
    terminal_reach_s: float = 0.0  # [s] the terminal regulator's reach horizon (learning.terminal; 0: off)
    terminal_reach_pace_s: float = 0.0  # [s] the reach's attitude pace (learning.terminal; 0: Bryson's weights)
    thrust_margin: float = 0.0  # [fraction of the maximum thrust] the landers' final-burn reserve (0: off)
    margin_rule: str = 'stateless'  # how the margin is flown ('final-burn': latched over the final burn)
    fallback_model: str = ''  # the network flown from outside the DNN's data domain (learning.domain_guard; '': off)
    fallback_radius_tu: float = 0.0  # [tolerance units] the domain's radius about the walk starts' pinned states
    fallback_window_s: float = 0.0  # [s] the start of the landing whose mean state decides (0: the first state)

    def node_parameters(self, *, problem: Problem) -> dict:
        """These options as ``dnn_node`` parameters for the problem's default set, every one of them (an option that
        is off at its off value), so that the file given last sets them all."""
        from lander_sim.dispersions import default_dispersions

        dispersions = default_dispersions(problem)
        delay_s = dispersions.state_latency_s + dispersions.control_delay_s
        return {'compensated_delay_s': float(delay_s) if self.compensate_delay else 0.0,
                'navigation_filter': 'default' if self.filter_navigation else '',
                'thrust_estimate': 'default' if self.estimate_thrust else '',
                'terminal_radius_tu': float(self.terminal_radius_tu),
                'terminal_reach_s': float(self.terminal_reach_s),
                'terminal_reach_pace_s': float(self.terminal_reach_pace_s),
                'thrust_margin': float(self.thrust_margin),
                'thrust_margin_rule': self.margin_rule,
                'fallback_model': self.fallback_model,
                'fallback_radius_tu': float(self.fallback_radius_tu),
                'fallback_window_s': float(self.fallback_window_s)}

    def given(self) -> dict:
        """The options that are on, by field name."""
        return {f.name: getattr(self, f.name) for f in fields(self) if getattr(self, f.name) != f.default}


_FINAL_BURN = dict(thrust_margin=0.03, margin_rule='final-burn')  # 3 % held for a weak engine (the MOC landers)
# the MOC landers also estimate their engine in flight, the margin then held against the estimate's error
# (docs/robustness.md, "The landers' thrust estimate")
FLIGHT_OPTIONS: dict[str, FlightOptions] = {
    'quad-qc': FlightOptions(compensate_delay=True),
    'quad-toc': FlightOptions(compensate_delay=True, estimate_thrust=True, terminal_radius_tu=3.0,
                              filter_navigation=True),
    'ssc-qc': FlightOptions(),
    # the regulator and its reach: ×2 misses land (seed 1: 18 → 20 of 20), no level loses one (docs/robustness.md)
    'ssc-moc': FlightOptions(estimate_thrust=True, terminal_radius_tu=3.0, terminal_reach_s=15.0, **_FINAL_BURN),
    'rwsc-qc': FlightOptions(),
    # the regulator and its reach: seed 0's undispersed miss and ×2 misses land (×1 19 → 20, ×2 18 → 20 of 20)
    'rwsc-moc': FlightOptions(estimate_thrust=True, terminal_radius_tu=3.0, terminal_reach_s=15.0, **_FINAL_BURN),
    # the reach: the regulator takes a receding state it lands within 15 s, flown with a 1 s attitude pace
    # (learning.terminal; docs/robustness.md)
    'tvr-qc': FlightOptions(filter_navigation=True, compensate_delay=True, terminal_radius_tu=3.0,
                            terminal_reach_s=15.0, terminal_reach_pace_s=1.0),
    # the reach: the ×2 misses land (seed 0: 17 → 20 of 20), ×0 to ×1 flown as before (docs/robustness.md); the
    # domain guard: a landing that starts off the walks' vertical descents is flown by the TVR-QC network
    # (learning.domain_guard; the network alone lands 4.4 % from uniform A)
    'tvr-moc': FlightOptions(filter_navigation=True, terminal_radius_tu=3.0, terminal_reach_s=15.0,
                             estimate_thrust=True, fallback_model='tvr-qc', fallback_radius_tu=0.5,
                             fallback_window_s=0.2, **_FINAL_BURN),
}


def flight_options(problem: str) -> FlightOptions:
    """The flight options of ``problem``; ValueError for an unknown one."""
    try:
        return FLIGHT_OPTIONS[problem]
    except KeyError:
        raise ValueError(f'unknown problem {problem!r}; known: {", ".join(sorted(FLIGHT_OPTIONS))}') from None
