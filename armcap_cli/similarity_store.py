"""`<out>/similarity/`: per-frame similarity over alpha and why each alpha was rejected.

Three .npy arrays, written frame by frame through memory maps (flat memory for any session
length) into a temporary folder that is renamed into place at the end: `alpha_deg.npy` (A,),
`similarity.npy` (F, A) float32 (NaN = not scored), `reason.npy` (F, A) uint8 with the codes
in `legend.json`. numpy alone reads them back (`np.load(..., mmap_mode="r")`).
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
from numpy.lib.format import open_memmap

from armcap_cli.errors import StageError
from armcap_cli.tracking import REASONS, Curve


class SimilarityWriter:
    """Write curves for frames 0..F-1; `commit()` moves the folder into place."""

    def __init__(self, folder: Path, n_frames: int, alpha_rad: np.ndarray) -> None:
        self.folder = Path(folder)
        self.tmp = self.folder.with_name(f".{self.folder.name}.tmp-{os.getpid()}")
        shutil.rmtree(self.tmp, ignore_errors=True)
        self.tmp.mkdir(parents=True)
        n_alpha = len(alpha_rad)
        np.save(self.tmp / "alpha_deg.npy", np.degrees(alpha_rad).astype(np.float64))
        self.similarity = open_memmap(self.tmp / "similarity.npy", "w+", np.float32,
                                      (n_frames, n_alpha))
        self.similarity[:] = np.nan
        self.reason = open_memmap(self.tmp / "reason.npy", "w+", np.uint8, (n_frames, n_alpha))
        (self.tmp / "legend.json").write_text(json.dumps(
            {"reason": dict(enumerate(REASONS)),
             "similarity": "equation 13 (soft or binary match, see config.used.yaml), mean of "
                           "the cameras used; NaN where the alpha was not scored"}, indent=1))

    def write(self, k: int, curve: Curve) -> None:
        self.similarity[k] = curve.similarity
        self.reason[k] = curve.reason

    def commit(self) -> None:
        self.similarity.flush()
        self.reason.flush()
        del self.similarity, self.reason
        old = self.folder.with_name(f".{self.folder.name}.old-{os.getpid()}")
        if self.folder.exists():
            os.replace(self.folder, old)
        os.replace(self.tmp, self.folder)
        shutil.rmtree(old, ignore_errors=True)

    def abort(self) -> None:
        for name in ("similarity", "reason"):
            if hasattr(self, name):
                delattr(self, name)
        shutil.rmtree(self.tmp, ignore_errors=True)


def read_similarity(folder: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(alpha_deg (A,), similarity (F, A), reason (F, A)), memory-mapped."""
    folder = Path(folder)
    try:
        return (np.load(folder / "alpha_deg.npy"),
                np.load(folder / "similarity.npy", mmap_mode="r"),
                np.load(folder / "reason.npy", mmap_mode="r"))
    except FileNotFoundError as exc:
        raise StageError(f"{folder}: {Path(exc.filename).name} missing; run armcap track "
                         "first") from None
