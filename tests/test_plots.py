"""Plots: the figures exist and are real pictures, the recomputed width-1 similarity is the
tracker's own curve, and the errors a user can act on (no matplotlib, bad --frames)."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner
from tracked_artefacts import Tracked, arm_mask, write_tracked_session

from armcap_cli import plots, tracking
from armcap_cli.cli import main
from armcap_cli.errors import ArmcapError
from armcap_cli.rig import StereoRig


@pytest.fixture
def tracked(tmp_path: Path, rig: StereoRig, settings) -> Tracked:
    return write_tracked_session(tmp_path / "s", rig, settings)


def _assert_real_picture(path: Path) -> None:
    image = cv2.imread(str(path))
    assert image is not None, path
    h, w = image.shape[:2]
    assert w >= 600 and h >= 350
    assert image.std() > 10                                   # not a blank canvas
    colours = np.unique(image.reshape(-1, 3) // 32, axis=0)
    assert len(colours) >= 8                                  # lines in several colours
    assert (image.reshape(-1, 3) < 100).all(axis=1).mean() > 0.002   # some dark ink (text)


def test_plot_writes_every_figure(tracked: Tracked) -> None:
    pytest.importorskip("matplotlib")
    result = CliRunner().invoke(main, ["plot", str(tracked.root), "--frames", "1,4"])
    assert result.exit_code == 0, result.output
    folder = tracked.out / "plots"
    names = ["angles.png", "errors.png", "similarity_0001.png", "similarity_0004.png"]
    assert sorted(p.name for p in folder.iterdir()) == sorted(names)
    for name in names:
        _assert_real_picture(folder / name)
    assert f"-> {folder}/" in result.output


def test_plot_without_ground_truth_skips_the_error_figure(tmp_path: Path, rig: StereoRig,
                                                          settings) -> None:
    pytest.importorskip("matplotlib")
    t = write_tracked_session(tmp_path / "s", rig, settings, ground_truth=False)
    out = tmp_path / "figs"
    result = CliRunner().invoke(main, ["plot", str(t.root), "-o", str(out)])
    assert result.exit_code == 0, result.output
    assert "no ground_truth.csv: no errors.png" in result.output
    names = sorted(p.name for p in out.iterdir())
    assert "errors.png" not in names and "angles.png" in names
    assert sum(n.startswith("similarity_") for n in names) == 2   # the default two frames


@pytest.mark.parametrize("photo_weight", [0.0, 0.3])
def test_width_1_curve_is_the_trackers_stored_curve(rig: StereoRig, settings, photo_weight
                                                    ) -> None:
    """An independent path to equation 13 agrees with `track_frame` wherever it scored, with
    the stereo cue too (any texture will do: both paths must add the same correlation)."""
    from tracked_artefacts import true_poses

    joints, _ = true_poses(3, settings)
    j = joints[1]
    masks = {c: arm_mask(rig, c, j) for c in ("left", "right")}
    noise = np.random.default_rng(5).normal(120.0, 40.0, (2, 480, 640)).astype(np.float32)
    grey = {"left": cv2.blur(noise[0], (5, 5)), "right": cv2.blur(noise[1], (5, 5))}
    track = dataclasses.replace(settings.track, photo_weight=photo_weight)
    subject = dataclasses.replace(settings.subject, sleeve_sag_mm=8.0)   # scored with it too
    result, curve, _ = tracking.track_frame(1, 0.0, j[0], j[3], masks, rig, subject,
                                            track, tracking.History(), grey=grey)
    alphas = tracking.alpha_grid(track.alpha_step_rad)
    # The plots take the trajectory's hand: the hand centre the tracker put back from the skin.
    hand = result.hand_mm
    curves = plots.similarity_curves(j[1], hand, alphas, masks, rig, subject, track, (1, 3, 5),
                                     grey)
    scored = np.isfinite(curve.similarity)
    assert scored.sum() > 20
    assert np.allclose(curves[1][scored], curve.similarity[scored], atol=1e-5)
    silhouette_only = plots.similarity_curves(j[1], hand, alphas, masks, rig, subject, track,
                                              (1,))[1]
    assert np.allclose(silhouette_only, curves[1]) == (photo_weight == 0)
    if photo_weight:
        return
    # wider arms sharpen the curve but keep its peak close (the paper's figure 5)
    peaks = [np.degrees(alphas[np.argmax(curves[w])]) for w in (1, 3, 5)]
    assert max(peaks) - min(peaks) <= 20
    for w in (3, 5):
        assert np.all((curves[w] >= 0) & (curves[w] <= 1))


def test_alpha_of_finds_an_elbow_on_its_circle(tracked: Tracked, settings) -> None:
    r = tracked.results[1]
    sub = settings.subject
    alpha = plots.alpha_of(r.elbow_mm, r.shoulder_mm, r.hand_mm, upper_arm_mm=sub.upper_arm_mm,
                           forearm_mm=sub.forearm_mm)
    assert alpha == pytest.approx(r.alpha_rad, abs=1e-4)


def test_default_frames_are_frames_with_a_pose(tracked: Tracked) -> None:
    from armcap_cli.trajectory import read_csv_trajectory

    traj = read_csv_trajectory(tracked.out / "trajectory.csv")
    frames = plots.default_frames(traj)
    assert len(frames) == 2 and 2 not in frames                # frame 2 has no hand


def test_plot_without_matplotlib_says_how_to_install(tracked: Tracked,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "matplotlib", None)       # import fails as if absent
    with pytest.raises(ArmcapError, match=r"pip install 'armcap\[plots\]'"):
        plots.pyplot()
    result = CliRunner().invoke(main, ["plot", str(tracked.root)])
    assert result.exit_code == 1
    assert result.output.strip() == ("Error: plots need matplotlib, which is not installed; "
                                     "install the plots extra: pip install 'armcap[plots]'")


def test_plot_frame_errors(tracked: Tracked) -> None:
    pytest.importorskip("matplotlib")
    runner = CliRunner()
    result = runner.invoke(main, ["plot", str(tracked.root), "--frames", "9"])
    assert result.exit_code == 1
    assert result.output.strip() == ("Error: --frames 9: trajectory.csv has frames 0..5; choose "
                                     "frames from that range")
    result = runner.invoke(main, ["plot", str(tracked.root), "--frames", "2"])
    assert result.exit_code == 1
    assert result.output.strip() == ("Error: --frames 2: status no_hand, so no elbow circle to "
                                     "plot; the nearest frame with a pose is 1")
    result = runner.invoke(main, ["plot", str(tracked.root), "--frames", "1,x"])
    assert result.exit_code == 2
    assert "give whole numbers separated by commas" in result.output


def test_plot_without_trajectory_says_run_track(make_session) -> None:
    pytest.importorskip("matplotlib")
    root = make_session()
    result = CliRunner().invoke(main, ["plot", str(root)])
    assert result.exit_code == 1
    assert result.output.strip().splitlines()[-1] == (
        f"Error: {root / 'armcap' / 'trajectory.csv'}: not found; run `armcap track {root}` "
        "first")
