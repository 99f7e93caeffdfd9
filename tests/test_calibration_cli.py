"""`armcap calibrate` end to end: OpenCV's real stereo sample pairs against OpenCV's own numbers,
the loose-files form, and every bad input with its exact `Error:` line and nothing left in out."""

from __future__ import annotations

import shutil
import tomllib
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from armcap_cli.cli import main
from armcap_cli.rig import read_rig
from armcap_cli.session import pair_by_name

DATA = Path(__file__).parent / "data" / "opencv_stereo_9x6"
CANONICAL = [f"{k:02d}" for k in range(1, 15) if k != 10]   # OpenCV's list leaves pair 10 out
REFERENCE = yaml.safe_load((DATA / "reference_calibration.yaml").read_text())
REF = REFERENCE["calibration_with_classic_corners"]
SQUARE_ONE = {"checkerboard": {"inner_corners": [9, 6], "square_mm": 1.0}}


def make_session(root: Path, numbers: list[str], session_yaml: dict | None = SQUARE_ONE) -> Path:
    """A session whose calibration/ holds the given real pairs as NN.jpg in left/ and right/."""
    for cam in ("left", "right"):
        folder = root / "calibration" / cam
        folder.mkdir(parents=True)
        for k in numbers:
            shutil.copy(DATA / f"{cam}{k}.jpg", folder / f"{k}.jpg")
    if session_yaml is not None:
        (root / "session.yaml").write_text(yaml.safe_dump(session_yaml), encoding="utf-8")
    return root


def run(*args: str):
    return CliRunner().invoke(main, ["--quiet", *args])


def error_line(result) -> str:
    lines = [ln for ln in result.output.splitlines() if ln.startswith("Error:")]
    assert lines, result.output
    return lines[-1]


def assert_nothing_written(out: Path) -> None:
    left = sorted(p.relative_to(out) for p in out.rglob("*")) if out.exists() else []
    assert left == [], f"left behind in {out}: {left}"


# ---------------------------------------------------------------------------- real data


@pytest.fixture(scope="module")
def real_run(tmp_path_factory):
    root = make_session(tmp_path_factory.mktemp("real") / "session", CANONICAL)
    result = CliRunner().invoke(main, ["calibrate", str(root)])
    return root, result


def test_real_pairs_match_opencvs_reference(real_run) -> None:
    root, result = real_run
    assert result.exit_code == 0, result.output
    data = yaml.safe_load((root / "armcap" / "calibration.yaml").read_text())
    stereo = data["stereo"]
    ref_rms = REF["stereo"]["fixed_intrinsics"]["rms_px"]            # 0.195 px
    assert stereo["rms_px"] <= 1.05 * ref_rms
    for cam in ("left", "right"):
        ref_K = np.array(REF[f"mono_{cam}"]["camera_matrix"])
        K = np.array(data[cam]["K"])
        assert K[0, 0] == pytest.approx(ref_K[0, 0], rel=0.01)
        assert K[1, 1] == pytest.approx(ref_K[1, 1], rel=0.01)
        assert data[cam]["rms_px"] <= 1.05 * REF[f"mono_{cam}"]["rms_px"]
        # The reference fits k3 too; armcap holds it at 0 and fits as well (0.177 px left).
        assert data[cam]["dist"][4] == 0.0
        assert data[cam]["distortion_model"] == "k1 k2 p1 p2 (k3 fixed at 0)"
    assert stereo["baseline_mm"] == pytest.approx(REF["stereo"]["fixed_intrinsics"]["baseline"],
                                                  rel=0.01)
    assert [v["name"] for v in data["views"] if v["status"] == "used"] == CANONICAL
    assert stereo["pairs_used"] == 13
    # Checks that reprojection cannot see: squares of 1 (lengths in squares), boards in front.
    assert abs(data["checks"]["scale"]["relative_bias"]) < 0.005
    assert data["checks"]["orientation"]["boards_in_front"] is True
    assert data["checks"]["orientation"]["right_is_right_of_left"] is True
    assert 0.0 < stereo["epipolar_error_px"] < 0.5
    assert data["board"]["length_unit"] == "squares" and "squares" in data["units"]


def test_real_run_writes_every_artefact_and_the_one_loader_reads_it(real_run) -> None:
    root, result = real_run
    out = root / "armcap"
    rig = read_rig(out / "calibration.yaml")
    assert rig.image_size_px == (640, 480)
    assert rig.baseline_mm == pytest.approx(3.327, rel=0.01)
    toml = tomllib.loads((out / "calibration.toml").read_text())
    np.testing.assert_allclose(toml["cam_1"]["matrix"], rig.K_right)
    assert toml["metadata"]["units"] == "squares"
    for name in ("coverage_left.png", "coverage_right.png", "per_view_error.png"):
        image = cv2.imread(str(out / "calibration" / name))
        assert image is not None and image.ndim == 3, name
    assert cv2.imread(str(out / "calibration" / "coverage_left.png")).shape == (480, 640, 3)
    views = sorted(p.name for p in (out / "calibration" / "views").iterdir())
    assert views == [f"{k}.jpg" for k in CANONICAL]
    assert (out / "config.used.yaml").is_file()
    assert not list(out.rglob(".*.tmp-*"))


