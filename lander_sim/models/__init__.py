"""Registry of landing models."""
from __future__ import annotations

from lander_sim.models.base import LandingModel
from lander_sim.models.quad import QUAD

MODELS: dict[str, LandingModel] = {QUAD.name: QUAD}


def get_model(name: str) -> LandingModel:
    """The model called ``name`` (e.g. 'quad'); ValueError listing the known ones otherwise."""
    try:
        return MODELS[name]
    except KeyError:
        raise ValueError(f'unknown model {name!r}; known: {", ".join(sorted(MODELS))}') from None
