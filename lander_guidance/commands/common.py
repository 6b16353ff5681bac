"""Argument parsing shared by the subcommands."""
from __future__ import annotations

import argparse
import math
import re
from typing import Sequence

import numpy as np

from lander_sim.problems import Problem


_NEGATIVE_VALUE = re.compile(r'-\.?\d')  # '-3,10,0.5', '-0.5', '-.5', '-1e-3': a value, never an option


def attach_negative_values(argv: Sequence[str]) -> list[str]:
    """``argv`` with every value that begins with a minus attached to its option: ``--x0 -3,10,0.5`` becomes
    ``--x0=-3,10,0.5``. argparse takes a value such as ``-3,10,0.5`` or ``-1e-3`` for an option and refuses
    ``--x0`` ("expected one argument"). Every long option of ``lander`` takes at most one value and no option
    name begins with a digit, so such a token after ``--name`` is that option's value (after a flag, argparse
    then refuses the value instead). Tokens after ``--`` are left as they are."""
    result: list[str] = []
    tokens = list(argv)
    i = 0
    while i < len(tokens):
        token = tokens[i]
        if token == '--':
            return result + tokens[i:]
        following = tokens[i + 1] if i + 1 < len(tokens) else ''
        if token.startswith('--') and '=' not in token and _NEGATIVE_VALUE.match(following):
            result.append(f'{token}={following}')
            i += 2
        else:
            result.append(token)
            i += 1
    return result


def parse_state(text: str, *, problem: Problem, require_in_area: bool = True) -> np.ndarray:
    """Parse 'X,Z,VX,VZ,THETA' (SI units) for ``problem``; ValueError with a clear message otherwise."""
    model = problem.model
    names = ','.join(name.upper() for name in model.state_names)
    try:
        values = [float(part) for part in text.split(',')]
    except ValueError:
        raise ValueError(f'--x0 must be {len(model.state_names)} comma-separated numbers {names}, got {text!r}') \
            from None
    if len(values) != model.n_state:
        raise ValueError(f'--x0 needs {model.n_state} values {names}, got {len(values)}')
    if not all(math.isfinite(v) for v in values):
        raise ValueError(f'--x0 values must be finite, got {text!r}')
    state = np.array(values)
    if require_in_area and not model.in_initial_area(state):
        bounds = ', '.join(f'{n} in [{lo:g}, {hi:g}] {u}' for n, lo, hi, u in zip(
            model.state_names, model.initial_area_lower, model.initial_area_upper, model.state_units))
        raise ValueError(f'--x0 {text} lies outside the initialization area A of {problem.name}: {bounds}')
    return state


def positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f'must be a positive integer, got {text}')
    return value


def add_arc_structures_option(parser: argparse.ArgumentParser) -> None:
    """``--no-arc-structures`` (dest ``arc_structures``) for the commands that solve optimal references."""
    parser.add_argument('--no-arc-structures', dest='arc_structures', action='store_false',
                        help='leave the arc-structure shooting (singular arcs) out of the optimal solves: much '
                             'faster where many of them fail (TVR-MOC from A), fewer of them solved')


def non_negative_float(text: str) -> float:
    value = float(text)
    if not (math.isfinite(value) and value >= 0.0):
        raise argparse.ArgumentTypeError(f'must be a finite number >= 0, got {text}')
    return value


def terminal_options(args: argparse.Namespace) -> dict | None:
    """The terminal regulator's settings of ``args`` (``add_terminal_option``) as ``make_policy`` takes them; None
    when it is off. ValueError for a reach, a decay rate or a stall without a radius, a stall without its radius,
    a reach pace without a reach."""
    reach = float(getattr(args, 'terminal_reach', 0.0))
    pace = float(getattr(args, 'terminal_reach_pace', 0.0))
    if reach and not args.terminal_radius:
        raise ValueError('--terminal-reach needs a --terminal-radius')
    decay = float(getattr(args, 'terminal_decay', 0.0))
    stall = float(getattr(args, 'terminal_stall', 0.0))
    stall_radius = float(getattr(args, 'terminal_stall_radius', 0.0))
    for value, flag in ((decay, '--terminal-decay'), (stall, '--terminal-stall')):
        if value and not args.terminal_radius:
            raise ValueError(f'{flag} needs a --terminal-radius')
    if bool(stall) != bool(stall_radius):
        raise ValueError('--terminal-stall and --terminal-stall-radius go together')
    if pace and not reach:
        raise ValueError('--terminal-reach-pace needs a --terminal-reach')
    if not args.terminal_radius:
        return None
    return {'terminal_radius_tu': float(args.terminal_radius), **({'terminal_reach_s': reach} if reach else {}),
            **({'terminal_decay_per_s': decay} if decay else {}),
            **({'terminal_stall_s': stall, 'terminal_stall_radius_tu': stall_radius} if stall else {}),
            **({'terminal_reach_pace_s': pace} if pace else {})}


