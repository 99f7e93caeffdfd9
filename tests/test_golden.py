"""Golden regression: trajectory.csv of each sample session against tests/golden/<session>/.

Tolerances per column: positions 0.5 mm, angles and alpha 0.1 deg, similarity 0.005, exact
frame and status; NaN (empty) equals NaN. `make golden` (pytest --regen-golden) rewrites them.
"""

from __future__ import annotations

import csv
import math
import shutil
from pathlib import Path

import pytest

GOLDEN = Path(__file__).resolve().parent / "golden"
EXACT = ("frame", "status")


def _tolerance(column: str) -> float:
    if column.endswith(("_x", "_y", "_z")):
        return 0.5
    if column in ("theta_s", "phi_s", "theta_e", "phi_e", "alpha"):
        return 0.1
    if column == "similarity":
        return 0.005
    return 1e-6


def _rows(path: Path) -> tuple[list[str], list[list[str]]]:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], rows[1:]


def _differences(obtained: Path, expected: Path) -> list[str]:
    header_o, rows_o = _rows(obtained)
    header_e, rows_e = _rows(expected)
    if header_o != header_e:
        return [f"header differs: {header_o} vs {header_e}"]
    if len(rows_o) != len(rows_e):
        return [f"{len(rows_o)} rows obtained, {len(rows_e)} expected"]
    out = []
    for ro, re in zip(rows_o, rows_e, strict=True):
        for name, a, b in zip(header_o, ro, re, strict=True):
            if name in EXACT or not (a and b):
                same = a == b
            else:
                fa, fb = float(a), float(b)
                same = (math.isnan(fa) and math.isnan(fb)) or abs(fa - fb) <= _tolerance(name)
            if not same:
                numeric = name not in EXACT and a and b
                diff = f" (diff {float(a) - float(b):+.4g})" if numeric else ""
                out.append(f"frame {ro[0]}: {name} obtained {a or '(empty)'}, expected "
                           f"{b or '(empty)'}{diff}")
    return out


def test_sample_trajectory_matches_golden(tracked_sample: Path, regen_golden: bool) -> None:
    obtained = tracked_sample / "armcap" / "trajectory.csv"
    expected = GOLDEN / "s1" / "trajectory.csv"
    kept = expected.with_name("trajectory.obtained.csv")
    expected.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(obtained, kept)
    if regen_golden or not expected.exists():
        shutil.copyfile(obtained, expected)
        if not regen_golden:
            pytest.fail(f"{expected} was missing and has been written; review and commit it")
        return
    diffs = _differences(obtained, expected)
    assert not diffs, f"{len(diffs)} differences (obtained in {kept}):\n" + "\n".join(diffs[:40])
