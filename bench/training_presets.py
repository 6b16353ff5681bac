"""Two trained models of the same data side by side: validation MAE, training time, and how long the
first took to reach the second's final validation MAE (from the per-epoch history in model.json).

    .venv/bin/python bench/training_presets.py models/quad_qc data/model_paper
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path


def compare(*, fast_dir: Path, reference_dir: Path) -> list[dict]:
    fast = json.loads((fast_dir / 'model.json').read_text())['metadata']
    reference = json.loads((reference_dir / 'model.json').read_text())['metadata']
    if fast['data']['sha256'] != reference['data']['sha256']:
        raise SystemExit('the two models were not trained on the same data')
    rows = []
    for control, target in reference['validation_mae'].items():
        history = fast['history'][control]
        reached = next((t for t, mae in zip(history['time_s'], history['validation_mae'])
                        if mae is not None and mae <= target), None)
        rows.append({
            'control': control,
            'reference_preset': reference['training']['preset'], 'reference_mae': target,
            'reference_time_s': reference['train_time_s'][control],
            'reference_epochs': reference['epochs'][control],
            'fast_preset': fast['training']['preset'], 'fast_mae': fast['validation_mae'][control],
            'fast_time_s': fast['train_time_s'][control],
            'fast_time_to_reference_mae_s': reached,
            'time_ratio': (reached / reference['train_time_s'][control]) if reached is not None else None,
        })
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('fast', type=Path, help='model directory of the faster preset')
    parser.add_argument('reference', type=Path, help='model directory of the reference preset')
    args = parser.parse_args()
    for row in compare(fast_dir=args.fast, reference_dir=args.reference):
        print(json.dumps(row))


if __name__ == '__main__':
    main()
