"""Neighbouring arc structures for a warm time-optimal step (QUAD-TOC's random walks); pure functions.

Between two close states of a walk the extremal keeps its structure, or one of its short arcs shrinks to zero and
comes back at the opposite bound: the short u2 arc that ends QUAD-TOC's singular arc is at the lower bound for one
state and at the upper one for its neighbour (`bench/warm_time_optimal.py`). The structures a warm step tries are
therefore the neighbour's own, then each short bang arc at its other bound (first of the singular-arc control, then
of the secondary control), then each short arc left out. Durations are in model units throughout.
"""
from __future__ import annotations

from lander_guidance.optimal.singular import LOWER, SINGULAR, UPPER, split_mode

# an arc shorter than this fraction of the flight is one that may vanish or flip between two walk states
SHORT_ARC_FRACTION = 0.05


def _flip(bound: str) -> str:
    return LOWER if bound == UPPER else UPPER


def _joined(arcs: list[tuple[str, float]]) -> list[tuple[str, float]]:
    """Adjacent arcs of one mode joined into one."""
    out: list[tuple[str, float]] = []
    for mode, duration in arcs:
        if out and out[-1][0] == mode:
            out[-1] = (mode, out[-1][1] + duration)
        else:
            out.append((mode, duration))
    return out


def _valid(arcs: list[tuple[str, float]]) -> bool:
    return bool(arcs) and split_mode(arcs[0][0])[0] != SINGULAR


def neighbour_structures(arcs: list[tuple[str, float]], *, final_time: float,
                         short_fraction: float = SHORT_ARC_FRACTION) -> list[list[tuple[str, float]]]:
    """``arcs`` ((mode, duration) of a neighbouring extremal) first, then the structures one short arc away
    (shorter than ``short_fraction`` × ``final_time``, shortest first): that arc at the other bound of the
    singular-arc control (a bang arc), then at the other bound of the secondary control (where the modes have
    one), then without it (its duration given to the arc after it, the last one's to the one before). Each
    variant once, none that starts with a singular arc."""
    arcs = [(mode, float(duration)) for mode, duration in arcs]
    short = sorted((k for k, (_, d) in enumerate(arcs) if d < short_fraction * final_time), key=lambda k: arcs[k][1])
    variants: list[list[tuple[str, float]]] = [arcs]
    primary_flips, secondary_flips, removals = [], [], []
    for k in short:
        mode, duration = arcs[k]
        primary, secondary = split_mode(mode)
        tail = '' if secondary is None else f'/{secondary}'
        if primary != SINGULAR:
            primary_flips.append(_joined(arcs[:k] + [(_flip(primary) + tail, duration)] + arcs[k + 1:]))
        if secondary is not None:
            secondary_flips.append(_joined(arcs[:k] + [(f'{primary}/{_flip(secondary)}', duration)] + arcs[k + 1:]))
        if len(arcs) > 1:
            rest = [list(a) for a in arcs[:k] + arcs[k + 1:]]
            rest[k if k < len(rest) else k - 1][1] += duration
            removals.append(_joined([(m, d) for m, d in rest]))
    seen, out = set(), []
    for variant in variants + primary_flips + secondary_flips + removals:
        key = tuple(mode for mode, _ in variant)
        if key not in seen and _valid(variant):
            seen.add(key)
            out.append(variant)
    return out
