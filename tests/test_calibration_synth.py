"""`armcap calibrate` on sessions rendered by `armcap synth` against their truth/cameras.yaml."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from armcap_cli.cli import main
from armcap_cli.rig import read_rig
from armcap_cli.synth_scene import draw_scene


def calibrated_synth(root: Path, seed: int) -> Path:
    # synth in a fresh process: its worker pool forks, and forking this test process (which
    # already holds OpenCV's thread pool) can deadlock.
    done = subprocess.run([sys.executable, "-m", "armcap_cli", "--quiet", "synth", str(root),
                           "--seed", str(seed), "--frames", "1"], capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr
    result = CliRunner().invoke(main, ["--quiet", "calibrate", str(root)])
    assert result.exit_code == 0, result.output
    return root


def truly_out_of_frame(seed: int, views: list[str]) -> set[str]:
    """Flagged views where some inner corner projects outside an image (synth flags a view
    already when a corner comes within 12 px of the edge, which a detector may still find)."""
    scene = draw_scene(seed, 1, "standard", n_views=16, n_out_of_frame=2)
    cols, rows = scene.board.inner_corners
    square = scene.board.square_mm
    gx, gy = np.meshgrid((np.arange(cols) - (cols - 1) / 2) * square,
                         (np.arange(rows) - (rows - 1) / 2) * square)
    corners = np.stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)], axis=-1)
    w, h = scene.rig.image_size_px
    out = set()
    for name in views:
        R, centre = scene.board_poses[int(name)]
        uv = scene.rig.project(centre + corners @ R.T)
        if not np.all((uv[..., 0] >= 0) & (uv[..., 0] <= w - 1) & (uv[..., 1] >= 0)
                      & (uv[..., 1] <= h - 1)):
            out.add(name)
    return out


@pytest.mark.parametrize("seed", [1, 2, pytest.param(4, marks=pytest.mark.slow)])
def test_synth_session_recovers_the_true_rig(tmp_path: Path, seed: int) -> None:
    root = calibrated_synth(tmp_path / f"seed{seed}", seed)
    truth_data = yaml.safe_load((root / "truth" / "cameras.yaml").read_text())
    truth = read_rig(root / "truth" / "cameras.yaml")
    got = read_rig(root / "armcap" / "calibration.yaml")
    for K_got, K_true in ((got.K_left, truth.K_left), (got.K_right, truth.K_right)):
        assert K_got[0, 0] == pytest.approx(K_true[0, 0], rel=0.005)
        assert K_got[1, 1] == pytest.approx(K_true[1, 1], rel=0.005)
    assert got.baseline_mm == pytest.approx(truth.baseline_mm, rel=0.01)
    assert got.rms_px < 0.3

    data = yaml.safe_load((root / "armcap" / "calibration.yaml").read_text())
    status = {v["name"]: v["status"] for v in data["views"]}
    flagged = truth_data["out_of_frame_views"]
    skipped = {name for name, s in status.items() if s == "skipped"}
    assert truly_out_of_frame(seed, flagged) <= skipped     # boards crossing the edge: skipped
    assert skipped <= set(flagged)                          # and no whole board is lost
    for v in data["views"]:
        if v["status"] == "skipped":
            assert v["reason"].startswith("no 9x6 board found in the")
    assert data["checks"]["orientation"]["boards_in_front"] is True
    assert abs(data["checks"]["scale"]["relative_bias"]) < 0.002
