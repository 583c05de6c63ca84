"""The aim game's demonstrations: the scripted human-like player's episodes, cached and fingerprinted.

The sets live in the harness's one dataset store (``harness.datastore``: a directory per set under
``$HARNESS_DATA_DIR``, default ``results/data``, checked on load, exported and imported as one HDF5 file).
The aim's arrays: ``frames`` (every frame once, each episode's first frame repeated ``HISTORY - 1``
times before it, as a reset shows it; uint8 (F, 3, h, w)), ``starts`` (each tuple's first frame),
``actions`` (N, 3: mouse dx, dy in degrees, click 0/1), ``lengths`` (tuples per episode) and
per-episode ``seeds``, ``kills``, ``shots``, ``head_hits``, ``body_hits``, ``hurts``, ``preference``; the
manifest holds the generator's settings. The fingerprint covers what a model trains on (``frames``,
``starts``, ``actions``: the same value as before the store). An export's observations are each step's newest
frame (the windows are rebuilt from them and the lengths).

The default set: 45,000 tuples (the paper's count) from episodes of 30 game seconds (480 steps); the
last episode is cut to make the count exact. Held-out episodes (another generator seed) give the
validation loss and the table's human row.
"""

from __future__ import annotations

import itertools
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from envs.aim import importers
from envs.aim.game import AimGame
from envs.aim.player import PREFERENCES, ScriptedPlayer
from harness.config import option
from harness.datastore import (
    DatasetError,  # noqa: F401  (the store's: callers name it ad.DatasetError)
    Store,
    StoreBuilder,
    StoredSet,
    StoreOptions,
    card_path,
    data_dir,
    progress_bar,
)

HISTORY = 4
DEFAULT_TUPLES = 45_000
DEFAULT_SEED = 0
#: held-out episodes: their generator seed and count (4,800 tuples at 480 an episode; a tenth of a smaller
#: set's)
VALIDATION_SEED, VALIDATION_EPISODES = 1, 10
EPISODE_SECONDS = 30.0
GENERATOR_VERSION = "aim-scripted-2"  # 2: the on-screen, scanning, resting-hand player; 1.5 arrivals a second
ARRAYS = ("frames", "starts", "actions", "lengths", "seeds", "kills", "shots", "head_hits", "body_hits",
          "hurts", "preference")


@dataclass(frozen=True)
class AimData(StoredSet):
    """A loaded aim dataset (the module docstring says what its arrays are; ``episodes``: the per-episode
    ones)."""

    frames: np.ndarray
    starts: np.ndarray
    actions: np.ndarray
    lengths: np.ndarray
    episodes: dict[str, np.ndarray]

    def episode_actions(self) -> list[np.ndarray]:
        bounds = np.concatenate([[0], np.cumsum(self.lengths)])
        return [self.actions[a:b] for a, b in itertools.pairwise(bounds)]

    @property
    def game_minutes(self) -> float:
        return float(self.lengths.sum()) / 16 / 60


