"""The version of the code that produced a file: package version plus the git commit when available."""
from __future__ import annotations

import subprocess
from pathlib import Path

PACKAGE_VERSION = '0.1.0'


def code_version() -> str:
    """'0.1.0+g<commit>[-dirty]' in a git checkout, '0.1.0' elsewhere."""
    root = Path(__file__).resolve().parents[1]
    try:
        commit = subprocess.run(['git', '-C', str(root), 'rev-parse', '--short', 'HEAD'], capture_output=True,
                                text=True, timeout=5, check=True).stdout.strip()
        dirty = subprocess.run(['git', '-C', str(root), 'status', '--porcelain', '--untracked-files=no'],
                               capture_output=True, text=True, timeout=5, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return PACKAGE_VERSION
    return f'{PACKAGE_VERSION}+g{commit}' + ('-dirty' if dirty else '')