def test_real_run_prints_the_summary_table(real_run) -> None:
    _, result = real_run
    out = result.output
    for words in ("views found", "13/13", "RMS reproj. (px)", "fx, fy (px)", "k3 held at 0",
                  "baseline",
                  "squares", "epipolar error", "scale check", "orientation",
                  "calibrated: 13 of 13 pairs used, stereo RMS"):
        assert words in out, words


def test_loose_files_pair_by_number_and_take_a_yaml_path(tmp_path: Path) -> None:
    out = tmp_path / "rig" / "cal.yaml"
    result = run("calibrate", "--left", str(DATA / "left*.jpg"), "--right",
                 str(DATA / "right*.jpg"), "--board", "9x6", "--square-mm", "25", "-o", str(out))
    assert result.exit_code == 0, result.output
    data = yaml.safe_load(out.read_text())
    assert [v["name"] for v in data["views"]] == [f"{k:02d}" for k in range(1, 15)]
    assert all(v["status"] == "used" for v in data["views"])
    assert data["board"] == {"inner_corners": [9, 6], "square_mm": 25.0, "length_unit": "mm"}
    assert data["stereo"]["baseline_mm"] == pytest.approx(25 * 3.327, rel=0.01)
    assert (tmp_path / "rig" / "cal.toml").is_file()
    assert (tmp_path / "rig" / "calibration" / "per_view_error.png").is_file()
    used = yaml.safe_load((tmp_path / "rig" / "config.used.yaml").read_text())
    assert used["checkerboard"] == {"inner_corners": [9, 6], "square_mm": 25.0}


def test_worker_count_does_not_change_the_result(tmp_path: Path) -> None:
    root = make_session(tmp_path / "s", CANONICAL[:10])
    texts = []
    for workers in (1, 2):
        out = tmp_path / f"out{workers}"
        result = run("--set", f"calibration.workers={workers}", "calibrate", str(root), "-o",
                     str(out))
        assert result.exit_code == 0, result.output
        texts.append((out / "calibration.yaml").read_text())
    assert texts[0] == texts[1]


def test_few_views_warn_but_calibrate(tmp_path: Path) -> None:
    root = make_session(tmp_path / "s", CANONICAL[:9])
    with warnings.catch_warnings():  # the CLI prints warnings itself as "Warning: ..."
        warnings.simplefilter("always")
        result = run("calibrate", str(root))
    assert result.exit_code == 0, result.output
    assert (f"Warning: {root}/calibration/: only 9 view pairs used; 15 or more views covering "
            "the whole image give steadier intrinsics") in result.output.splitlines()
    assert read_rig(root / "armcap" / "calibration.yaml").rms_px < 0.3


# ---------------------------------------------------------------------------- bad input


def blank_session(root: Path, n: int = 3, size=(640, 480)) -> Path:
    for cam in ("left", "right"):
        (root / "calibration" / cam).mkdir(parents=True)
        for k in range(n):
            cv2.imwrite(str(root / "calibration" / cam / f"{k:02d}.png"),
                        np.full(size[::-1], 128, np.uint8))
    (root / "session.yaml").write_text(yaml.safe_dump(SQUARE_ONE))
    return root


def test_no_board_in_any_view(tmp_path: Path) -> None:
    root = blank_session(tmp_path / "s")
    result = run("calibrate", str(root))
    assert result.exit_code == 1
    assert error_line(result) == (
        f"Error: {root}/calibration/: no 9x6 board found in any of the 3 view pairs; check "
        "checkerboard.inner_corners (inner corners, not squares) and that the whole board is in "
        "view, sharp and evenly lit")
    assert_nothing_written(root / "armcap")


def test_no_board_names_the_neighbouring_board_that_is_there(tmp_path: Path) -> None:
    root = make_session(tmp_path / "s", ["01", "02", "03"])
    result = run("calibrate", str(root), "--board", "10x7")
    assert result.exit_code == 1
    assert error_line(result) == (
        f"Error: {root}/calibration/: no 10x7 board found in any of the 3 view pairs; a 9x6 "
        "board was found in 6 of 6 images — check checkerboard.inner_corners (inner corners, "
        "not squares: a board of 10x7 squares has 9x6 inner corners)")
    assert_nothing_written(root / "armcap")


def test_board_found_in_too_few_views(tmp_path: Path) -> None:
    root = make_session(tmp_path / "s", ["01", "02", "03"])
    result = run("calibrate", str(root))
    assert result.exit_code == 1
    assert error_line(result) == (
        f"Error: {root}/calibration/: only 3 of 3 view pairs show the board in both images (the "
        "9x6 board was found in 3 left and 3 right views); calibration needs "
        "calibration.min_views = 8 pairs: add views with the whole board visible to both "
        "cameras, or lower calibration.min_views")
    assert_nothing_written(root / "armcap")