class AimStore(Store[AimData]):
    """Frames are stored once, each episode's first ``HISTORY - 1`` more times before it (a reset's window):
    an export's observations are each step's newest frame, the rest rebuilt from them."""

    def observations(self, arrays: dict[str, np.ndarray]) -> np.ndarray:
        return arrays["frames"][arrays["starts"] + HISTORY - 1]

    def from_observations(self, observations: np.ndarray,
                          arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        frames, starts, n = [], [], 0
        for a, b in itertools.pairwise(np.concatenate([[0], np.cumsum(arrays["lengths"])])):
            frames += [np.repeat(observations[a:a + 1], HISTORY - 1, axis=0), observations[a:b]]
            starts.append(n + np.arange(b - a, dtype=np.int64))
            n += b - a + HISTORY - 1
        return {"frames": np.concatenate(frames), "starts": np.concatenate(starts), **arrays}


def generate(n_tuples: int = DEFAULT_TUPLES, seed: int = DEFAULT_SEED, width: int = 96, height: int = 54,
             progress: Callable[[int, int], None] | None = None,
             n_episodes: int | None = None) -> dict[str, np.ndarray]:
    """Play episodes with the scripted player until ``n_tuples`` (or ``n_episodes`` whole episodes)."""
    game = AimGame(width=width, height=height, history=HISTORY, episode_seconds=EPISODE_SECONDS)
    per_episode = game.cfg.steps
    if n_episodes is None:
        n_episodes = -(-n_tuples // per_episode)
    else:
        n_tuples = n_episodes * per_episode
    player = ScriptedPlayer()
    frames, starts, actions, lengths = [], [], [], []
    stats: dict[str, list[int]] = {k: [] for k in ("seeds", "kills", "shots", "head_hits", "body_hits",
                                                   "hurts", "preference")}
    n_frames = 0
    for e in range(n_episodes):
        ep_seed = seed * 100_003 + e
        game.reset(seed=ep_seed)
        player.reset(np.random.default_rng([ep_seed, 1]))
        keep = min(per_episode, n_tuples - sum(lengths))
        ep_frames = [game.frames[-1]] * HISTORY  # the reset's window: its first frame, history times
        for t in range(keep):
            a = player.act(game)
            starts.append(n_frames + t)
            actions.append(a)
            game.step(a)
            if t < keep - 1:
                ep_frames.append(game.frames[-1])
        frames.extend(ep_frames)
        n_frames += len(ep_frames)
        lengths.append(keep)
        for key, value in (("seeds", ep_seed), ("kills", game.stats["kills"]), ("shots", game.stats["shots"]),
                           ("head_hits", game.stats["head_hits"]), ("body_hits", game.stats["body_hits"]),
                           ("hurts", game.stats["hurts"]),
                           ("preference", PREFERENCES.index(player.preference))):
            stats[key].append(value)
        if progress is not None:
            progress(e + 1, n_episodes)
    out = {"frames": np.stack(frames).astype(np.uint8), "starts": np.asarray(starts, np.int64),
           "actions": np.asarray(actions, np.float32), "lengths": np.asarray(lengths, np.int64)}
    return out | {k: np.asarray(v, np.int64) for k, v in stats.items()}


def write(directory: Path, arrays: dict[str, np.ndarray], manifest: dict[str, Any]) -> AimData:
    """Write a dataset atomically (``harness.datastore.Store.write``) and load it back."""
    return STORE.write(directory, arrays, manifest)


def load(directory: Path) -> AimData:
    """Load and verify a dataset directory; DatasetError names the file that is wrong."""
    return STORE.load(directory)


#: ``--import``'s dataset name for the CSGO data
IMPORTED = "aim-imported"


def import_path(path: Path, name: str = "") -> AimData:
    """``--import``: a file ``harness data aim --export`` wrote (under its own name, or ``name``), else the
    CSGO aim-train data of Pearce & Zhu (a directory of its files, or one; ``name`` default
    ``aim-imported``)."""
    from harness.datastore import is_export

    if is_export(path):
        return STORE.import_export(path, name=name)
    return import_csgo(path, name or IMPORTED)


def import_csgo(path: Path, name: str = IMPORTED) -> AimData:
    """Read the CSGO aim-train files at ``path`` (``envs.aim.importers``) into an aim dataset ``name``."""
    arrays, manifest = importers.read_csgo(path, HISTORY)
    return write(data_dir() / name, arrays, manifest)


def scripted_name(n_tuples: int, seed: int, width: int, height: int) -> str:
    size = "" if (width, height) == (96, 54) else f"-{width}x{height}"
    return (f"aim-scripted{size}"
            + ("" if (n_tuples, seed) == (DEFAULT_TUPLES, DEFAULT_SEED) else f"-{n_tuples}-s{seed}"))


def episodes_name(n_episodes: int, seed: int, width: int, height: int) -> str:
    return f"aim-scripted-{width}x{height}-{n_episodes}ep-s{seed}"


def scripted(n_tuples: int = DEFAULT_TUPLES, seed: int = DEFAULT_SEED, width: int = 96, height: int = 54,
             rebuild: bool = False, quiet: bool = True, desc: str = "aim demonstrations",
             n_episodes: int | None = None) -> tuple[AimData, bool]:
    """The scripted set (built and cached on first use); returns (data, built now)."""
    name = (scripted_name(n_tuples, seed, width, height) if n_episodes is None
            else episodes_name(n_episodes, seed, width, height))
    settings = {"n_tuples_asked": n_tuples, "seed": seed, "width": width, "height": height,
                "episode_seconds": EPISODE_SECONDS, "history": HISTORY, "episodes_asked": n_episodes}
    directory, want = data_dir() / name, {**settings, "generator": GENERATOR_VERSION}
    again = (f"build it again with `harness data aim --tuples {n_tuples} --seed {seed} --width {width} "
             f"--height {height} --rebuild`" if n_episodes is None
             else f"remove {directory} (`harness run` builds it again)")

    def build() -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        with progress_bar(desc, "episode", quiet) as update:
            return generate(n_tuples, seed, width, height, update, n_episodes), want

    return STORE.build(directory, want, again, build, rebuild)


def summary(data: AimData) -> dict[str, Any]:
    ep = data.episodes
    minutes = data.lengths / 16 / 60
    acts = data.actions
    hits = ep["head_hits"].sum() + ep["body_hits"].sum()
    prefs = Counter(PREFERENCES[i] for i in ep["preference"] if i >= 0)  # -1: not known (imported)
    return {"name": data.name, "fingerprint": data.fingerprint, "tuples": len(acts),
            "episodes": len(data.lengths), "game_minutes": round(float(minutes.sum()), 2),
            "frame_shape": list(data.frames.shape[1:]), "history": HISTORY,
            "kills_per_minute": round(float(ep["kills"].sum() / minutes.sum()), 2),
            "accuracy": round(float(hits / max(ep["shots"].sum(), 1)), 3),
            "head_share_of_hits": round(float(ep["head_hits"].sum() / max(hits, 1)), 3),
            "hurts_per_minute": round(float(ep["hurts"].sum() / minutes.sum()), 2),
            "click_share": round(float((acts[:, 2] > 0.5).mean()), 3),
            "still_share": round(float((np.abs(acts[:, :2]).max(1) < 1e-6).mean()), 3),
            "mouse_abs_mean_deg": [round(float(v), 3) for v in np.abs(acts[:, :2]).mean(0)],
            "mouse_abs_p99_deg": [round(float(v), 2) for v in np.percentile(np.abs(acts[:, :2]), 99, axis=0)],
            "target_preference": {p: int(prefs.get(p, 0)) for p in PREFERENCES}}


def summary_text(s: dict[str, Any]) -> str:
    return "\n".join([
        (f"{s['name']} ({s['fingerprint']}): {s['tuples']:,} tuples, {s['episodes']} episodes, "
        f"{s['game_minutes']} game minutes, frames {tuple(s['frame_shape'])} x history {s['history']}"),
        (f"kills per minute {s['kills_per_minute']}, accuracy {s['accuracy']}, head share of hits "
        f"{s['head_share_of_hits']}, hurts per minute {s['hurts_per_minute']}"),
        (f"clicks in {s['click_share']:.1%} of steps, still in {s['still_share']:.1%}; mean |mouse| "
        f"{s['mouse_abs_mean_deg']} deg, 99th percentile {s['mouse_abs_p99_deg']} deg"),
        "target preference by episode: " + ", ".join(f"{k} {v}" for k, v in s["target_preference"].items()),
    ])


def write_card(data: AimData, out_dir: Path) -> Path:
    """A dataset card (Markdown) beside the data: what it is, how it was made, its summary."""
    s = summary(data)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = card_path(out_dir, data.name)
    if "source" in data.manifest:  # imported
        m = data.manifest
        path.write_text("\n".join([
            f"# {s['name']}", "",
            (f"The CSGO aim-train expert data of Pearce & Zhu (2022), imported from `{m['source']}` "
             f"({len(m['files'])} files of the {m['layout']} layout; envs/aim/importers.py). Actions: "
             f"{m['action_units']}."), "",
            "## Summary", "", "```", summary_text(s), "```", ""]))
        return path
    path.write_text("\n".join([
        f"# {s['name']}", "",
        ("Demonstrations of the aim game (`aim-v0`) by the scripted human-like player "
        "(`envs/aim/player.py`), which sees the true game state: a target chosen by a preference drawn per "
        "episode, a reaction delay of 150-250 ms, overshooting saccades and corrections, signal-dependent "
        "motor noise, the head or the body as the aim point, clicks in bursts."), "",
        f"- generator `{data.manifest['generator']}`, seed {data.manifest['seed']}, fingerprint "
        f"`{s['fingerprint']}`"
        + (f" (imported from the export `{data.manifest['imported_from']}`)"
           if "imported_from" in data.manifest else ""),
        (f"- {s['tuples']:,} (observation, action) tuples in {s['episodes']} episodes of up to "
        f"{EPISODE_SECONDS:.0f} game seconds (16 steps a second: 8 Hz at half speed)"),
        (f"- observation: the last {HISTORY} frames, RGB {tuple(s['frame_shape'])}; action: mouse dx, dy "
        "(degrees a step, within +-30) and click (0/1)"), "",
        "## Summary", "", "```", summary_text(s), "```", ""]))
    return path


STORE = AimStore("aim", ARRAYS, per_step=("starts", "actions"), per_episode=("lengths", *ARRAYS[4:]),
                 make=lambda name, a, manifest: AimData(name, manifest, a["frames"], a["starts"],
                                                        a["actions"], a["lengths"],
                                                        {k: a[k] for k in ARRAYS[4:]}),
                 summary=summary, summary_text=summary_text, write_card=write_card, seeds="seeds",
                 fingerprinted=("frames", "starts", "actions"))  # the windows and actions a model trains on


@dataclass(frozen=True)
class AimDataOptions(StoreOptions):
    """Options of ``harness data aim`` (``import_`` keeps its place among the store's options)."""

    tuples: int = option(DEFAULT_TUPLES, "(observation, action) tuples to record (the paper: 45,000)")
    seed: int = option(DEFAULT_SEED, "generator seed of the episodes")
    width: int = option(96, "frame width in pixels (the paper: 280)")
    height: int = option(54, "frame height in pixels (the paper: 150)")
    import_: str = option("", "read demonstrations from this local path instead: a file `--export` "
                              "wrote, or the CSGO aim-train expert data of Pearce & Zhu (a directory of "
                              "hdf5_aim_july2021_expert_<n>.hdf5 files, or one)")

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.tuples < HISTORY:
            raise ValueError(f"--tuples must be at least {HISTORY}, not {self.tuples}")
        if self.width < 16 or self.height < 9:
            raise ValueError(f"--width/--height must be at least 16 x 9, not {self.width} x {self.height}")


class AimDataBuilder(StoreBuilder):
    """``harness data aim``: build (or verify) the scripted aim set, or import one, print its summary, write
    its card; ``--export FILE`` writes the set to one HDF5 file."""

    name = "aim"
    Config = AimDataOptions
    store = STORE

    def dataset(self, config: AimDataOptions, quiet: bool) -> tuple[AimData, bool]:
        if config.import_:
            return import_path(Path(config.import_), config.name), True
        return scripted(config.tuples, config.seed, config.width, config.height, config.rebuild, quiet)
