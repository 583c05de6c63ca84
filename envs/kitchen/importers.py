"""Read real kitchen demonstrations from a local path into the kitchen's arrays (``envs.kitchen.dataset``
stores them; this module imports none of it).

Layouts:

``harness`` (HDF5)
    A file ``harness data kitchen --export`` wrote (``harness.datastore``): the dataset store reads it
    back into the exact arrays, so ``envs.kitchen.dataset.import_dataset`` hands it there.
``d4rl`` (HDF5)
    D4RL's ``kitchen-*`` files: datasets ``observations`` (N, 60), ``actions`` (N, 9) and
    ``terminals`` / ``timeouts`` (N,) at the root; an episode ends where either is true.
``minari`` (HDF5)
    Minari's layout: groups ``episode_<k>`` holding ``actions`` (n, 9) and ``observations``,
    either an array or a group whose ``observation`` is the env's 59-d observation (n + 1 rows:
    Minari stores the final observation too, which has no action and is dropped).
``relay`` (NumPy)
    The 566-trajectory release of the paper's human data: ``observations_seq.npy`` (D, T, 60),
    ``actions_seq.npy`` (D, T, 9) and ``existence_mask.npy`` (D, T), 1 where a step exists.

State mapping to the paper's 30-d state: the 60-d observations of ``d4rl`` and ``relay`` are
robot qpos (9) + object qpos (21) + the goal (30), so the state is their first 30 columns.
The 59-d ``observation`` of ``minari`` (FrankaKitchen-v1) is robot qpos (0:9), robot qvel (9:18),
object qpos (18:39), object qvel (39:59): the state is columns 0:9 and 18:39.

Task sequences of imported demonstrations are recomputed from the states with the env's own
rule (a task is complete when its object qpos is within 0.3, L2, of its goal), so summaries and
the metrics compare them with rollouts on equal terms.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

import numpy as np

from envs.kitchen.tasks import ACTION_DIM, N_SEQ, STATE_DIM, TASKS
from harness.datastore import DatasetError, is_export

#: the env's completion rule (gymnasium-robotics kitchen_env.py): object qpos indices (into the 30-d
#: state, robot qpos first) and goals, threshold 0.3
TASK_COLUMNS = {"bottom burner": [11, 12], "top burner": [15, 16], "light switch": [17, 18],
                "slide cabinet": [19], "hinge cabinet": [20, 21], "microwave": [22],
                "kettle": [23, 24, 25, 26, 27, 28, 29]}
TASK_GOALS = {"bottom burner": [-0.88, -0.01], "top burner": [-0.92, -0.01], "light switch": [-0.69, -0.05],
              "slide cabinet": [0.37], "hinge cabinet": [0.0, 1.45], "microwave": [-0.75],
              "kettle": [-0.23, 0.75, 1.62, 0.99, 0.0, 0.0, -0.06]}
THRESHOLD = 0.3
LAYOUTS = ("harness", "d4rl", "minari", "relay")


def completions(states: np.ndarray) -> list[tuple[str, int]]:
    """(task, step) in the order tasks first meet the completion rule along a state sequence."""
    out = []
    for task in TASKS:
        d = np.linalg.norm(states[:, TASK_COLUMNS[task]] - np.array(TASK_GOALS[task]), axis=1)
        hit = np.flatnonzero(d < THRESHOLD)
        if len(hit):
            out.append((task, int(hit[0])))
    return sorted(out, key=lambda x: x[1])


def detect(path: Path) -> str:
    if path.is_dir():
        if (path / "observations_seq.npy").exists():
            return "relay"
        raise DatasetError(f"{path}: a directory without observations_seq.npy; valid layouts: "
                           f"{', '.join(LAYOUTS)}")
    if path.suffix.lower() in (".hdf5", ".h5"):
        import h5py

        if is_export(path):
            return "harness"
        try:
            with h5py.File(path, "r") as f:
                if "observations" in f and "actions" in f:
                    return "d4rl"
                if any(k.startswith("episode_") for k in f):
                    return "minari"
                keys = ", ".join(list(f)[:8])
        except OSError as e:
            raise DatasetError(f"{path}: not a readable HDF5 file ({e})") from None
        raise DatasetError(f"{path}: HDF5 without 'observations'/'actions' or 'episode_*' groups "
                           f"(has: {keys})")
    raise DatasetError(f"{path}: not an .hdf5/.h5 file or a directory with observations_seq.npy; "
                       f"valid layouts: {', '.join(LAYOUTS)}")


def _episodes_d4rl(path: Path) -> list[tuple[np.ndarray, np.ndarray]]:
    import h5py

    with h5py.File(path, "r") as f:
        obs, act = np.asarray(f["observations"]), np.asarray(f["actions"])
        ends = np.zeros(len(act), dtype=bool)
        for key in ("terminals", "timeouts"):
            if key in f:
                ends |= np.asarray(f[key]).astype(bool).reshape(-1)
    _check(path, "observations", obs, 60)
    _check(path, "actions", act, ACTION_DIM)
    if len(obs) != len(act):
        raise DatasetError(f"{path}: {len(obs)} observations but {len(act)} actions")
    ends[-1] = True
    cuts = np.flatnonzero(ends) + 1
    starts = np.concatenate([[0], cuts[:-1]])
    return [(obs[s:e, :STATE_DIM], act[s:e]) for s, e in zip(starts, cuts, strict=True) if e > s]


def _episodes_minari(path: Path) -> list[tuple[np.ndarray, np.ndarray]]:
    import h5py

    from envs.kitchen.sim import STATE_COLUMNS

    out = []
    with h5py.File(path, "r") as f:
        names = sorted((k for k in f if k.startswith("episode_")), key=lambda k: int(k.split("_")[1]))
        for name in names:
            g = f[name]
            if "actions" not in g or "observations" not in g:
                raise DatasetError(f"{path}: group {name} lacks 'actions' or 'observations'")
            act = np.asarray(g["actions"])
            o = g["observations"]
            obs = np.asarray(o["observation"] if isinstance(o, h5py.Group) else o)
            _check(path, f"{name}/observations", obs, 59)
            _check(path, f"{name}/actions", act, ACTION_DIM)
            out.append((obs[:len(act)][:, STATE_COLUMNS], act))
    return out


def _episodes_relay(path: Path) -> list[tuple[np.ndarray, np.ndarray]]:
    files = {k: path / f"{k}.npy" for k in ("observations_seq", "actions_seq", "existence_mask")}
    for p in files.values():
        if not p.is_file():
            raise DatasetError(f"{p}: missing (the relay layout needs "
                               f"{', '.join(f.name for f in files.values())})")
    try:
        obs, act, mask = (np.load(p) for p in files.values())
    except (OSError, ValueError) as e:
        raise DatasetError(f"{path}: unreadable .npy ({e})") from None
    if obs.ndim != 3 or obs.shape[2] < STATE_DIM:
        raise DatasetError(f"{files['observations_seq']}: shape {obs.shape}, expected (demos, steps, 60)")
    if act.shape[:2] != obs.shape[:2] or act.shape[2] != ACTION_DIM:
        raise DatasetError(f"{files['actions_seq']}: shape {act.shape}, expected "
                           f"{obs.shape[:2] + (ACTION_DIM,)}")
    mask = mask.reshape(obs.shape[:2]).astype(bool)
    return [(obs[i, mask[i], :STATE_DIM], act[i, mask[i]]) for i in range(len(obs)) if mask[i].any()]


def _check(path: Path, key: str, a: np.ndarray, width: int) -> None:
    if a.ndim != 2 or a.shape[1] != width:
        raise DatasetError(f"{path}: '{key}' has shape {a.shape}, expected (n, {width})")


READERS = {"d4rl": _episodes_d4rl, "minari": _episodes_minari, "relay": _episodes_relay}


def layout_of(path: Path, layout: str = "") -> str:
    """The layout of ``path``: ``layout`` when given (checked), else detected."""
    if not path.exists():
        raise DatasetError(f"{path}: no such file or directory")
    if layout and layout not in LAYOUTS:
        raise DatasetError(f"unknown layout {layout!r}; valid layouts: {', '.join(LAYOUTS)}")
    return layout or detect(path)


def read(path: Path, layout: str) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """The kitchen arrays and manifest of the real demonstrations at ``path`` (a layout of ``READERS``)."""
    episodes = READERS[layout](path)
    if not episodes:
        raise DatasetError(f"{path}: no demonstrations found")
    seqs, steps = [], []
    for states, _ in episodes:
        done = completions(states)[:N_SEQ]
        seqs.append([TASKS.index(t) for t, _ in done] + [-1] * (N_SEQ - len(done)))
        steps.append([s for _, s in done] + [-1] * (N_SEQ - len(done)))
    arrays: dict[str, Any] = {
        "states": np.concatenate([s for s, _ in episodes]).astype(np.float64),
        "actions": np.concatenate([a for _, a in episodes]).astype(np.float64),
        "lengths": np.array([len(a) for _, a in episodes], dtype=np.int64),
        "sequences": np.array(seqs, dtype=np.int8), "steps": np.array(steps, dtype=np.int32),
        "reset_seeds": np.full(len(episodes), -1, dtype=np.int64),
    }
    h = hashlib.sha256(str(path.resolve()).encode()).hexdigest()[:8]
    manifest = {"source": f"imported {layout}: {path.resolve()}", "generator": f"import-{layout}",
                "layout": layout, "path_hash": h, "count": len(episodes)}
    return arrays, manifest