def fallback_options(args: argparse.Namespace) -> dict:
    """The domain guard's settings of ``args`` (``add_fallback_option``) as ``make_policy`` takes them; empty when it
    is off. ValueError for a radius or a window without a fallback model."""
    model = str(getattr(args, 'fallback_model', '') or '')
    radius = float(getattr(args, 'fallback_radius', 0.0))
    window = float(getattr(args, 'fallback_window', 0.0))
    if (radius or window) and not model:
        raise ValueError('--fallback-radius and --fallback-window need a --fallback-model')
    if not model:
        return {}
    return {'fallback_model': model, 'fallback_radius_tu': radius, **({'fallback_window_s': window} if window else {})}


def add_fallback_option(parser: argparse.ArgumentParser) -> None:
    """``--fallback-model NAME|DIR``, ``--fallback-radius TU`` and ``--fallback-window S`` (dests
    ``fallback_model``, ``fallback_radius``, ``fallback_window``) for the commands that fly the DNN law."""
    parser.add_argument('--fallback-model', default='', metavar='NAME|DIR',
                        help="a problem whose shipped network (or a model directory) flies a landing that starts "
                             "outside the DNN's data domain: farther than --fallback-radius from its walk starts' "
                             'pinned states (TVR: a vertical descent); lander_guidance/learning/domain_guard.py')
    parser.add_argument('--fallback-radius', type=non_negative_float, default=0.0, metavar='TU',
                        help='with --fallback-model: the radius of the domain, in tolerance units')
    parser.add_argument('--fallback-window', type=non_negative_float, default=0.0, metavar='S',
                        help="with --fallback-model: the mean of the states shown over the landing's first S seconds "
                             'decides (the fallback flies until then); 0: the first state')


def add_terminal_option(parser: argparse.ArgumentParser) -> None:
    """``--terminal-radius TU`` (dest ``terminal_radius``), ``--terminal-reach S`` (dest ``terminal_reach``),
    ``--terminal-decay RATE``, ``--terminal-stall S`` and ``--terminal-stall-radius TU`` (dests ``terminal_decay``,
    ``terminal_stall``, ``terminal_stall_radius``) and ``--terminal-reach-pace S`` (dest
    ``terminal_reach_pace``) for the commands that fly the DNN law."""
    parser.add_argument('--terminal-radius', type=non_negative_float, default=0.0, metavar='TU',
                        help='the DNN hands over to a linear-quadratic regulator about hover at the target within '
                             'this distance of it, in tolerance units (alone inside half of it; 0: off; '
                             'lander_guidance/learning/terminal.py)')
    parser.add_argument('--terminal-reach', type=non_negative_float, default=0.0, metavar='S',
                        help='with --terminal-radius: the regulator also takes the landing over, for good, from the '
                             'first state from which its own model (linear, its bounded control) enters the success '
                             'region within this many seconds (0: off; lander_guidance/learning/terminal.py)')
    parser.add_argument('--terminal-reach-pace', type=non_negative_float, default=0.0, metavar='S',
                        help="with --terminal-reach: the reach is flown by a regulator whose angular-rate weight is "
                             'relaxed so that one tolerance unit of attitude is worth nulling in this many seconds '
                             "(TVR; 0: Bryson's weights; lander_guidance/learning/terminal.py)")
    parser.add_argument('--terminal-decay', type=non_negative_float, default=0.0, metavar='RATE',
                        help='with --terminal-radius: the regulator designed for this degree of stability [1/s], every '
                             'closed-loop eigenvalue within exp(-RATE T) (0: the Bryson design alone; '
                             'lander_guidance/learning/terminal.py)')
    parser.add_argument('--terminal-stall', type=non_negative_float, default=0.0, metavar='S',
                        help='with --terminal-radius and --terminal-stall-radius: the regulator also takes the landing '
                             'over, for good, once its closest approach within that radius has not improved for this '
                             'many seconds (0: off; lander_guidance/learning/terminal.py)')
    parser.add_argument('--terminal-stall-radius', type=non_negative_float, default=0.0, metavar='TU',
                        help='with --terminal-stall: the distance to the target, in tolerance units, within which the '
                             'stall is watched')
