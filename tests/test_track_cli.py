"""armcap track / evaluate from the command line: stale stages, several sessions, exit codes."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from armcap_cli import pipeline
from armcap_cli.cli import main
from armcap_cli.errors import StageError
from armcap_cli.similarity_store import read_similarity
from armcap_cli.trajectory import TRAJECTORY_COLUMNS, read_csv_trajectory


@pytest.fixture
def tracked(tracked_sample: Path, tmp_path: Path) -> Path:
    """A private copy (timestamps kept) of the tracked sample session."""
    dst = tmp_path / "s1"
    shutil.copytree(tracked_sample, dst)
    return dst


def test_outputs_follow_the_contract(tracked: Path) -> None:
    out = tracked / "armcap"
    header = (out / "trajectory.csv").read_text().splitlines()[0]
    assert header == ",".join(TRAJECTORY_COLUMNS)
    traj = read_csv_trajectory(out / "trajectory.csv")
    assert len(traj.frame) == 96 and traj.frame.tolist() == list(range(96))
    status = np.array(traj.status)
    ok = status == "ok"
    assert ok.mean() > 0.8
    assert set(status) <= {"ok", "reacquired", "no_head", "no_hand", "no_legal_pose"}
    # Frames without a pose are marked and their elbow left empty, not invented.
    pose = np.isin(status, ["ok", "reacquired"])
    assert np.isnan(traj.elbow_mm[~pose]).all() and np.isfinite(traj.elbow_mm[pose]).all()
    seg = np.linalg.norm(traj.elbow_mm[ok] - traj.shoulder_mm[ok], axis=1)
    assert np.allclose(seg, seg[0], atol=0.01)
    alpha, sim, reason = read_similarity(out / "similarity")
    assert sim.shape == reason.shape == (96, len(alpha))
    assert (out / "config.used.yaml").exists() and (out / "track_log.csv").exists()


def test_second_run_is_up_to_date_and_a_track_setting_reruns_only_track(tracked: Path) -> None:
    text = pipeline.track_session(tracked, quiet=True)
    assert text.splitlines() == [f"tracked: up to date -> {tracked / 'armcap' / 'trajectory.csv'}"]
    text = pipeline.track_session(tracked, quiet=True, overrides=["track.alpha_step_deg=4"])
    assert text.startswith("tracked: ") and "segmented" not in text and "calibrated" not in text
    _, sim, _ = read_similarity(tracked / "armcap" / "similarity")
    assert sim.shape[1] == 90
    text = pipeline.track_session(tracked, quiet=True, overrides=["triangulate.max_reproj_px=3"])
    assert "triangulated" in text and "tracked: " in text and "segmented" not in text


def test_table_1_reruns_segmentation_too(tracked: Path) -> None:
    # Segmentation tells the hand among look-alikes by the legal arm that ends at it
    # (`arm_end`): the joint limits are among its inputs, the tracker's other settings are not
    # (see the test above). Its blobs come out the same here, so triangulation, keyed on them,
    # stays up to date.
    text = pipeline.track_session(tracked, quiet=True,
                                  overrides=["track.limits.theta_e_deg=[0, 150]"])
    assert "segmented" in text and "tracked: " in text and "triangulated" not in text


def test_the_stereo_cue_off_reruns_only_track_and_changes_the_poses(tracked: Path) -> None:
    before = read_csv_trajectory(tracked / "armcap" / "trajectory.csv")
    off = ["track.photo_weight=0"]
    text = pipeline.track_session(tracked, quiet=True, overrides=off)
    assert text.startswith("tracked: ") and "segmented" not in text
    after = read_csv_trajectory(tracked / "armcap" / "trajectory.csv")
    assert after.status == before.status
    moved = np.abs(after.alpha_rad - before.alpha_rad)
    assert np.nanmax(moved) > np.radians(1.0)
    text = pipeline.track_session(tracked, quiet=True, overrides=off)
    assert text.splitlines() == [f"tracked: up to date -> {tracked / 'armcap' / 'trajectory.csv'}"]


def test_force_redoes_every_stage(tracked: Path) -> None:
    text = pipeline.track_session(tracked, quiet=True, force=True)
    for word in ("calibrated", "segmented", "triangulated", "tracked"):
        assert word in text


def test_several_sessions_one_failing_exit_code_and_the_rest_done(tracked: Path,
                                                                  tmp_path: Path) -> None:
    broken = tmp_path / "broken"
    shutil.copytree(tracked, broken)
    shutil.rmtree(broken / "armcap")
    (broken / "background" / "left.jpg").unlink()
    result = CliRunner().invoke(main, ["-q", "track", str(broken), str(tracked)])
    assert result.exit_code == 1
    assert f"Error: {broken}: " in result.output
    assert "background/left.png: missing" in result.output
    assert "Error: 1 of 2 sessions failed" in result.output
    assert (tracked / "armcap" / "trajectory.csv").exists()
    assert not (broken / "armcap" / "trajectory.csv").exists()


def test_evaluate_reports_and_beats_the_naive_choice(tracked: Path) -> None:
    runner = CliRunner()
    args = ["evaluate", str(tracked / "armcap" / "trajectory.csv"),
            str(tracked / "ground_truth.csv")]
    text = runner.invoke(main, args)
    assert text.exit_code == 0, text.output
    assert "elbow, naive alpha = 0" in text.output
    report = json.loads(runner.invoke(main, [*args, "--json"]).output)
    assert set(report["joints_mm"]) == {"head", "shoulder", "elbow", "hand"}
    elbow = report["joints_mm"]["elbow"]["median"]
    assert elbow < 0.5 * report["naive_alpha0_elbow_mm"]["median"]
    assert report["ok_rate"] > 0.8


def test_evaluate_errors_name_the_file(tmp_path: Path) -> None:
    bad = tmp_path / "t.csv"
    bad.write_text("frame,status\n0,ok\n")
    result = CliRunner().invoke(main, ["evaluate", str(bad), str(bad)])
    assert result.exit_code == 1
    assert f"Error: {bad}: missing column(s)" in result.output


def test_evaluate_gives_the_ok_rate_where_head_and_hand_are_visible(tracked: Path,
                                                                    tmp_path: Path) -> None:
    # A hidden hand cannot be measured: the ok rate over the frames where the truth's
    # visibility.csv has head and hand more than half visible in both views, beside the plain one.
    import csv

    traj_csv = tracked / "armcap" / "trajectory.csv"
    with traj_csv.open() as f:
        status = {int(r["frame"]): r["status"] for r in csv.DictReader(f)}
    with (tracked / "truth" / "visibility.csv").open() as f:
        rows = list(csv.DictReader(f))
    for r in rows[10:30]:          # the hand hidden in the right view for 20 frames
        r["hand_visible_right"] = "0.2"
    vis = tmp_path / "visibility.csv"
    with vis.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    cols = ("head_visible_left", "head_visible_right", "hand_visible_left", "hand_visible_right")
    measurable = [int(r["frame"]) for r in rows if all(float(r[c]) > 0.5 for c in cols)]
    assert len(measurable) <= 76
    want = sum(status[f] == "ok" for f in measurable) / len(measurable)
    result = CliRunner().invoke(main, ["evaluate", str(traj_csv), str(tracked / "ground_truth.csv"),
                                       "--visibility", str(vis), "--json"])
    assert result.exit_code == 0, result.output
    report = json.loads(result.output)
    assert report["measurable"] == len(measurable)
    assert report["ok_rate_measurable"] == pytest.approx(want)
    assert report["ok_rate"] == pytest.approx(sum(s == "ok" for s in status.values()) / 96)
    text = CliRunner().invoke(main, ["evaluate", str(traj_csv), str(tracked / "ground_truth.csv"),
                                     "--visibility", str(vis)]).output
    assert f"visible in both views: {len(measurable)} frames, {100 * want:.1f} % ok" in text


@pytest.mark.parametrize("peak", ["sequence", "exhaustive"])
def test_skin_offset_auto_is_estimated_once_per_session_and_reruns_only_track(tracked: Path,
                                                                               peak: str
                                                                               ) -> None:
    # The offset is a tracker setting in the subject section: segmentation does not read it.
    out = tracked / "armcap"
    mode = [f"track.peak={peak}"]
    if peak != "sequence":
        pipeline.track_session(tracked, quiet=True, overrides=mode)
    before = read_csv_trajectory(out / "trajectory.csv")

    def unslid() -> np.ndarray:
        notes = [line.split(",")[2] for line in
                 (out / "track_log.csv").read_text().splitlines()[1:]]
        return np.array(["slid" not in n for n in notes])

    plain = unslid()
    text = pipeline.track_session(tracked, quiet=True,
                                  overrides=[*mode, "subject.hand_skin_offset_mm=auto"])
    assert "segmented" not in text and "triangulated" not in text
    est = json.loads((out / "skin_offset.json").read_text())
    assert est["offset_mm"] in est["offsets_mm"] and est["frames"] > 10
    assert est["sampled_every"] == 4 and len(est["mean_similarity"]) == len(est["offsets_mm"])
    assert est["frames"] <= -(-96 // 4)
    assert f"hand skin offset {est['offset_mm']:g} mm (estimated)" in text
    after = read_csv_trajectory(out / "trajectory.csv")
    # where neither run slid the hand near full reach, the hand centre is put back towards the
    # shoulder by offset cos(beta): at most the offset
    ok = (np.array(after.status) == "ok") & (np.array(before.status) == "ok") & plain & unslid()
    assert ok.sum() > 30
    moved = np.linalg.norm(after.hand_mm[ok] - before.hand_mm[ok], axis=1)
    if est["offset_mm"] > 0:
        assert moved.max() <= est["offset_mm"] + 1e-3 and np.median(moved) > 0.2
    # back to a fixed offset: the estimate's file goes, it no longer describes the trajectory
    text = pipeline.track_session(tracked, quiet=True,
                                  overrides=[*mode, "subject.hand_skin_offset_mm=0"])
    assert not (out / "skin_offset.json").exists() and "hand skin offset" not in text
    again = read_csv_trajectory(out / "trajectory.csv")
    np.testing.assert_array_equal(again.hand_mm, before.hand_mm)


def test_sleeve_sag_auto_is_found_before_an_auto_skin_offset_and_recorded(tracked: Path) -> None:
    out = tracked / "armcap"
    before = read_csv_trajectory(out / "trajectory.csv")
    # the default: the sag is estimated
    sag = json.loads((out / "sleeve_sag.json").read_text())
    assert sag["sags_mm"] == [0, 4, 8, 12, 16, 20] and sag["sag_mm"] in sag["sags_mm"]
    assert not (out / "skin_offset.json").exists()
    # s1's sleeves are drawn without a sag (the sample is of the easy kind): the best mean is
    # near 0, and falls off past it
    means = sag["mean_similarity"]
    assert sag["sag_mm"] <= 4 and means[-1] < max(means) - 0.01
    text = pipeline.track_session(tracked, quiet=True,
                                  overrides=["subject.hand_skin_offset_mm=auto"])
    assert "segmented" not in text and "triangulated" not in text
    assert json.loads((out / "sleeve_sag.json").read_text()) == sag
    offset = json.loads((out / "skin_offset.json").read_text())
    assert offset["offset_mm"] in offset["offsets_mm"]
    for est, values in ((sag, "sags_mm"), (offset, "offsets_mm")):
        assert 10 < est["frames"] <= 24 and est["sampled_every"] == 4
        assert len(est["mean_similarity"]) == len(est[values])
    assert (f"hand skin offset {offset['offset_mm']:g} mm (estimated), sleeve sag "
            f"{sag['sag_mm']:g} mm (estimated)") in text
    # the plots score the way the tracker did: with the estimated sag read back
    figures = pipeline.run_plot(tracked, frames=[40], widths_px=(1,))
    assert "similarity_0040.png" in figures
    (out / "sleeve_sag.json").unlink()
    with pytest.raises(StageError, match="sleeve_sag.json: cannot read the estimated "
                                         "subject.sleeve_sag_mm"):
        pipeline.run_plot(tracked, frames=[40], widths_px=(1,))
    # a missing estimate makes the track stage stale
    assert "up to date" not in pipeline.track_session(tracked, quiet=True)
    assert (out / "sleeve_sag.json").exists()
    # at the paper's 0 the estimates' files go, and at the sag estimated the trajectory is the
    # default's
    text = pipeline.track_session(tracked, quiet=True, overrides=[
        f"subject.sleeve_sag_mm={sag['sag_mm']}"])
    assert not (out / "sleeve_sag.json").exists() and "sleeve sag" not in text
    np.testing.assert_array_equal(read_csv_trajectory(out / "trajectory.csv").elbow_mm,
                                  before.elbow_mm)
