"""trajectory.csv and ground_truth.csv: the only place that knows their columns (session contract).

Positions are mm in the world (left camera) frame, angles degrees in the files and radians in
memory; NaN is an empty field. Writing streams row by row into a temporary file that is renamed
into place when the run completes.
"""

from __future__ import annotations

import contextlib
import csv
import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from armcap_cli import outputs
from armcap_cli.errors import StageError
from armcap_cli.tracking import FrameResult

JOINTS = ("head", "shoulder", "elbow", "hand")
ANGLES = ("theta_s", "phi_s", "theta_e", "phi_e")
TRAJECTORY_COLUMNS = ("frame", "time_s", "status",
                      *(f"{j}_{a}" for j in JOINTS for a in "xyz"), *ANGLES, "alpha",
                      "similarity")
GROUND_TRUTH_COLUMNS = ("frame", *(f"{j}_{a}" for j in JOINTS for a in "xyz"), *ANGLES)


def _num(value: float, digits: int) -> str:
    return "" if not math.isfinite(value) else f"{value:.{digits}f}"


def result_row(r: FrameResult) -> list[str]:
    """One trajectory.csv row for a frame result."""
    joints = [_num(v, 3) for p in (r.head_mm, r.shoulder_mm, r.elbow_mm, r.hand_mm) for v in p]
    angles = [_num(math.degrees(v), 4) for v in r.angles_rad]
    return [str(r.frame), f"{r.time_s:.6f}", r.status, *joints, *angles,
            _num(math.degrees(r.alpha_rad), 4), _num(r.similarity, 5)]


@contextlib.contextmanager
def trajectory_writer(path: Path) -> Iterator[csv.writer]:
    """Yield a csv writer (header written); the file appears only if the block completes."""
    with outputs.atomic_path(path) as tmp, open(tmp, "w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(TRAJECTORY_COLUMNS)
        yield writer


@dataclass(frozen=True)
class Trajectory:
    """A trajectory.csv (or ground_truth.csv) in memory; NaN where the file has no value."""

    frame: np.ndarray        # (F,) int
    status: tuple[str, ...]  # (F,) "ok" for ground truth
    head_mm: np.ndarray      # (F, 3)
    shoulder_mm: np.ndarray  # (F, 3)
    elbow_mm: np.ndarray     # (F, 3)
    hand_mm: np.ndarray      # (F, 3)
    angles_rad: np.ndarray   # (F, 4)
    time_s: np.ndarray       # (F,) NaN for ground truth
    alpha_rad: np.ndarray    # (F,)
    similarity: np.ndarray   # (F,)

    def joint(self, name: str) -> np.ndarray:
        return getattr(self, f"{name}_mm")


def read_csv_table(path: Path, required: tuple[str, ...], *, not_found_hint: str = ""
                   ) -> tuple[list[str], list[list[str]]]:
    """Header (stripped) and rows of a CSV file that must have the `required` columns.

    Raises `StageError` naming the file: not found (plus `not_found_hint`), empty, or missing
    columns."""
    path = Path(path)
    try:
        with open(path, newline="", encoding="utf-8") as f:
            rows = list(csv.reader(f))
    except FileNotFoundError:
        raise StageError(f"{path}: not found{not_found_hint}") from None
    if not rows:
        raise StageError(f"{path}: empty; expected a header row")
    header = [h.strip() for h in rows[0]]
    missing = [c for c in required if c not in header]
    if missing:
        raise StageError(f"{path}: missing column(s) {', '.join(missing)}")
    return header, rows[1:]


def _column(path: Path, header: list[str], rows: list[list[str]], name: str) -> np.ndarray:
    i = header.index(name)
    out = np.full(len(rows), np.nan)
    for k, row in enumerate(rows):
        text = row[i].strip() if i < len(row) else ""
        if text:
            try:
                out[k] = float(text)
            except ValueError:
                raise StageError(f"{path}: row {k + 2}, column {name}: {text!r} is not a "
                                 "number") from None
    return out


def read_csv_trajectory(path: Path | str, *, ground_truth: bool = False) -> Trajectory:
    """Read trajectory.csv, or ground_truth.csv with `ground_truth=True`."""
    path = Path(path)
    header, rows = read_csv_table(path, GROUND_TRUTH_COLUMNS if ground_truth
                                  else TRAJECTORY_COLUMNS)

    def col(name: str) -> np.ndarray:
        return _column(path, header, rows, name)

    def joint(name: str) -> np.ndarray:
        return np.stack([col(f"{name}_{a}") for a in "xyz"], axis=-1).reshape(-1, 3)

    frame = col("frame")
    if np.isnan(frame).any():
        raise StageError(f"{path}: every row needs a frame number")
    status = tuple("ok" for _ in rows) if ground_truth else \
        tuple(r[header.index("status")].strip() for r in rows)
    nan = np.full(len(rows), np.nan)
    return Trajectory(frame.astype(int), status, joint("head"), joint("shoulder"),
                      joint("elbow"), joint("hand"),
                      np.radians(np.stack([col(a) for a in ANGLES], axis=-1).reshape(-1, 4)),
                      nan if ground_truth else col("time_s"),
                      nan if ground_truth else np.radians(col("alpha")),
                      nan if ground_truth else col("similarity"))
