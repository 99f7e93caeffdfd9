"""`<out>/manifest.json`: what each stage's artefacts were made from, to redo only stale stages.

A stage's key hashes its input files and the config sections it depends on. Small text inputs
(YAML, CSV) are hashed by content; image and video files by name, size and modification time,
as make does, so that checking a long session costs no decoding. A stage is fresh when its key
is unchanged and its outputs exist.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from armcap_cli import outputs

CONTENT_SUFFIXES = {".yaml", ".yml", ".csv", ".json", ".toml"}


def _file_entry(path: Path) -> str:
    if path.suffix.lower() in CONTENT_SUFFIXES:
        return "sha256:" + hashlib.sha256(path.read_bytes()).hexdigest()
    st = path.stat()
    return f"stat:{st.st_size}:{st.st_mtime_ns}"


def _expand(paths: Iterable[Path]) -> list[Path]:
    out: list[Path] = []
    for p in paths:
        p = Path(p)
        if p.is_dir():
            out.extend(sorted(q for q in p.rglob("*") if q.is_file()
                              and not q.name.startswith(".")))
        elif p.exists():
            out.append(p)
        else:
            out.append(p)  # a missing input is part of the key too
    return out


def stage_key(inputs: Iterable[Path], config: Mapping[str, Any], *, root: Path) -> str:
    """A hash of input files (names relative to `root`) and a config mapping."""
    h = hashlib.sha256()
    for path in _expand(inputs):
        try:
            name = str(path.resolve().relative_to(root.resolve()))
        except ValueError:
            name = str(path.resolve())
        entry = _file_entry(path) if path.exists() else "missing"
        h.update(f"{name}\0{entry}\n".encode())
    h.update(json.dumps(config, sort_keys=True, default=str).encode())
    return h.hexdigest()


def _read(out_dir: Path) -> dict[str, Any]:
    path = out_dir / "manifest.json"
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (FileNotFoundError, json.JSONDecodeError):
        return {}
    return data if isinstance(data, dict) else {}


def is_fresh(out_dir: Path, stage: str, key: str, artefacts: Iterable[Path]) -> bool:
    """True when the stage ran with this key and all its artefacts are still there."""
    entry = _read(out_dir).get(stage, {})
    return entry.get("key") == key and all(Path(a).exists() for a in artefacts)


def record(out_dir: Path, stage: str, key: str) -> None:
    """Note that `stage` has completed with `key`."""
    data = _read(out_dir)
    data[stage] = {"key": key}
    outputs.write_text(out_dir / "manifest.json", json.dumps(data, indent=1, sort_keys=True))


def forget(out_dir: Path, stage: str) -> None:
    """Mark a stage stale (its inputs are being rewritten)."""
    data = _read(out_dir)
    if data.pop(stage, None) is not None:
        outputs.write_text(out_dir / "manifest.json", json.dumps(data, indent=1, sort_keys=True))
