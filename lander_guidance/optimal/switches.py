"""Switching times of an extremal: where a control meets a bound or a bang-bang control jumps."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from lander_guidance.optimal.shooting import MultipleShooting
from lander_guidance.optimal.solution import OptimalSolution


@dataclass(frozen=True, kw_only=True)
class Switch:
    """One switch: time [s], the control that changes, and its values just before and after."""

    time_s: float
    control: str
    before: float
    after: float

    def as_dict(self) -> dict:
        return {'time_s': self.time_s, 'control': self.control, 'before': self.before, 'after': self.after}


def switching_times(*, shooting: MultipleShooting, solution: OptimalSolution,
                    min_jump: float = 0.5) -> list[Switch]:
    """The jumps of the controls of ``solution`` larger than ``min_jump`` × their range, in time order.

    Sign changes of the model's switching functions are found on the integration grid and refined by
    Brent's method on one integrator step from the grid point before (to about 1e-12 of model time). An
    extremal with arcs (``solution.arcs``) switches where its arcs meet: the bang-bang control's values at
    each junction, on the arc before and the arc after (a singular arc's value is its singular one; with a
    secondary bang-bang control, each control that changes there, ``ArcShooting.control_switches``).
    """
    if not solution.converged:
        return []
    if solution.arcs:
        from lander_guidance.optimal.singular import ArcShooting

        arcs = ArcShooting.for_solution(problem=shooting.problem, solution=solution)
        names = shooting.model.control_names
        return [Switch(time_s=t, control=names[i], before=before, after=after)
                for t, i, before, after in arcs.control_switches(solution)]
    k, cfg, alpha, model = shooting.kernels, shooting.config, shooting.alpha, shooting.model
    span = np.asarray(model.control_upper) - np.asarray(model.control_lower)
    h = shooting.model_time(solution) / cfg.segments
    dt = h / cfg.steps_per_segment
    switches: list[Switch] = []
    for seg in range(cfg.segments):
        grid = k.sample(solution.nodes[seg], h, cfg.steps_per_segment, alpha, 1)
        values = np.array([k.switching(row, alpha) for row in grid])
        for i in range(grid.shape[0] - 1):
            changed = np.nonzero(np.signbit(values[i]) != np.signbit(values[i + 1]))[0]
            if changed.size == 0:
                continue
            before, after = k.control(grid[i], alpha), k.control(grid[i + 1], alpha)
            jumps = np.nonzero(np.abs(after - before) > min_jump * span)[0]
            if jumps.size == 0:
                continue
            j = int(changed[0])

            def crossing(delta, row=grid[i], j=j):
                return k.switching(k.propagate(row, delta, 1, alpha), alpha)[j] if delta > 0 else values[i][j]

            delta = brentq(crossing, 0.0, dt, xtol=1e-13) if values[i][j] != 0.0 else 0.0
            t = (seg * h + i * dt + delta) * shooting.time_scale
            for c in jumps:
                switches.append(Switch(time_s=float(t), control=model.control_names[c],
                                       before=float(before[c]), after=float(after[c])))
    return switches
