"""Test doubles for policies (no ROS): a network wrapped to keep the states it was asked at."""
from __future__ import annotations

import numpy as np


class RecordingPolicy:
    """``policy`` itself, keeping in ``seen`` a copy of every state it was asked at."""

    def __init__(self, policy):
        self.policy, self.seen = policy, []

    def __call__(self, state):
        self.seen.append(np.array(state))
        return self.policy(state)
