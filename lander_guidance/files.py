"""Files written whole or not at all: a JSON record goes to a temporary file beside its target, then is renamed."""
from __future__ import annotations

import json
import os
from pathlib import Path


def write_json(path: str | Path, data: object, *, indent: int = 1) -> Path:
    """Write ``data`` as JSON to ``path`` atomically (non-JSON numbers such as numpy floats as floats)."""
    path = Path(path)
    tmp = path.with_name(path.name + '.tmp')
    tmp.write_text(json.dumps(data, indent=indent, default=float))
    os.replace(tmp, path)
    return path