def test_left_and_right_sizes_differ(tmp_path: Path) -> None:
    root = make_session(tmp_path / "s", ["01", "02", "03"])
    small = root / "calibration" / "right" / "02.jpg"
    cv2.imwrite(str(small), cv2.resize(cv2.imread(str(small)), (320, 240)))
    result = run("calibrate", str(root))
    assert result.exit_code == 1
    assert error_line(result) == (
        f"Error: {small}: 320x240 px but {root}/calibration/left/02.jpg is 640x480; both cameras "
        "need images of one size")
    assert_nothing_written(root / "armcap")


def test_an_unreadable_view_file(tmp_path: Path) -> None:
    root = make_session(tmp_path / "s", ["01", "02", "03"])
    broken = root / "calibration" / "left" / "02.jpg"
    broken.write_bytes(b"not a jpeg at all")
    result = run("calibrate", str(root))
    assert result.exit_code == 1
    assert error_line(result) == (
        f"Error: {broken}: unreadable or corrupt image (expected 8-bit PNG or JPEG)")
    assert_nothing_written(root / "armcap")


def test_session_names_that_do_not_pair(tmp_path: Path) -> None:
    root = make_session(tmp_path / "s", ["01", "02", "03"])
    (root / "calibration" / "right" / "03.jpg").rename(root / "calibration" / "right" / "04.jpg")
    with pytest.raises(Exception) as expected:
        pair_by_name(root / "calibration" / "left", root / "calibration" / "right",
                     what="calibration")
    result = run("calibrate", str(root))
    assert result.exit_code == 1
    assert error_line(result) == f"Error: {expected.value}"
    assert "do not pair up" in error_line(result)
    assert_nothing_written(root / "armcap")


def test_loose_names_that_do_not_pair(tmp_path: Path) -> None:
    out = tmp_path / "out"
    left, right = str(DATA / "left0[1-3].jpg"), str(DATA / "right0[1-4].jpg")
    result = run("calibrate", "--left", left, "--right", right, "--square-mm", "25", "-o",
                 str(out))
    assert result.exit_code == 1
    assert error_line(result) == (
        f"Error: --left {left!r} matches 3 images but --right {right!r} matches 4, and their "
        "names do not pair up; give the same file names to both cameras, or the same number of "
        "images in the same sorted order")
    assert_nothing_written(out)


def test_square_mm_missing(tmp_path: Path) -> None:
    root = make_session(tmp_path / "s", CANONICAL, session_yaml={"fps": 30})
    result = run("calibrate", str(root))
    assert result.exit_code == 1
    assert error_line(result) == (
        "Error: checkerboard.square_mm is missing: set checkerboard.square_mm in session.yaml "
        "(or give --square-mm), the side of one checkerboard square in mm; use 1 for a board of "
        "unknown size (lengths are then in squares)")
    assert_nothing_written(root / "armcap")
    out = tmp_path / "loose"
    result = run("calibrate", "--left", str(DATA / "left*.jpg"), "--right",
                 str(DATA / "right*.jpg"), "-o", str(out))
    assert error_line(result) == (
        "Error: checkerboard.square_mm is missing: give --square-mm, the side of one "
        "checkerboard square in mm; use 1 for a board of unknown size (lengths are then in "
        "squares)")
    assert_nothing_written(out)


@pytest.mark.parametrize("value", ["0", "-2.5"])
def test_square_mm_not_positive_on_the_command_line(tmp_path: Path, value: str) -> None:
    out = tmp_path / "out"
    result = run("calibrate", "--left", str(DATA / "left*.jpg"), "--right",
                 str(DATA / "right*.jpg"), "--square-mm", value, "-o", str(out))
    assert result.exit_code == 1
    assert error_line(result) == (
        f"Error: --square-mm must be a positive length in mm, got {float(value):g}; use 1 for a "
        "board of unknown size (lengths are then in squares)")
    assert_nothing_written(out)


def test_square_mm_not_positive_in_session_yaml(tmp_path: Path) -> None:
    root = make_session(tmp_path / "s", CANONICAL,
                        session_yaml={"checkerboard": {"square_mm": -5}})
    result = run("calibrate", str(root))
    assert result.exit_code == 1
    assert error_line(result) == ("Error: s/session.yaml: checkerboard.square_mm must be a "
                                  "positive length in mm, got -5")
    assert_nothing_written(root / "armcap")


def test_an_error_leaves_an_earlier_calibration_untouched(tmp_path: Path) -> None:
    root = make_session(tmp_path / "s", ["01", "02", "03"])
    out = root / "armcap"
    out.mkdir()
    (out / "calibration.yaml").write_text("earlier: run\n")
    result = run("calibrate", str(root))
    assert result.exit_code == 1
    assert (out / "calibration.yaml").read_text() == "earlier: run\n"
    assert sorted(p.name for p in out.iterdir()) == ["calibration.yaml"]


def test_session_and_loose_files_exclude_each_other(tmp_path: Path) -> None:
    result = run("calibrate", str(tmp_path), "--left", "a", "--right", "b")
    assert error_line(result) == "Error: give SESSION or --left/--right, not both"
    result = run("calibrate", "--left", "a")
    assert error_line(result) == ("Error: give a SESSION folder, or both --left and --right "
                                  "image folders or globs")
    assert result.exit_code == 1
