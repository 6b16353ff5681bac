"""Neighbouring arc structures for a warm time-optimal step (QUAD-TOC's random walks); pure functions.

Between two close states of a walk the extremal keeps its structure, or one of its short arcs shrinks to zero and
comes back at the opposite bound: the short u2 arc that ends QUAD-TOC's singular arc is at the lower bound for one
state and at the upper one for its neighbour, the short full-thrust pulse where u2 reverses is born and dies
between neighbours, and a switch of u2 between its bounds opens into a short singular arc. The structures a warm
step tries are therefore the neighbour's own, then those one such change away (``neighbour_structures``).
Durations are in model units throughout.
"""
from __future__ import annotations

from lander_guidance.optimal.singular import LOWER, SINGULAR, UPPER, merged_arcs, split_mode

# an arc shorter than this fraction of the flight is one that may vanish or flip between two walk states
SHORT_ARC_FRACTION = 0.05
# the duration [model time] of each half of a pulse of the secondary control born across a switch of the other
PULSE_SEED = 1e-3


def _flip(bound: str) -> str:
    return LOWER if bound == UPPER else UPPER


def _short_runs(arcs: list[tuple[str, float]], *, shortest: float) -> list[tuple[int, int]]:
    """(first, last + 1) of each run of at least two consecutive arcs shorter than ``shortest``."""
    runs, start = [], None
    for k, (_, duration) in enumerate(arcs + [('', float('inf'))]):
        if duration < shortest and start is None:
            start = k
        elif duration >= shortest and start is not None:
            if k - start >= 2:
                runs.append((start, k))
            start = None
    return runs


def pulse_births(arcs: list[tuple[str, float]], *, seed: float = PULSE_SEED) -> list[list[tuple[str, float]]]:
    """At each junction where the singular-arc control switches between bounds and the secondary control does not,
    a short pulse of the secondary control at its other bound across the switch (``seed`` on either side): QUAD-TOC's
    full-thrust pulse where u2 reverses, which appears between two walk states."""
    out = []
    for k in range(len(arcs) - 1):
        (before, d_before), (after, d_after) = arcs[k], arcs[k + 1]
        (p1, s1), (p2, s2) = split_mode(before), split_mode(after)
        if s1 is None or s1 != s2 or p1 == p2 or SINGULAR in (p1, p2) or min(d_before, d_after) <= 2.0 * seed:
            continue
        pulse = [(f'{p1}/{_flip(s1)}', seed), (f'{p2}/{_flip(s1)}', seed)]
        out.append(arcs[:k] + [(before, d_before - seed)] + pulse + [(after, d_after - seed)] + arcs[k + 2:])
    return out


def singular_births(arcs: list[tuple[str, float]], *, seed: float = PULSE_SEED) -> list[list[tuple[str, float]]]:
    """At each junction where the singular-arc control switches between bounds (the secondary control, if any, the
    same on both sides), a short singular arc in its place (``seed`` taken from either side): a bang-bang switch of
    u2 that opens into a singular arc between two walk states."""
    out = []
    for k in range(len(arcs) - 1):
        (before, d_before), (after, d_after) = arcs[k], arcs[k + 1]
        (p1, s1), (p2, s2) = split_mode(before), split_mode(after)
        if s1 != s2 or p1 == p2 or SINGULAR in (p1, p2) or min(d_before, d_after) <= 2.0 * seed:
            continue
        arc = (SINGULAR if s1 is None else f'{SINGULAR}/{s1}', 2.0 * seed)
        out.append(arcs[:k] + [(before, d_before - seed), arc, (after, d_after - seed)] + arcs[k + 2:])
    return out


def _valid(arcs: list[tuple[str, float]]) -> bool:
    return bool(arcs) and split_mode(arcs[0][0])[0] != SINGULAR


def neighbour_structures(arcs: list[tuple[str, float]], *, final_time: float,
                         short_fraction: float = SHORT_ARC_FRACTION) -> list[list[tuple[str, float]]]:
    """``arcs`` ((mode, duration) of a neighbouring extremal) first, then the structures one short arc away
    (shorter than ``short_fraction`` × ``final_time``, shortest first), in this order: each short bang arc at the
    other bound of the singular-arc control; each run of two or more short arcs (a pulse) left out; a pulse born
    across each switch (``pulse_births``); a short singular arc born at each switch (``singular_births``); each
    short arc left out (its duration given to the arc after it, the last one's to the one before); each short arc
    at the other bound of the secondary control (where the modes have one). Each variant once, none that starts
    with a singular arc."""
    arcs = [(mode, float(duration)) for mode, duration in arcs]
    short = sorted((k for k, (_, d) in enumerate(arcs) if d < short_fraction * final_time), key=lambda k: arcs[k][1])
    variants: list[list[tuple[str, float]]] = [arcs]
    primary_flips, secondary_flips, removals = [], [], []
    for k in short:
        mode, duration = arcs[k]
        primary, secondary = split_mode(mode)
        tail = '' if secondary is None else f'/{secondary}'
        if primary != SINGULAR:
            primary_flips.append(merged_arcs(arcs[:k] + [(_flip(primary) + tail, duration)] + arcs[k + 1:]))
        if secondary is not None:
            secondary_flips.append(merged_arcs(arcs[:k] + [(f'{primary}/{_flip(secondary)}', duration)] + arcs[k + 1:]))
        if len(arcs) > 1:
            rest = [list(a) for a in arcs[:k] + arcs[k + 1:]]
            rest[k if k < len(rest) else k - 1][1] += duration
            removals.append(merged_arcs([(m, d) for m, d in rest]))
    # a run of two or more consecutive short arcs (a pulse) left out as a whole
    run_removals = []
    for start, end in _short_runs(arcs, shortest=short_fraction * final_time):
        rest = [list(a) for a in arcs[:start] + arcs[end:]]
        if rest:
            rest[start if start < len(rest) else start - 1][1] += sum(d for _, d in arcs[start:end])
            run_removals.append(merged_arcs([(m, d) for m, d in rest]))
    seen, out = set(), []
    for variant in (variants + primary_flips + run_removals + pulse_births(arcs) + singular_births(arcs) + removals
                    + secondary_flips):
        key = tuple(mode for mode, _ in variant)
        if key not in seen and _valid(variant):
            seen.add(key)
            out.append(variant)
    return out
