"""Figures of a landing: trajectory and controls, DNN-driven against optimal."""
from __future__ import annotations

from pathlib import Path

import numpy as np


def plot_landing(*, path: str | Path, problem_name: str, state_names: tuple[str, ...],
                 dnn_times: np.ndarray, dnn_states: np.ndarray, dnn_control_times: np.ndarray,
                 dnn_controls: np.ndarray, optimal_times: np.ndarray | None = None,
                 optimal_states: np.ndarray | None = None, optimal_controls: np.ndarray | None = None,
                 control_names: tuple[str, ...] = ('u1', 'u2'), title: str = '') -> Path:
    """Write a PNG: the path in the (x, z) plane, then each control against time."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    x_index, z_index = state_names.index('x'), state_names.index('z')
    fig, axes = plt.subplots(1, 1 + len(control_names), figsize=(5 + 4.5 * len(control_names), 4.2))
    ax = axes[0]
    ax.plot(dnn_states[:, x_index], dnn_states[:, z_index], label='DNN-driven', lw=2)
    if optimal_states is not None:
        ax.plot(optimal_states[:, x_index], optimal_states[:, z_index], '--', label='optimal', lw=1.5)
    ax.plot([0], [0], 'k*', ms=10, label='target')
    ax.set_xlabel('x [m]')
    ax.set_ylabel('z [m]')
    ax.set_title(f'{problem_name}: trajectory')
    ax.set_aspect('equal', adjustable='datalim')
    ax.legend()
    for i, name in enumerate(control_names):
        ax = axes[1 + i]
        ax.step(dnn_control_times, dnn_controls[:, i], where='post', label='DNN-driven', lw=1.5)
        if optimal_controls is not None:
            ax.plot(optimal_times, optimal_controls[:, i], '--', label='optimal', lw=1.5)
        ax.set_xlabel('t [s]')
        ax.set_ylabel(name)
        ax.set_title(f'{name}(t)')
        ax.legend()
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
