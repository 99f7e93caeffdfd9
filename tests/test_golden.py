"""Golden regression: trajectory.csv of each sample session against tests/golden/<session>/.

Tolerances per column: positions 0.5 mm, angles and alpha 0.1 deg, similarity 0.005, exact
frame and status; NaN (empty) equals NaN. `make golden` (pytest --regen-golden) rewrites them.

One allowance for the machine: in a frame whose joints all agree within 0.5 mm, an angle may
differ by up to `ANGLE_WITH_JOINTS_DEG`. OpenCV's kernels differ by the CPU's vector width, so
the silhouettes differ by a few pixels between machines, the similarities by about 0.001, and a
flat peak's sub-step refinement by a fraction of the 2-degree step: on an AVX2 machine frame 53
of s1 came out alpha -0.149, phi_e +0.334 deg off the golden written on another, its elbow
within 0.48 mm. An angle computed wrongly (a sign, a frame, a convention) is off by far more.
"""

from __future__ import annotations

import csv
import math
import shutil
from pathlib import Path

import pytest

GOLDEN = Path(__file__).resolve().parent / "golden"
EXACT = ("frame", "status")
ANGLES = ("theta_s", "phi_s", "theta_e", "phi_e", "alpha")
ANGLE_WITH_JOINTS_DEG = 1.0


def _tolerance(column: str) -> float:
    if column.endswith(("_x", "_y", "_z")):
        return 0.5
    if column in ANGLES:
        return 0.1
    if column == "similarity":
        return 0.005
    return 1e-6


def _rows(path: Path) -> tuple[list[str], list[list[str]]]:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], rows[1:]


def _same(name: str, a: str, b: str, tolerance: float) -> bool:
    if name in EXACT or not (a and b):
        return a == b
    fa, fb = float(a), float(b)
    return (math.isnan(fa) and math.isnan(fb)) or abs(fa - fb) <= tolerance


def _differences(obtained: Path, expected: Path) -> list[str]:
    header_o, rows_o = _rows(obtained)
    header_e, rows_e = _rows(expected)
    if header_o != header_e:
        return [f"header differs: {header_o} vs {header_e}"]
    if len(rows_o) != len(rows_e):
        return [f"{len(rows_o)} rows obtained, {len(rows_e)} expected"]
    out = []
    for ro, re in zip(rows_o, rows_e, strict=True):
        wrong = {name for name, a, b in zip(header_o, ro, re, strict=True)
                 if not _same(name, a, b, _tolerance(name))}
        joints_agree = not any(name.endswith(("_x", "_y", "_z")) for name in wrong)
        for name, a, b in zip(header_o, ro, re, strict=True):
            same = name not in wrong or (joints_agree and name in ANGLES
                                         and _same(name, a, b, ANGLE_WITH_JOINTS_DEG))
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


def _with(row: list[str], header: list[str], **changes: float) -> list[str]:
    out = list(row)
    for name, delta in changes.items():
        k = header.index(name)
        out[k] = f"{float(row[k]) + delta:.4f}"
    return out


@pytest.mark.parametrize(("changes", "reported"), [
    ({"alpha": -0.149, "phi_e": 0.334}, set()),                      # the machine's noise
    ({"alpha": -0.149, "elbow_z": -0.6}, {"alpha", "elbow_z"}),      # and a joint moved
    ({"phi_e": 2.0}, {"phi_e"}),                                     # an angle gone wrong
    ({"theta_s": 0.09, "hand_x": 0.4}, set()),                       # within tolerance
    ({"similarity": 0.01}, {"similarity"}),
])
def test_angles_may_differ_by_the_machine_s_noise_only_where_the_joints_agree(
        tmp_path: Path, changes: dict[str, float], reported: set[str]) -> None:
    header, rows = _rows(GOLDEN / "s1" / "trajectory.csv")
    row = next(r for r in rows if r[header.index("status")] == "ok")
    obtained, expected = tmp_path / "obtained.csv", tmp_path / "expected.csv"
    for path, r in ((expected, row), (obtained, _with(row, header, **changes))):
        with open(path, "w", newline="") as f:
            csv.writer(f).writerows([header, r])
    diffs = _differences(obtained, expected)
    assert {d.split(": ")[1].split(" ")[0] for d in diffs} == reported
