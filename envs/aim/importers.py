"""Importer for the CSGO aim-train expert dataset of Pearce & Zhu (2022), the paper's video-game data.

Its layout, as its authors document it (github.com/TeaPearce/Counter-Strike_Behavioural_Cloning, README
"Structure of .hdf5 files", and the action encoding of its config.py): ``dataset_aim_expert/
hdf5_aim_july2021_expert_<n>.hdf5``, 45 files of 1000 consecutive frames (about a minute of play at 16
frames a second) each; in a file, for frame ``i``: ``frame_i_x`` the screenshot (150, 280, 3) uint8,
``frame_i_y`` the action as one flat vector [11 keys, left click, right click, 23 one-hot mouse-x bins,
15 one-hot mouse-y bins] (51 values), ``frame_i_helperarr`` [kill, death]. The mouse bins are the
values below, in the game's mouse units (not degrees). Each file becomes one episode; the action is
(mouse x, mouse y, left click). This module reads the files into the aim's arrays; ``envs.aim.dataset``
stores them (this module imports none of it).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np

from harness.datastore import DatasetError

#: the documented discretisation of the recorded mouse movement (game units per frame)
MOUSE_X = (-1000.0, -500.0, -300.0, -200.0, -100.0, -60.0, -30.0, -20.0, -10.0, -4.0, -2.0, -0.0, 2.0, 4.0,
           10.0, 20.0, 30.0, 60.0, 100.0, 200.0, 300.0, 500.0, 1000.0)
MOUSE_Y = (-200.0, -100.0, -50.0, -20.0, -10.0, -4.0, -2.0, -0.0, 2.0, 4.0, 10.0, 20.0, 50.0, 100.0, 200.0)
N_KEYS = 11
Y_LENGTH = N_KEYS + 2 + len(MOUSE_X) + len(MOUSE_Y)  # 51


def _files(path: Path) -> list[Path]:
    if path.is_file():
        return [path]
    if not path.is_dir():
        raise DatasetError(f"--import {path}: no such file or directory")
    files = list(path.glob("*.hdf5"))
    if not files:
        raise DatasetError(f"--import {path}: no .hdf5 files (expected hdf5_aim_july2021_expert_<n>.hdf5)")

    def number(p: Path) -> tuple[int, str]:
        m = re.search(r"(\d+)$", p.stem)
        return (int(m.group(1)) if m else -1, p.name)

    return sorted(files, key=number)


def read_file(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(frames (T, 3, 150, 280) uint8, actions (T, 3), helper (T, 2)) of one file, frames in order."""
    import h5py

    frames, actions, helper = [], [], []
    with h5py.File(path, "r") as f:
        i = 0
        while f"frame_{i}_x" in f:
            x, y = np.asarray(f[f"frame_{i}_x"]), np.asarray(f[f"frame_{i}_y"], dtype=np.float64).reshape(-1)
            if x.ndim != 3 or x.shape[-1] != 3:
                raise DatasetError(f"{path}: frame_{i}_x has shape {x.shape}, expected (height, width, 3)")
            if len(y) != Y_LENGTH:
                raise DatasetError(f"{path}: frame_{i}_y has {len(y)} values, expected {Y_LENGTH} (11 "
                                   "keys, 2 clicks, 23 mouse-x and 15 mouse-y bins)")
            mx = y[N_KEYS + 2 : N_KEYS + 2 + len(MOUSE_X)]
            my = y[N_KEYS + 2 + len(MOUSE_X) :]
            if not (np.isclose(mx.sum(), 1) and np.isclose(my.sum(), 1)):
                raise DatasetError(f"{path}: frame_{i}_y's mouse-x and mouse-y blocks must each be one-hot "
                                   f"(sums {mx.sum():g} and {my.sum():g})")
            actions.append((MOUSE_X[int(np.argmax(mx))], MOUSE_Y[int(np.argmax(my))], float(y[N_KEYS] > 0.5)))
            frames.append(x.astype(np.uint8).transpose(2, 0, 1))
            key = f"frame_{i}_helperarr"
            helper.append(np.asarray(f[key], dtype=np.float64).reshape(-1)[:2] if key in f else np.zeros(2))
            i += 1
    if not frames:
        raise DatasetError(f"{path}: no frame_0_x: not a file of the CSGO behavioural-cloning layout")
    return np.stack(frames), np.asarray(actions, np.float32), np.stack(helper)


def read_csgo(path: Path, history: int) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """The aim arrays and manifest of the files at ``path`` (a directory of them, or one file), each episode's
    first frame stored ``history - 1`` more times before it (a reset's window)."""
    files = _files(path)
    store, starts, actions, lengths = [], [], [], []
    stats: dict[str, list[int]] = {k: [] for k in ("seeds", "kills", "shots", "head_hits", "body_hits",
                                                   "hurts", "preference")}
    n = 0
    for e, file in enumerate(files):
        frames, acts, helper = read_file(file)
        padded = np.concatenate([np.repeat(frames[:1], history - 1, axis=0), frames])
        store.append(padded)
        starts.extend(n + t for t in range(len(frames)))
        n += len(padded)
        actions.append(acts)
        lengths.append(len(frames))
        for key, value in (("seeds", e), ("kills", int(helper[:, 0].sum())), ("shots", int(acts[:, 2].sum())),
                           ("head_hits", 0), ("body_hits", 0), ("hurts", int(helper[:, 1].sum())),
                           ("preference", -1)):
            stats[key].append(value)
    shapes = {s.shape[1:] for s in store}
    if len(shapes) != 1:
        raise DatasetError(f"--import {path}: the files' frames differ in size: {sorted(shapes)}")
    h, w = next(iter(shapes))[1:]
    arrays = {"frames": np.concatenate(store), "starts": np.asarray(starts, np.int64),
              "actions": np.concatenate(actions), "lengths": np.asarray(lengths, np.int64)}
    arrays |= {k: np.asarray(v, np.int64) for k, v in stats.items()}
    manifest = {"source": str(path), "layout": "csgo-bc-hdf5", "generator": "import-csgo-bc-hdf5",
                "files": [f.name for f in files], "seed": -1, "width": int(w), "height": int(h),
                "history": history, "action_units": "game mouse units per frame (dx, dy), left click 0/1"}
    return arrays, manifest
