"""armcap evaluate on a points3d.csv: found rate where visible, 3-D error, false finds, issue 4.

Tiny hand-made points3d / ground-truth / visibility files whose figures are worked out by hand,
then the committed sample session after a full `armcap track`.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from armcap_cli import evaluate, pipeline, triangulation
from armcap_cli.cli import main
from armcap_cli.trajectory import GROUND_TRUTH_COLUMNS, read_csv_trajectory

NAN = math.nan
HEAD_TRUE = np.array([10.0, -150.0, 1700.0])
HAND_TRUE = np.array([700.0, -300.0, 1750.0])
# Per frame: head offset, hand offset from the truth (mm); None where no point was found.
# Head errors 1, 2, 3, 4 (visible), none (visible), 100 (not visible: a false find).
# Hand errors 5, 10, 10, 20 (visible), 7 (not visible: a false find), none (visible).
# Frame 6: neither part visible and no point, so neither found nor a false find.
OFFSETS = [
    ((1.0, 0.0, 0.0), (3.0, 4.0, 0.0)),
    ((0.0, 2.0, 0.0), (6.0, 0.0, 8.0)),
    ((0.0, 0.0, -3.0), (0.0, -10.0, 0.0)),
    ((0.0, 4.0, 0.0), (0.0, 12.0, 16.0)),
    (None, (0.0, 0.0, 7.0)),
    ((100.0, 0.0, 0.0), None),
    (None, None),
]
# frame, head left, head right, hand left, hand right: frame 4's hand is exactly half visible in
# one view (not more than half, so not visible); frame 5's head is hidden in the right view.
VISIBILITY = [
    (0, 0.9, 0.95, 0.8, 0.85),
    (1, 1.0, 1.0, 0.7, 0.75),
    (2, 0.6, 0.7, 0.9, 0.9),
    (3, 0.99, 0.98, 0.51, 0.6),
    (4, 0.97, 0.96, 0.9, 0.5),
    (5, 0.9, 0.4, 0.9, 0.9),
    (6, 0.2, 0.1, 0.0, 0.0),
    (7, 0.9, 0.9, 0.9, 0.9),  # a frame points3d.csv does not have: ignored
]


def _write_points3d(path: Path, offsets=OFFSETS, frames=None) -> Path:
    rows = []
    for k, (head, hand) in enumerate(offsets):
        h = HEAD_TRUE + k + (np.array(head) if head is not None else NAN)
        d = HAND_TRUE - k + (np.array(hand) if hand is not None else NAN)
        rows.append((k if frames is None else frames[k], h, 0.5, d, 0.7, "ok"))
    path.write_text(triangulation.points3d_rows_text(rows, header=True), encoding="utf-8")
    return path


def _write_ground_truth(path: Path, n_frames: int = 8, skip: int | None = None) -> Path:
    lines = [",".join(GROUND_TRUTH_COLUMNS)]
    for k in reversed(range(n_frames)):  # reversed: rows are matched by frame, not by position
        if k == skip:
            continue
        values = dict.fromkeys(GROUND_TRUTH_COLUMNS, "0")
        values["frame"] = str(k)
        for a, h, d in zip("xyz", HEAD_TRUE + k, HAND_TRUE - k, strict=True):
            values[f"head_{a}"], values[f"hand_{a}"] = f"{h:.3f}", f"{d:.3f}"
        lines.append(",".join(values[c] for c in GROUND_TRUTH_COLUMNS))
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def _write_visibility(path: Path, rows=VISIBILITY) -> Path:
    lines = ["frame,head_visible_left,head_visible_right,hand_visible_left,hand_visible_right,"
             "hand_px_left,hand_px_right"]
    lines += [f"{f},{a},{b},{c},{d},1200.000,1300.000" for f, a, b, c, d in rows]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


@pytest.fixture
def files(tmp_path: Path) -> dict[str, Path]:
    """points3d.csv, session/ground_truth.csv and session/truth/visibility.csv (the default)."""
    return {"points": _write_points3d(tmp_path / "points3d.csv"),
            "truth": _write_ground_truth(tmp_path / "session" / "ground_truth.csv"),
            "visibility": _write_visibility(tmp_path / "session" / "truth" / "visibility.csv")}


def _run(*args: str) -> tuple[int, str]:
    result = CliRunner().invoke(main, ["evaluate", *args])
    return result.exit_code, result.output


# ---------------------------------------------------------------------------- the core


def test_figures_where_visible(files) -> None:
    points = triangulation.read_points3d(files["points"], max_reproj_px=math.inf)
    truth = read_csv_trajectory(files["truth"], ground_truth=True)
    vis = evaluate.read_visibility(files["visibility"])
    head, hand = evaluate.visible_in_both(vis, points.frames)
    assert head.tolist() == [True, True, True, True, True, False, False]
    assert hand.tolist() == [True, True, True, True, False, True, False]
    report = evaluate.evaluate_points(points, truth, head, hand)
    assert report["frames"] == 7
    h, d = report["parts"]["head"], report["parts"]["hand"]
    assert (h["visible"], h["found"], h["false_finds"]) == (5, 4, 1)
    assert h["found_rate"] == pytest.approx(0.8)
    # errors 1, 2, 3, 4: the false find's 100 mm is not among them
    assert h["error_mm"] == pytest.approx({"median": 2.5, "p90": 3.7, "max": 4.0, "n": 4},
                                          abs=1e-3)
    assert (d["visible"], d["found"], d["false_finds"]) == (5, 4, 1)
    assert d["error_mm"] == pytest.approx({"median": 10.0, "p90": 17.0, "max": 20.0, "n": 4},
                                          abs=1e-3)
    assert not h["passed"] and not d["passed"]


def test_without_visibility_every_frame_counts(files) -> None:
    points = triangulation.read_points3d(files["points"], max_reproj_px=math.inf)
    truth = read_csv_trajectory(files["truth"], ground_truth=True)
    h = evaluate.evaluate_points(points, truth)["parts"]["head"]
    assert (h["visible"], h["found"], h["false_finds"]) == (7, 5, 0)
    assert h["error_mm"] == pytest.approx({"median": 3.0, "p90": 61.6, "max": 100.0, "n": 5},
                                          abs=1e-3)


def test_acceptance_lines(files) -> None:
    # Every frame visible and found, head errors 1..4 mm: passes. The hand's 90th percentile
    # of 5, 10, 10, 20, 7 and 40 mm is 30.0: on the limit, so it passes too; 41 mm fails.
    truth = read_csv_trajectory(files["truth"], ground_truth=True)
    offsets = [(h or (0.0, 0.0, 0.0), d or (0.0, 40.0, 0.0)) for h, d in OFFSETS]
    offsets[5] = ((0.0, 0.0, 1.0), offsets[5][1])
    del offsets[6]
    points = triangulation.read_points3d(_write_points3d(files["points"], offsets),
                                         max_reproj_px=math.inf)
    report = evaluate.evaluate_points(points, truth)
    assert report["parts"]["head"]["passed"] and report["parts"]["hand"]["passed"]
    assert report["parts"]["hand"]["error_mm"]["p90"] == pytest.approx(30.0, abs=1e-3)
    offsets[5] = (offsets[5][0], (0.0, 41.0, 0.0))
    points = triangulation.read_points3d(_write_points3d(files["points"], offsets),
                                         max_reproj_px=math.inf)
    report = evaluate.evaluate_points(points, truth)
    assert report["parts"]["head"]["passed"] and not report["parts"]["hand"]["passed"]
    assert evaluate.format_points_report(report).splitlines()[-1] == (
        "issue 4 acceptance (found >= 98 %, median <= 15 mm, p90 <= 30 mm): head pass, "
        "hand FAIL (p90 30.5 mm)")


# ---------------------------------------------------------------------------- the command


def test_cli_text_table(files) -> None:
    code, out = _run(str(files["points"]), str(files["truth"]))
    assert code == 0, out
    lines = out.splitlines()
    assert lines[0] == (f"frames 7; visible = more than half of the part in both views per "
                        f"{files['visibility']}")
    assert lines[3].split() == ["head", "5", "4", "80.0", "%", "2.5", "3.7", "4.0", "4", "1"]
    assert lines[4].split() == ["hand", "5", "4", "80.0", "%", "10.0", "17.0", "20.0", "4", "1"]
    assert lines[5] == ("issue 4 acceptance (found >= 98 %, median <= 15 mm, p90 <= 30 mm): "
                        "head FAIL (found 80.0 %), hand FAIL (found 80.0 %)")


def test_cli_json_keys(files) -> None:
    code, out = _run(str(files["points"]), str(files["truth"]), "--json")
    assert code == 0, out
    report = json.loads(out)
    assert set(report) == {"frames", "acceptance", "parts", "visibility_csv"}
    assert report["visibility_csv"] == str(files["visibility"])
    assert report["acceptance"] == {"found_rate_min": 0.98, "median_mm_max": 15.0,
                                    "p90_mm_max": 30.0}
    assert set(report["parts"]) == {"head", "hand"}
    assert set(report["parts"]["hand"]) == {"visible", "found", "found_rate", "error_mm",
                                            "false_finds", "passed"}
    assert set(report["parts"]["hand"]["error_mm"]) == {"median", "p90", "max", "n"}
    assert report["parts"]["head"]["false_finds"] == 1


def test_cli_without_visibility_file_says_so(tmp_path: Path) -> None:
    points = _write_points3d(tmp_path / "points3d.csv")
    truth = _write_ground_truth(tmp_path / "ground_truth.csv")  # no truth/ beside it
    code, out = _run(str(points), str(truth))
    assert code == 0, out
    assert out.splitlines()[0] == "frames 7; no visibility file: every frame counts as visible"
    report = json.loads(_run(str(points), str(truth), "--json")[1])
    assert report["visibility_csv"] is None
    assert report["parts"]["head"]["visible"] == 7
    assert report["parts"]["head"]["false_finds"] == 0


def test_cli_visibility_option_wins(files, tmp_path: Path) -> None:
    # Elsewhere, every part is visible in every frame: the default file must not be read.
    rows = [(f, 1.0, 1.0, 1.0, 1.0) for f in range(7)]
    other = _write_visibility(tmp_path / "elsewhere" / "vis.csv", rows)
    code, out = _run(str(files["points"]), str(files["truth"]), "--visibility", str(other),
                     "--json")
    assert code == 0, out
    report = json.loads(out)
    assert report["visibility_csv"] == str(other)
    assert report["parts"]["hand"]["visible"] == 7
    assert report["parts"]["hand"]["found"] == 5
    assert report["parts"]["hand"]["false_finds"] == 0


def test_frame_missing_from_ground_truth_names_the_file(files, tmp_path: Path) -> None:
    truth = _write_ground_truth(tmp_path / "gt" / "ground_truth.csv", skip=3)
    code, out = _run(str(files["points"]), str(truth), "--visibility", str(files["visibility"]))
    assert code == 1
    assert f"Error: {truth}: no row for frame(s) 3;" in out


def test_frame_missing_from_visibility_names_the_file(files) -> None:
    _write_visibility(files["visibility"], [r for r in VISIBILITY if r[0] not in (2, 4)])
    code, out = _run(str(files["points"]), str(files["truth"]))
    assert code == 1
    assert f"Error: {files['visibility']}: no row for frame(s) 2, 4;" in out


def test_missing_files_exit_1(files, tmp_path: Path) -> None:
    absent = tmp_path / "absent.csv"
    code, out = _run(str(absent), str(files["truth"]))
    assert (code, out.strip()) == (1, f"Error: {absent}: not found")
    code, out = _run(str(files["points"]), str(absent))
    assert (code, out.strip()) == (1, f"Error: {absent}: not found")
    code, out = _run(str(files["points"]), str(files["truth"]), "--visibility", str(absent))
    assert code == 1
    assert out.startswith(f"Error: {absent}: not found")


def test_a_trajectory_needs_visibility_rows_for_its_frames(files, tracked_sample: Path) -> None:
    # The tiny visibility file has a few frames; the sample trajectory has 96.
    code, out = _run(str(tracked_sample / "armcap" / "trajectory.csv"),
                     str(tracked_sample / "ground_truth.csv"), "--visibility",
                     str(files["visibility"]))
    assert code == 1
    assert out.startswith(f"Error: {files['visibility']}: ") and "frame" in out


# ---------------------------------------------------------------------------- the sample session


def test_sample_session_head(tracked_sample: Path) -> None:
    text = pipeline.run_evaluate(tracked_sample / "armcap" / "points3d.csv",
                                 tracked_sample / "ground_truth.csv", as_json=True)
    report = json.loads(text)
    assert report["visibility_csv"] == str(tracked_sample / "truth" / "visibility.csv")
    head = report["parts"]["head"]
    assert head["visible"] == report["frames"] == 96
    assert head["found_rate"] == 1.0
    assert head["error_mm"]["median"] < 15
    assert head["passed"]
