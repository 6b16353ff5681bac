"""Per-epoch checkpoints of a training run, so that a killed ``lander train`` resumes losing at most one epoch.

A run writing the model directory ``<out>`` keeps its checkpoints in ``<out>.checkpoint/`` (beside it):
``run.json`` (what identifies the run: problem, data checksums, hyperparameters, seed) and one ``<control>.pt`` per
network (torch): epoch, optimiser step, weights, best weights, optimiser and random-generator states, history and
the wall time spent, and whether that network is finished. Each file is written to a temporary name, then renamed,
so a kill leaves the previous epoch's checkpoint or the new one, never half of one. The directory is removed once
the model is written. A checkpoint of another run (``run.json`` differs) is refused, not resumed.
"""
from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import torch

RUN_FILE = 'run.json'


class CheckpointError(ValueError):
    """A checkpoint directory that belongs to another run, or cannot be read."""


def checkpoint_dir(out_dir: str | Path) -> Path:
    """The checkpoint directory of the model directory ``out_dir``: ``<out_dir>.checkpoint`` beside it."""
    out_dir = Path(out_dir)
    return out_dir.with_name(out_dir.name + '.checkpoint')


def remove_checkpoint(out_dir: str | Path) -> None:
    """Remove the checkpoint directory of the model directory ``out_dir``, if any."""
    shutil.rmtree(checkpoint_dir(out_dir), ignore_errors=True)


def _replace_file(path: Path, write) -> None:
    tmp = path.with_name(f'.{path.name}.tmp')
    with open(tmp, 'wb') as stream:
        write(stream)
        stream.flush()
        os.fsync(stream.fileno())
    os.replace(tmp, path)


class TrainingCheckpoint:
    """The checkpoints of one training run (see the module docstring).

    :param out_dir: the run's model directory; the checkpoints live beside it.
    :param run: JSON-serialisable description of the run; a checkpoint is resumed only by the same run.
    :raises CheckpointError: the directory holds the checkpoint of another run.
    """

    def __init__(self, *, out_dir: str | Path, run: dict) -> None:
        self.directory = checkpoint_dir(out_dir)
        self.run = json.loads(json.dumps(run))
        run_file = self.directory / RUN_FILE
        if run_file.is_file():
            try:
                stored = json.loads(run_file.read_text())
            except (OSError, ValueError) as error:
                raise CheckpointError(f'{run_file}: unreadable checkpoint ({error}); remove '
                                      f'{self.directory} to train afresh') from None
            if stored != self.run:
                changed = sorted(k for k in set(stored) | set(self.run) if stored.get(k) != self.run.get(k))
                raise CheckpointError(f'{self.directory} holds the checkpoint of another training run (it differs in '
                                      f'{", ".join(changed)}); remove it to train afresh, or rerun with its arguments')
        else:
            self.directory.mkdir(parents=True, exist_ok=True)
            _replace_file(run_file, lambda stream: stream.write(json.dumps(self.run, indent=1).encode()))

    def _path(self, name: str) -> Path:
        return self.directory / f'{name}.pt'

    def load(self, name: str) -> dict | None:
        """The last checkpoint of network ``name``, or None when it has none."""
        path = self._path(name)
        if not path.is_file():
            return None
        try:
            return torch.load(path, weights_only=True)
        except Exception as error:  # noqa: BLE001 (torch raises many kinds on a damaged file)
            raise CheckpointError(f'{path}: unreadable checkpoint ({error!r}); remove {self.directory} to train '
                                  'afresh') from None

    def save(self, name: str, state: dict) -> None:
        """Write network ``name``'s checkpoint (replacing the previous one)."""
        _replace_file(self._path(name), lambda stream: torch.save(state, stream))

    def remove(self) -> None:
        """Delete the checkpoints (the model is written)."""
        shutil.rmtree(self.directory, ignore_errors=True)
