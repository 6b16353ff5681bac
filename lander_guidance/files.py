"""Files written whole or not at all: a JSON record goes to a temporary file beside its target, then is renamed.

``RecordParts``: the records of a long job kept one file per finished item, so that a killed job resumes losing at
most the items in progress.
"""
from __future__ import annotations

import json
import os
import shutil
from pathlib import Path


def write_json(path: str | Path, data: object, *, indent: int = 1) -> Path:
    """Write ``data`` as JSON to ``path`` atomically (non-JSON numbers such as numpy floats as floats)."""
    path = Path(path)
    tmp = path.with_name(path.name + '.tmp')
    tmp.write_text(json.dumps(data, indent=indent, default=float))
    os.replace(tmp, path)
    return path


class RecordParts:
    """A folder of JSON records, ``<index>.json`` per finished item (each written, then renamed), beside
    ``request.json``, what the job was asked for. Parts kept for another request are removed, not resumed.

    :param folder: where the parts live (made when missing).
    :param request: JSON-serialisable description of the job; parts are resumed only by the same one.
    """

    def __init__(self, *, folder: str | Path, request: dict) -> None:
        self.folder = Path(folder)
        self.request = json.loads(json.dumps(request, default=float))
        request_file = self.folder / 'request.json'
        self.discarded = 0
        if request_file.is_file() and _read_json(request_file) != self.request:
            self.discarded = len(list(self.folder.glob('[0-9]*.json')))
            self.remove()
        self.folder.mkdir(parents=True, exist_ok=True)
        if not request_file.is_file():
            write_json(request_file, self.request)

    def kept(self) -> dict[int, dict]:
        """The records kept so far, by index (a part that cannot be read is left out: its item runs again)."""
        records = {}
        for path in self.folder.glob('[0-9]*.json'):
            record = _read_json(path)
            if path.stem.isdigit() and isinstance(record, dict):
                records[int(path.stem)] = record
        return records

    def keep(self, index: int, record: dict) -> None:
        """Write item ``index``'s record."""
        write_json(self.folder / f'{index:06d}.json', record)

    def remove(self) -> None:
        """Remove the folder, once the job's own output is written."""
        shutil.rmtree(self.folder, ignore_errors=True)


def _read_json(path: Path) -> object:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None
