"""`make bench`: throughput of each stage against the cost of merely decoding the same images.

    python -m armcap_cli.bench [SESSION] [--repeat N] [--json FILE]

Copies the session (default sample_sessions/s1) to a temporary folder and times, in one run:
decoding every stereo pair, calibrate, segment, triangulate, track alone, and the whole
pipeline (`track --force`). Reports frames per second, the ratio to decoding, and the peak
resident memory of each stage (run in a fresh process, so stages do not hide each other's peaks).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

STAGE_CODE = {
    "decode": "from armcap_cli.session import open_session, frame_source\n"
              "n = sum(1 for _ in frame_source(open_session(S)))",
    "calibrate": "from armcap_cli import pipeline\n"
                 "pipeline.run_calibrate(S, out=O, quiet=True)",
    "segment": "from armcap_cli import pipeline\n"
               "pipeline.run_segment(S, out=O, quiet=True)",
    "triangulate": "from armcap_cli import pipeline\n"
                   "pipeline.run_triangulate(S, out=O, quiet=True)",
    "track": "from armcap_cli import pipeline\n"
             "s = pipeline.open_session(S)\n"
             "r = pipeline.resolve_config(s, config_file=None, overrides=())\n"
             "pipeline._track_stage(O, r, s, quiet=True)",
    "pipeline": "from armcap_cli import pipeline\n"
                "pipeline.track_session(S, out=O, force=True, quiet=True)",
}
# Rendering cost of `armcap synth`, one core: 10 frames (20 images) and 2 calibration views.
SYNTH_CODE = ("from armcap_cli import synth_writer\n"
              "synth_writer.write_session(O / 'synth', seed=12345, n_frames=10, "
              "variant='standard', image_format='png', force=True, "
              "progress=lambda it, total, desc: it, workers=1, n_views=2)")
SYNTH_IMAGES = 24


def _time_stage(stage: str, session: Path, out: Path) -> tuple[float, float]:
    """Wall time (s) and peak RSS (MiB) of one stage in a fresh interpreter."""
    code = (f"import time, resource\nfrom pathlib import Path\nS = Path({str(session)!r})\n"
            f"O = Path({str(out)!r})\nt = time.perf_counter()\n{STAGE_CODE[stage]}\n"
            "dt = time.perf_counter() - t\n"
            "print(dt, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=False, env={**os.environ, "PYTHONHASHSEED": "0"})
    if done.returncode != 0:
        raise SystemExit(f"bench: stage {stage} failed:\n{done.stderr}")
    seconds, rss = done.stdout.split()[-2:]
    return float(seconds), float(rss)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("session", nargs="?", type=Path, default=ROOT / "sample_sessions" / "s1")
    parser.add_argument("--repeat", type=int, default=1, help="best of N runs per stage")
    parser.add_argument("--json", type=Path, default=ROOT / "bench_out" / "bench.json")
    args = parser.parse_args(argv)

    from armcap_cli.session import frame_source, open_session

    with tempfile.TemporaryDirectory(prefix="armcap-bench-") as tmp:
        session = Path(tmp) / args.session.name
        shutil.copytree(args.session, session, ignore=shutil.ignore_patterns("armcap"))
        out = session / "armcap"
        source = frame_source(open_session(session))
        n = len(source)
        results = {}
        for stage in STAGE_CODE:
            runs = [_time_stage(stage, session, out) for _ in range(max(args.repeat, 1))]
            results[stage] = {"seconds": min(r[0] for r in runs),
                              "peak_rss_mib": max(r[1] for r in runs)}
        STAGE_CODE["synth"] = SYNTH_CODE
        synth_s, _ = _time_stage("synth", session, out)
    decode = results["decode"]["seconds"]
    w, h = source.image_size_px
    lines = [f"armcap bench: {args.session} ({n} stereo pairs, {w}x{h}, {source.kind}), "
             f"{os.cpu_count()} cores, python {sys.version.split()[0]}",
             f"{'stage':<12} {'seconds':>8} {'pairs/s':>8} {'x decode':>9} {'peak MiB':>9}"]
    for stage, r in results.items():
        per_frame = stage not in ("calibrate",)
        fps = n / r["seconds"] if per_frame else float("nan")
        ratio = r["seconds"] / decode
        lines.append(f"{stage:<12} {r['seconds']:8.2f} {fps:8.1f} {ratio:9.2f} "
                     f"{r['peak_rss_mib']:9.0f}")
    lines.append(f"synth: {synth_s / SYNTH_IMAGES:.2f} s per 640x480 image on one core "
                 f"(scene set-up included; {SYNTH_IMAGES} images in {synth_s:.1f} s)")
    print("\n".join(lines))
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({"session": str(args.session), "pairs": n,
                                     "image_size_px": [w, h], "stages": results,
                                     "synth_s_per_image": synth_s / SYNTH_IMAGES,
                                     "time": time.strftime("%Y-%m-%d %H:%M:%S"),
                                     "maxrss_self_mib":
                                         resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
                                         / 1024}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
