"""Kitchen demonstration sets: the scripted default, imported real data, their summaries and cards.

The sets live in the harness's one dataset store (``harness.datastore``: a directory per set under
``$HARNESS_DATA_DIR``, default ``results/data``, checked on load, exported and imported as one HDF5 file).
The kitchen's arrays (``T`` = total steps over all demonstrations, ``D`` = demos):

    ``states``      (T, 30) float64  the paper's state before each step: robot qpos (9) + object qpos (21)
    ``actions``     (T, 9)  float64  the action sent at that step (joint velocities in [-1, 1])
    ``lengths``     (D,)    int64    steps of each demonstration (they follow each other in ``states``)
    ``sequences``   (D, 4)  int8     completed tasks in order, as indices into ``TASKS`` (-1: none)
    ``steps``       (D, 4)  int32    the step at which each of those tasks completed (-1: none)
    ``reset_seeds`` (D,)    int64    the env reset seed of each demonstration (-1 for imported data)

The manifest holds, besides what the store adds, the source (``scripted`` or the imported path and layout),
the generator version, seed, count and attempts.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from envs.kitchen import importers
from envs.kitchen.tasks import EPISODE_STEPS, N_SEQ, TASKS
from harness.config import option
from harness.datastore import (
    DatasetError,  # noqa: F401  (the store's: callers name it kd.DatasetError)
    Store,
    StoreBuilder,
    StoredSet,
    StoreOptions,
    card_path,
    data_dir,
    progress_bar,
)

DEFAULT_DEMOS = 566  # the paper's human demonstration count
DEFAULT_SEED = 0
ARRAYS = ("states", "actions", "lengths", "sequences", "steps", "reset_seeds")


@dataclass(frozen=True)
class KitchenData(StoredSet):
    """A loaded kitchen dataset (see the module docstring for the arrays)."""

    states: np.ndarray
    actions: np.ndarray
    lengths: np.ndarray
    sequences: np.ndarray
    steps: np.ndarray
    reset_seeds: np.ndarray

    @property
    def starts(self) -> np.ndarray:
        return np.concatenate([[0], np.cumsum(self.lengths)[:-1]]).astype(np.int64)

    def episode(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        s = int(self.starts[i])
        return self.states[s:s + self.lengths[i]], self.actions[s:s + self.lengths[i]]

    def task_sequences(self) -> list[tuple[str, ...]]:
        return [tuple(TASKS[j] for j in row if j >= 0) for row in self.sequences]


class KitchenStore(Store[KitchenData]):
    def terminated(self, arrays: dict[str, np.ndarray]) -> np.ndarray:
        """A demonstration that completed its whole task sequence ended there; any other ran out of time."""
        return (arrays["sequences"] >= 0).all(axis=1)


def write(directory: Path, arrays: dict[str, np.ndarray], manifest: dict[str, Any]) -> KitchenData:
    """Write a dataset atomically (``harness.datastore.Store.write``) and load it back."""
    return STORE.write(directory, arrays, manifest)


def load(directory: Path) -> KitchenData:
    """Load and verify a dataset directory; DatasetError names the file that is wrong."""
    return STORE.load(directory)


#: ``--import``'s dataset name for real data (kitchen-real-v0 reads it)
IMPORTED = "kitchen-imported"


def import_dataset(path: Path, name: str = "", layout: str = "", root: Path | None = None) -> KitchenData:
    """Read ``path`` (layout detected unless given: a harness export, D4RL, Minari or the relay release) into
    ``<data dir>/<name>`` (default: an export's own name, else ``kitchen-imported``)."""
    path = Path(path)
    layout = importers.layout_of(path, layout)
    if layout == "harness":
        return STORE.import_export(path, root, name)
    arrays, manifest = importers.read(path, layout)
    return write((root or data_dir()) / (name or IMPORTED), arrays, manifest)


# ---------------------------------------------------------------------------- scripted generation

_WORKER: dict[str, Any] = {}


def _init_worker() -> None:
    from envs.kitchen.demonstrator import Demonstrator
    from envs.kitchen.sim import KitchenSim

    sim = KitchenSim()
    _WORKER["demo"] = Demonstrator(sim, np.random.default_rng(0))


def attempt(seed: int, index: int, dart: float = 0.0) -> dict[str, Any]:
    """Demonstration attempt ``index`` of dataset seed ``seed`` (deterministic; run in a worker);
    ``dart``: the deviation of the noise on executed actions (DART; 0: none)."""
    from envs.kitchen.demonstrator import sample_sequence

    if "demo" not in _WORKER:
        _init_worker()
    demo = _WORKER["demo"]
    rng = np.random.default_rng([seed, index])
    sequence = sample_sequence(rng)
    demo.rng = rng
    demo.dart = dart
    reset_seed = int(np.random.default_rng([seed, index, 1]).integers(2**31))
    ok = demo.run(sequence, seed=reset_seed)
    out: dict[str, Any] = {"index": index, "ok": ok, "sequence": sequence, "reset_seed": reset_seed,
                           "completions": list(demo.sim.completions)}
    if ok:
        out["states"] = np.asarray(demo.rec.states, dtype=np.float64)
        out["actions"] = np.asarray(demo.rec.actions, dtype=np.float64)
    return out


def _attempt_star(args: tuple[int, int, float]) -> dict[str, Any]:
    return attempt(*args)


def generate(n_demos: int = DEFAULT_DEMOS, seed: int = DEFAULT_SEED, workers: int | None = None,
             progress: Callable[[int, int], None] | None = None,
             dart: float = 0.0) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Scripted demonstrations: attempts in index order until ``n_demos`` succeed.

    The result depends only on (n_demos, seed, dart): the first ``n_demos`` successful attempt indices
    are kept, whatever the number of workers.
    """
    from envs.kitchen.demonstrator import GENERATOR_VERSION

    workers = workers or os.cpu_count() or 1
    t0 = time.perf_counter()
    results = _attempts(n_demos, seed, workers, progress, dart)
    demos = _kept(results, n_demos)
    attempts = max(d["index"] for d in demos) + 1
    failed = [results[i] for i in range(attempts) if not results[i]["ok"]]
    arrays = {
        "states": np.concatenate([d["states"] for d in demos]),
        "actions": np.concatenate([d["actions"] for d in demos]),
        "lengths": np.array([len(d["actions"]) for d in demos], dtype=np.int64),
        "sequences": np.array([[TASKS.index(t) for t, _ in d["completions"][:N_SEQ]] for d in demos],
                              dtype=np.int8),
        "steps": np.array([[s for _, s in d["completions"][:N_SEQ]] for d in demos], dtype=np.int32),
        "reset_seeds": np.array([d["reset_seed"] for d in demos], dtype=np.int64),
    }
    manifest = {"source": "scripted", "generator": GENERATOR_VERSION, "seed": seed, "count": n_demos,
                "dart": dart, "attempts": attempts, "failed_attempts": len(failed),
                "failed_at": dict(Counter(_failure_point(f) for f in failed)),
                "seconds": round(time.perf_counter() - t0, 1), "workers": workers}
    return arrays, manifest


def _kept(results: dict[int, dict[str, Any]], n_demos: int) -> list[dict[str, Any]]:
    """The first ``n_demos`` successful attempts in index order (``results`` holds indices 0..n-1)."""
    out = []
    for i in range(len(results)):
        if results[i]["ok"]:
            out.append(results[i])
            if len(out) == n_demos:
                break
    return out


def _attempts(n_demos: int, seed: int, workers: int, progress: Callable[[int, int], None] | None,
              dart: float = 0.0) -> dict[int, dict[str, Any]]:
    """Run attempts in batches (a spawn pool when ``workers`` > 1) until ``n_demos`` have succeeded."""
    results: dict[int, dict[str, Any]] = {}
    ctx = mp.get_context("spawn")
    pool = ctx.Pool(workers, initializer=_init_worker) if workers > 1 else None
    try:
        while len(kept := _kept(results, n_demos)) < n_demos:
            batch = max(workers, int((n_demos - len(kept)) * 1.1) + workers)
            indices = range(len(results), len(results) + batch)
            it = pool.imap(_attempt_star, [(seed, i, dart) for i in indices], chunksize=1) if pool else (
                attempt(seed, i, dart) for i in indices)
            for r in it:
                results[r["index"]] = r
                if progress:
                    progress(sum(x["ok"] for x in results.values()), len(results))
    finally:
        if pool:
            pool.terminate()
    return results


def _failure_point(r: dict[str, Any]) -> str:
    done = [t for t, _ in r["completions"]]
    seq = list(r["sequence"])
    if done != seq[:len(done)]:
        return "wrong task completed"
    return f"task {len(done) + 1} ({seq[len(done)]})" if len(done) < len(seq) else "time"


def scripted_name(n_demos: int = DEFAULT_DEMOS, seed: int = DEFAULT_SEED, dart: float = 0.0) -> str:
    name = "kitchen-scripted" if (n_demos, seed) == (DEFAULT_DEMOS, DEFAULT_SEED) else \
        f"kitchen-scripted-n{n_demos}-s{seed}"
    return f"{name}-dart{dart:g}" if dart else name


def scripted(n_demos: int = DEFAULT_DEMOS, seed: int = DEFAULT_SEED, rebuild: bool = False,
             workers: int | None = None, progress: Callable[[int, int], None] | None = None,
             root: Path | None = None, dart: float = 0.0) -> tuple[KitchenData, bool]:
    """The cached scripted dataset (built when missing or on ``rebuild``); also whether it was built now.

    A cached set whose manifest does not match (n_demos, seed, dart, generator version) is an error:
    it is never silently replaced or used.
    """
    from envs.kitchen.demonstrator import GENERATOR_VERSION

    def build() -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        return generate(n_demos, seed, workers=workers, progress=progress, dart=dart)

    want = {"generator": GENERATOR_VERSION, "seed": seed, "count": n_demos, "dart": dart}
    command = f"harness data kitchen --demos {n_demos} --seed {seed}" + (f" --dart {dart:g}" if dart else "")
    return STORE.build((root or data_dir()) / scripted_name(n_demos, seed, dart), want,
                       f"build it again with `{command} --rebuild`", build, rebuild)


def scripted_with_bar(n_demos: int = DEFAULT_DEMOS, seed: int = DEFAULT_SEED, rebuild: bool = False,
                      workers: int | None = None, quiet: bool = False, dart: float = 0.0,
                      desc: str = "kitchen demonstrations") -> tuple[KitchenData, bool]:
    """:func:`scripted` with a progress bar (successful demonstrations; attempts beside it) while it
    builds."""
    with progress_bar(desc, "demo", quiet) as update:
        return scripted(n_demos, seed, rebuild=rebuild, workers=workers, dart=dart,
                        progress=lambda done, attempts: update(done, n_demos, attempts=attempts))


# ---------------------------------------------------------------------------- summaries


def summary(data: KitchenData) -> dict[str, Any]:
    """What a dataset holds: counts, sequences, first-task shares, steps per task, episode lengths."""
    seqs = data.task_sequences()
    counts = Counter(seqs)
    first = Counter(s[0] if s else "none" for s in seqs)
    per_task: dict[str, list[int]] = {t: [] for t in TASKS}
    nth: list[list[int]] = [[] for _ in range(N_SEQ)]
    for row_t, row_s in zip(data.sequences, data.steps, strict=True):
        prev = 0
        for k, (t, s) in enumerate(zip(row_t, row_s, strict=True)):
            if t < 0:
                break
            per_task[TASKS[t]].append(int(s) - prev)
            nth[k].append(int(s))
            prev = int(s)
    m = data.manifest
    lengths = data.lengths
    return {
        "name": data.name, "fingerprint": data.fingerprint, "source": m.get("source"),
        "demos": len(lengths), "attempts": m.get("attempts"), "failed_attempts": m.get("failed_attempts"),
        "attempt_success": round(len(lengths) / m["attempts"], 4) if m.get("attempts") else None,
        "distinct_sequences": len(counts),
        "top_sequences": [{"sequence": list(s), "demos": c} for s, c in counts.most_common(10)],
        "first_task_shares": {t: round(c / len(seqs), 4) for t, c in first.most_common()},
        "steps_per_task": {t: {"mean": round(float(np.mean(v)), 1), "sd": round(float(np.std(v)), 1),
                               "n": len(v)}
                           for t, v in per_task.items() if v},
        "steps_to_complete": {f"{k + 1} tasks": round(float(np.mean(v)), 1) for k, v in enumerate(nth) if v},
        "episode_length": {"mean": round(float(lengths.mean()), 1), "min": int(lengths.min()),
                           "max": int(lengths.max()), "limit": EPISODE_STEPS},
        "steps_total": int(lengths.sum()), "generation_seconds": m.get("seconds"),
    }


def summary_text(s: dict[str, Any]) -> str:
    lines = [f"dataset {s['name']} (fingerprint {s['fingerprint']}, {s['source']})",
             f"  demonstrations: {s['demos']}" + (f" from {s['attempts']} attempts ({s['failed_attempts']} "
                                                  f"failed, {100 * s['attempt_success']:.1f}% succeeded)"
                                                  if s.get("attempts") else ""),
             f"  distinct task sequences: {s['distinct_sequences']}",
             "  first task: " + ", ".join(f"{t} {100 * v:.1f}%" for t, v in s["first_task_shares"].items()),
             "  steps per task (mean +- sd): " + ", ".join(f"{t} {v['mean']:.0f}+-{v['sd']:.0f}"
                                                           for t, v in s["steps_per_task"].items()),
             "  steps to complete: " + ", ".join(f"{k} {v:.0f}" for k, v in s["steps_to_complete"].items()),
             (f"  episode length: mean {s['episode_length']['mean']:.0f}, min {s['episode_length']['min']}, "
              f"max {s['episode_length']['max']} (limit {s['episode_length']['limit']})")]
    return "\n".join(lines)


def write_card(data: KitchenData, out_dir: Path) -> Path:
    """A dataset card (Markdown + PNG/PDF figure: sequences, first-task shares, time to complete)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from harness.report.figures import savefig

    out_dir.mkdir(parents=True, exist_ok=True)
    s = summary(data)
    seqs = Counter(data.task_sequences()).most_common()
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    ax = axes[0]
    ax.bar(range(len(seqs)), [c for _, c in seqs], color="#4c72b0")
    ax.set(title=f"{len(seqs)} distinct task sequences", xlabel="sequence (by frequency)",
           ylabel="demonstrations")
    ax = axes[1]
    names = list(s["first_task_shares"])
    ax.bar(names, [s["first_task_shares"][n] for n in names], color="#55a868")
    ax.set(title="first task", ylabel="share of demonstrations")
    ax.tick_params(axis="x", rotation=20)
    ax = axes[2]
    for k in range(N_SEQ):
        v = data.steps[:, k][data.steps[:, k] >= 0]
        if len(v):
            ax.hist(v, bins=30, range=(0, EPISODE_STEPS), alpha=0.55, label=f"{k + 1} task{'s' if k else ''}")
    ax.set(title="steps to complete n tasks", xlabel="step", ylabel="demonstrations")
    ax.legend()
    fig.suptitle(f"{data.name} ({data.fingerprint})")
    fig.tight_layout()
    path = card_path(out_dir, data.name)
    stem = path.name.removesuffix(".md")
    savefig(fig, out_dir / f"{stem}.png", dpi=110)  # no date, no version: the same card gives the same bytes
    savefig(fig, out_dir / f"{stem}.pdf")
    plt.close(fig)
    rows = "\n".join(f"| {' > '.join(q)} | {c} |" for q, c in seqs[:20])
    md = (f"# Dataset card: {data.name}\n\n```\n{summary_text(s)}\n```\n\n![card]({stem}.png)\n\n"
          f"| sequence (top 20) | demonstrations |\n|---|---|\n{rows}\n\n"
          f"Manifest: `{json.dumps({k: v for k, v in data.manifest.items() if k != 'failed_at'})}`\n")
    path.write_text(md)
    return path


STORE = KitchenStore("kitchen", ARRAYS, per_step=("states", "actions"),
                     per_episode=("lengths", "sequences", "steps", "reset_seeds"),
                     make=lambda name, arrays, manifest: KitchenData(name=name, manifest=manifest, **arrays),
                     summary=summary, summary_text=summary_text, write_card=write_card, seeds="reset_seeds")


# ---------------------------------------------------------------------------- harness data kitchen


@dataclass(frozen=True)
class KitchenDataOptions(StoreOptions):
    """Options of ``harness data kitchen``."""

    import_: str = option("", "read demonstrations from this local path instead: a file `--export` wrote, a "
                              "D4RL/Minari .hdf5, or a directory with observations_seq.npy, actions_seq.npy, "
                              "existence_mask.npy")
    demos: int = option(DEFAULT_DEMOS, "number of scripted demonstrations (the paper's count)")
    seed: int = option(DEFAULT_SEED, "generator seed")
    layout: str = option("", f"layout of --import: {', '.join(importers.LAYOUTS)} (default: detected)")
    workers: int = option(0, "worker processes for generation (default: the number of CPU cores)")
    dart: float = option(0.0, "DART: execute the expert's action plus Gaussian noise of this "
                              "deviation, record the clean action (0: off; kitchen-dart-v0 uses DART_NOISE)")

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.dart < 0:
            raise ValueError(f"--dart must be 0 or more, not {self.dart}")
        if self.demos <= 0:
            raise ValueError(f"--demos must be positive, not {self.demos}")
        if self.workers < 0:
            raise ValueError(f"--workers must be positive, not {self.workers}")


class KitchenDataBuilder(StoreBuilder):
    """Build or verify the scripted kitchen demonstrations, or import real ones (D4RL, Minari, the
    566-trajectory release) or a harness export, and print the dataset's summary; a dataset card is written
    beside it, and ``--export FILE`` writes the set to one HDF5 file."""

    name = "kitchen"
    Config = KitchenDataOptions
    store = STORE

    def dataset(self, config: KitchenDataOptions, quiet: bool) -> tuple[KitchenData, bool]:
        if config.import_:
            return import_dataset(Path(config.import_), name=config.name, layout=config.layout), True
        return scripted_with_bar(config.demos, config.seed, rebuild=config.rebuild,
                                 workers=config.workers or None, quiet=quiet, dart=config.dart)
