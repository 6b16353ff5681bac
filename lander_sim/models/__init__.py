"""Registry of landing models."""
from __future__ import annotations

from lander_sim.models.base import LandingModel
from lander_sim.models.quad import QUAD
from lander_sim.models.rwsc import RWSC
from lander_sim.models.ssc import SSC
from lander_sim.models.tvr import TVR

MODELS: dict[str, LandingModel] = {model.name: model for model in (QUAD, SSC, RWSC, TVR)}


def get_model(name: str) -> LandingModel:
    """The model called ``name`` (e.g. 'quad'); ValueError listing the known ones otherwise."""
    try:
        return MODELS[name]
    except KeyError:
        raise ValueError(f'unknown model {name!r}; known: {", ".join(sorted(MODELS))}') from None
