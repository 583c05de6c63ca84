"""The one store of demonstration datasets: how every env's sets lie on disk, are checked, and travel.

A dataset is a directory ``$HARNESS_DATA_DIR/<name>`` (default ``results/data``):

``demos.npz``
    the arrays, compressed NumPy; an env's :class:`Store` names them and says which have a row per step
    (``actions`` among them) and which a row per episode (``lengths`` first: the episodes follow each other)
``manifest.json``
    how the set was made (``generator`` version, seed and the builder's settings), and what the store adds:
    ``name``, ``store`` (this layout's version), ``episodes``, ``tuples``, ``sha256`` (of ``demos.npz``)
    and ``fingerprint``
``<name>_card.md``
    the dataset card the builder writes beside it (:func:`card_path`)

The directory is written under a temporary name beside it and renamed into place, so a killed build leaves
nothing half-written. A set is used only after ``demos.npz`` hashes to the manifest's ``sha256``: a truncated
or edited file is a :class:`DatasetError` that names it, never silently used.

The fingerprint (12 hex digits) is the sha256 of the generator version followed by the shape, dtype and bytes
of each array the store fingerprints (all, or those a model trains on), in its order
(``harness.api.fingerprint``): a function of the content and of how it was made, not of the npz container's
bytes, so a set exported and imported elsewhere keeps it.

A set travels as one HDF5 file (:meth:`Store.export`, ``harness data <env> --export FILE``) in Minari's
layout: groups ``episode_<k>`` with ``observations``, ``actions``, ``rewards`` (zeros: not recorded),
``terminations`` and ``truncations``; the arrays the harness needs besides, with a row per episode, under
``harness/`` (with ``minari_metadata``, the ``metadata.json`` Minari wants beside the file); the manifest,
generator, seed and fingerprint as root attributes. :meth:`Store.import_export` (``--import FILE``) rebuilds
the same arrays, checks they hash to the fingerprint the file claims and stores them under the exported name.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import os
import re
import shutil
import tempfile
from abc import abstractmethod
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, Generic, TypeVar

import numpy as np

from harness.api import DataBuilder, DataResult, file_sha256
from harness.api import fingerprint as content_fingerprint
from harness.config import option

NPZ, MANIFEST = "demos.npz", "manifest.json"
#: the version of this on-disk layout (a set written by another is built or imported again)
STORE_VERSION = 1
EXPORT_FORMAT, EXPORT_VERSION = "bc-harness-dataset", 1
EXPORT_SUFFIXES = (".hdf5", ".h5")
#: the Minari version whose dataset layout the export follows (its ``metadata.json`` names it)
MINARI_VERSION = "0.5.0"
NAME_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")

T = TypeVar("T")


class DatasetError(ValueError):
    """A dataset that is missing, damaged or in a layout we cannot read (the CLI prints it as one line)."""


def data_dir() -> Path:
    return Path(os.environ.get("HARNESS_DATA_DIR", "results/data"))


def check_name(name: str, flag: str = "--name") -> None:
    if not NAME_RE.fullmatch(name):
        raise ValueError(f"{flag} {name!r}: use letters, digits, '.', '_' and '-' (it names a directory)")


def card_path(out_dir: Path, name: str) -> Path:
    """Where a dataset's card goes: ``<name>_card.md`` (a figure beside it takes the same stem; names may hold
    dots, so suffixes are appended, never replaced)."""
    return out_dir / f"{name}_card.md"


def is_export(path: Path) -> bool:
    """Whether ``path`` is a file :meth:`Store.export` wrote."""
    import h5py

    path = Path(path)
    if not path.is_file() or not h5py.is_hdf5(path):
        return False
    with h5py.File(path, "r") as f:
        return f.attrs.get("format") == EXPORT_FORMAT


@contextmanager
def progress_bar(desc: str, unit: str, quiet: bool) -> Iterator[Callable[..., None]]:
    """``update(done, total, **postfix)`` for a builder's progress; the bar appears on the first update (a set
    found cached shows none)."""
    from tqdm import tqdm

    bar: Any = None

    def update(done: int, total: int, **postfix: Any) -> None:
        nonlocal bar
        if bar is None:
            bar = tqdm(total=total, desc=desc, unit=unit, disable=quiet, mininterval=1.0)
        bar.total = total
        if postfix:
            bar.set_postfix(refresh=False, **postfix)
        # drawn at most once a second (mininterval), even into a log file
        bar.update(min(done, total) - bar.n)

    try:
        yield update
    finally:
        if bar is not None:
            bar.close()


@dataclass(frozen=True)
class StoredSet:
    """What every loaded set has: its name (its directory's) and manifest, whose fingerprint is the set's."""

    name: str
    manifest: dict[str, Any]

    @property
    def fingerprint(self) -> str:
        return self.manifest["fingerprint"]


@dataclass(frozen=True)
class Store(Generic[T]):
    """One env's demonstration sets (the module docstring says how they lie on disk and travel).

    A subclass whose observations are not stored one row per step (pixel frames stored once with their
    windows' padding) overrides :meth:`observations` and :meth:`from_observations`; one whose episodes end by
    success overrides :meth:`terminated`.
    """

    #: the builder's name: `harness data <env>`
    env: str
    #: what ``demos.npz`` holds
    arrays: tuple[str, ...]
    #: arrays with a row per step (``actions`` among them); the first is exported as the observations
    per_step: tuple[str, ...]
    #: arrays with a row per episode, ``lengths`` (steps of each) first; exported under ``harness/``
    per_episode: tuple[str, ...]
    #: the loaded set from its directory's name, its arrays and its manifest
    make: Callable[[str, dict[str, np.ndarray], dict[str, Any]], T]
    #: a JSON-able summary of a loaded set (with its ``name`` and ``fingerprint``), and the same as lines
    summary: Callable[[T], dict[str, Any]]
    summary_text: Callable[[dict[str, Any]], str]
    #: writes a loaded set's card (:func:`card_path`) into a directory; its path
    write_card: Callable[[T, Path], Path]
    #: the per-episode array of reset seeds (an exported episode's ``seed``); "" for none
    seeds: str = ""
    #: the arrays the fingerprint covers, in its order (default: all); an export checks the others by their
    #: sha256
    fingerprinted: tuple[str, ...] = ()

    # --------------------------------------------------------------------- on disk

    def fingerprint(self, arrays: Mapping[str, np.ndarray], generator: str) -> str:
        return content_fingerprint(*(arrays[k] for k in self.fingerprinted or self.arrays), salt=generator)

    def _unfingerprinted(self) -> list[str]:
        return [k for k in self.arrays if k not in (self.fingerprinted or self.arrays)]

    def write(self, directory: Path, arrays: Mapping[str, np.ndarray], manifest: Mapping[str, Any]) -> T:
        """Write a set atomically (a temporary directory beside it, renamed into place) and load it back."""
        self._check(arrays, f"{directory}: the arrays")
        lengths = arrays["lengths"]
        manifest = {**manifest, "name": directory.name, "store": STORE_VERSION, "episodes": len(lengths),
                    "tuples": int(lengths.sum()),
                    "fingerprint": self.fingerprint(arrays, manifest.get("generator", ""))}
        directory.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{directory.name}.", dir=directory.parent))
        try:
            np.savez_compressed(tmp / NPZ, **{k: arrays[k] for k in self.arrays})
            manifest["sha256"] = file_sha256(tmp / NPZ)
            (tmp / MANIFEST).write_text(json.dumps(manifest, indent=1))
            tmp.chmod(0o755)
            if directory.exists():
                shutil.rmtree(directory)
            os.replace(tmp, directory)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        return self.load(directory)

    def read(self, directory: Path, again: str = "") -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """The verified arrays and manifest of a set; a DatasetError names the file that is wrong (``again``:
        how to make it again, as the message says it; default: ``harness data <env> --rebuild``)."""
        again = again or f"build it again with `harness data {self.env} --rebuild`"
        manifest_path, npz = directory / MANIFEST, directory / NPZ
        if not manifest_path.is_file():
            raise DatasetError(f"{manifest_path}: missing (no dataset here: `harness data {self.env}` "
                               "builds or imports one)")
        try:
            manifest = json.loads(manifest_path.read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise DatasetError(f"{manifest_path}: unreadable ({e})") from None
        if manifest.get("store") not in (None, STORE_VERSION):
            raise DatasetError(f"{manifest_path}: dataset store {manifest['store']}, this harness reads "
                               f"{STORE_VERSION}; {again}")
        if not npz.is_file():
            raise DatasetError(f"{npz}: missing; {again}")
        digest = file_sha256(npz)
        if digest != manifest.get("sha256"):
            raise DatasetError(f"{npz}: its sha256 differs from {manifest_path}'s ({digest[:12]}, expected "
                               f"{str(manifest.get('sha256'))[:12]}): the file is truncated or "
                               f"edited; {again}")
        try:
            with np.load(npz) as z:
                missing = [k for k in self.arrays if k not in z.files]
                if missing:
                    raise DatasetError(f"{npz}: missing arrays {', '.join(missing)}")
                arrays = {k: z[k] for k in self.arrays}
        except (OSError, ValueError, KeyError) as e:
            if isinstance(e, DatasetError):
                raise
            raise DatasetError(f"{npz}: unreadable ({e})") from None
        self._check(arrays, str(npz))
        # written before this store: used where its fingerprint is ours
        if manifest.get("store") is None and self.fingerprint(arrays, manifest.get("generator", "")) \
                != manifest.get("fingerprint"):
            raise DatasetError(f"{manifest_path}: written by an older harness, whose fingerprint "
                               f"{manifest.get('fingerprint')} is of another scheme; {again}, or import "
                               "it again")
        return arrays, manifest

    def load(self, directory: Path, again: str = "") -> T:
        """Load and verify a set directory (see :meth:`read`)."""
        arrays, manifest = self.read(directory, again)
        return self.make(directory.name, arrays, manifest)

    def cached(self, directory: Path, want: Mapping[str, Any], again: str) -> T | None:
        """The set at ``directory`` when it is there (None when not); one whose manifest differs from ``want``
        is an error, never silently replaced or used (``again``: how to build it again, for the message)."""
        if not directory.exists():
            return None
        arrays, manifest = self.read(directory, again)
        have = {k: manifest.get(k) for k in want}
        if have != dict(want):
            raise DatasetError(f"{directory / MANIFEST}: built with {have}, this harness makes "
                               f"{dict(want)}; {again}")
        return self.make(directory.name, arrays, manifest)

    def build(self, directory: Path, want: Mapping[str, Any], again: str,
              generate: Callable[[], tuple[dict[str, np.ndarray], dict[str, Any]]], rebuild: bool = False
              ) -> tuple[T, bool]:
        """The set at ``directory``: the cached one (checked against ``want``), else ``generate()``'s arrays
        and manifest written there; also whether it was built now."""
        if not rebuild and (data := self.cached(directory, want, again)) is not None:
            return data, False
        arrays, manifest = generate()
        return self.write(directory, arrays, manifest), True

    def _check(self, arrays: Mapping[str, np.ndarray], where: str) -> None:
        missing = [k for k in self.arrays if k not in arrays]
        if missing:
            raise DatasetError(f"{where}: missing arrays {', '.join(missing)}")
        lengths = arrays["lengths"]
        for k in self.per_step:
            if len(arrays[k]) != lengths.sum():
                raise DatasetError(f"{where}: lengths add up to {lengths.sum()} steps, but {k!r} has "
                                   f"{len(arrays[k])} rows")
        for k in self.per_episode:
            if len(arrays[k]) != len(lengths):
                raise DatasetError(f"{where}: {len(lengths)} episodes, but {k!r} has {len(arrays[k])} rows")

    # --------------------------------------------------------------------- what the export calls observations

    def observations(self, arrays: Mapping[str, np.ndarray]) -> np.ndarray:
        """A row per step: what was observed at it (default: the first per-step array)."""
        return arrays[self.per_step[0]]

    def from_observations(self, observations: np.ndarray,
                          arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Every stored array from :meth:`observations` and the others an export carries."""
        return {self.per_step[0]: observations, **arrays}

    def terminated(self, arrays: Mapping[str, np.ndarray]) -> np.ndarray:
        """Per episode: whether it ended by reaching its goal (Minari's termination) rather than by a time
        limit or the set's cut (truncation). Default: none did."""
        return np.zeros(len(arrays["lengths"]), dtype=bool)

    # --------------------------------------------------------------------- travel

    def export(self, directory: Path, path: Path) -> Path:
        """Write the set at ``directory`` to the HDF5 file ``path`` (a temporary file beside it, read back and
        checked, then renamed into place)."""
        path = Path(path)
        if path.suffix.lower() not in EXPORT_SUFFIXES:
            raise DatasetError(f"--export {path}: name an {' or '.join(EXPORT_SUFFIXES)} file")
        arrays, manifest = self.read(directory)
        manifest = {**manifest, "name": directory.name}  # (a set from before the store may not name itself)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".partial", dir=path.parent)
        except OSError as e:
            raise DatasetError(f"{path}: cannot write there ({e.strerror or e})") from None
        os.close(fd)
        tmp = Path(name)
        try:
            self._write_hdf5(tmp, arrays, manifest)
            del arrays  # the read-back below holds its own copy
            try:
                self.read_export(tmp)  # what an import will see: the same arrays, the same fingerprint
            except DatasetError as e:
                raise DatasetError(f"{path}: the file written does not read back ({e})") from None
            tmp.chmod(0o644)
            os.replace(tmp, path)
        except OSError as e:
            raise DatasetError(f"{path}: cannot write it ({e.strerror or e})") from None
        finally:
            tmp.unlink(missing_ok=True)
        return path

    def _write_hdf5(self, path: Path, arrays: Mapping[str, np.ndarray], manifest: Mapping[str, Any]) -> None:
        import h5py

        obs, actions, lengths = self.observations(arrays), arrays["actions"], arrays["lengths"]
        ends = self.terminated(arrays)
        seeds = arrays[self.seeds] if self.seeds else np.full(len(lengths), -1)
        bounds = np.concatenate([[0], np.cumsum(lengths)])
        seed = manifest.get("seed")
        minari = {"dataset_id": f"bc-harness/{re.sub(r'[^-_A-Za-z0-9]', '_', manifest['name'])}-v0",
                  "data_format": "hdf5", "jpeg_encoding": False, "minari_version": MINARI_VERSION,
                  "total_episodes": len(lengths), "total_steps": int(lengths.sum()),
                  "observation_space": json.dumps(_box(obs)), "action_space": json.dumps(_box(actions)),
                  "algorithm_name": str(manifest.get("generator", ""))}
        with h5py.File(path, "w") as f:
            f.attrs.update({
                "format": EXPORT_FORMAT, "format_version": EXPORT_VERSION, "env": self.env,
                "name": manifest["name"], "generator": str(manifest.get("generator", "")),
                "seed": seed if isinstance(seed, int) else -1, "fingerprint": manifest["fingerprint"],
                "manifest": json.dumps(dict(manifest)), "total_episodes": len(lengths),
                "total_steps": int(lengths.sum()),
                "observations": f"{self.per_step[0]}: one row per action (no final observation)",
                "rewards": "not recorded (zeros; Minari's layout has the field)",
                "checksums": json.dumps({k: _sha256(arrays[k]) for k in self._unfingerprinted()})})
            for k, (a, b) in enumerate(itertools.pairwise(bounds)):
                g = f.create_group(f"episode_{k}")
                g.attrs.update({"id": k, "total_steps": int(b - a)})
                if seeds[k] >= 0:
                    g.attrs["seed"] = int(seeds[k])
                g.create_dataset("observations", data=obs[a:b], **_packed(obs[a:b]))
                g.create_dataset("actions", data=actions[a:b], **_packed(actions[a:b]))
                g.create_dataset("rewards", data=np.zeros(b - a))
                last = np.arange(b - a) == b - a - 1
                g.create_dataset("terminations", data=last & ends[k])
                g.create_dataset("truncations", data=last & ~ends[k])
            h = f.create_group("harness")
            h.attrs["note"] = ("the arrays with a row per episode that the harness rebuilds its "
                               "dataset from; minari_metadata: the metadata.json Minari reads beside "
                               "this file")
            for k in self.per_episode:
                h.create_dataset(k, data=arrays[k])
            h.create_dataset("minari_metadata", data=json.dumps(minari))

    def read_export(self, path: Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """The arrays and manifest an export holds, checked against the fingerprint it claims; a DatasetError
        names the file and the field that is wrong."""
        import h5py

        path = Path(path)
        if not path.is_file():
            raise DatasetError(f"{path}: no such file")
        if not h5py.is_hdf5(path):
            raise DatasetError(f"{path}: not an HDF5 file")
        with h5py.File(path, "r") as f:
            attrs = dict(f.attrs)
            if attrs.get("format") != EXPORT_FORMAT:
                raise DatasetError(f"{path}: format: not a dataset export of this harness (no attribute "
                                   f"format={EXPORT_FORMAT!r})")
            if attrs.get("format_version") != EXPORT_VERSION:
                raise DatasetError(f"{path}: format_version: {attrs.get('format_version')}, this "
                                   f"harness reads {EXPORT_VERSION}")
            if attrs.get("env") != self.env:
                raise DatasetError(f"{path}: env: a dataset of {attrs.get('env')!r}, not {self.env!r}; "
                                   f"import it with `harness data {attrs.get('env')} --import {path}`")
            for key in ("manifest", "fingerprint"):
                if key not in attrs:
                    raise DatasetError(f"{path}: {key}: missing (a root attribute)")
            try:
                manifest = json.loads(attrs["manifest"])
            except (TypeError, json.JSONDecodeError) as e:
                raise DatasetError(f"{path}: manifest: not JSON ({e})") from None
            arrays = {k: _field(f, path, f"harness/{k}") for k in self.per_episode}
            if not len(arrays["lengths"]):
                raise DatasetError(f"{path}: harness/lengths: no episodes")
            arrays["actions"] = _steps(f, path, "actions", arrays["lengths"])
            observations = _steps(f, path, "observations", arrays["lengths"])
        arrays = self.from_observations(observations, arrays)
        del observations
        self._check(arrays, str(path))
        checksums = json.loads(attrs.get("checksums", "{}"))
        for k in self._unfingerprinted():
            if checksums.get(k) != _sha256(arrays[k]):
                raise DatasetError(f"{path}: harness/{k}: its sha256 is not the one the attribute "
                                   "checksums gives: it was changed after its export")
        generator = manifest.get("generator", "")
        claimed, found = str(attrs["fingerprint"]), self.fingerprint(arrays, generator)
        if found != claimed:
            raise DatasetError(f"{path}: fingerprint: the file claims {claimed}, but its arrays (generator "
                               f"{generator!r}) hash to {found}: it was changed after its export")
        return arrays, {k: v for k, v in manifest.items() if k != "sha256"}

    def import_export(self, path: Path, root: Path | None = None, name: str = "") -> T:
        """Store the set an export holds under its own name (or ``name``) in ``root`` (default: the data
        dir)."""
        arrays, manifest = self.read_export(path)
        name = name or manifest["name"]
        check_name(name)
        return self.write((root or data_dir()) / name, arrays,
                          {**manifest, "imported_from": str(Path(path).resolve())})


def _node(f: Any, path: Path, key: str) -> Any:
    if key not in f:
        raise DatasetError(f"{path}: {key}: missing")
    return f[key]


def _field(f: Any, path: Path, key: str) -> np.ndarray:
    try:
        return np.asarray(_node(f, path, key))
    except (OSError, TypeError, ValueError) as e:
        raise DatasetError(f"{path}: {key}: unreadable ({e})") from None


def _steps(f: Any, path: Path, key: str, lengths: np.ndarray) -> np.ndarray:
    """Every episode's ``key`` one after the other, read into one array (no list of copies: 0.7 GB of aim
    frames are read once)."""
    first = _node(f, path, f"episode_0/{key}")
    out = np.empty((int(lengths.sum()), *first.shape[1:]), first.dtype)
    for k, (a, b) in enumerate(itertools.pairwise(np.concatenate([[0], np.cumsum(lengths)]))):
        name = f"episode_{k}/{key}"
        d = _node(f, path, name)
        if d.shape != (b - a, *out.shape[1:]) or d.dtype != out.dtype:
            raise DatasetError(f"{path}: {name}: {d.dtype} {d.shape}, but harness/lengths and episode_0 "
                               f"make it {out.dtype} {(int(b - a), *out.shape[1:])}")
        try:
            if b > a:
                d.read_direct(out, dest_sel=np.s_[a:b])
        except (OSError, TypeError, ValueError) as e:
            raise DatasetError(f"{path}: {name}: unreadable ({e})") from None
    return out


def _sha256(a: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()


def _packed(a: np.ndarray) -> dict[str, Any]:
    """Compression of a per-step dataset: gzip in chunks of whole rows, about a MiB each (h5py's own chunks
    split a frame, which compresses pixels four times worse)."""
    if not len(a):
        return {}
    rows = max(1, min(len(a), (1 << 20) // max(1, a[0].nbytes)))
    return {"compression": "gzip", "compression_opts": 6, "shuffle": True, "chunks": (rows, *a.shape[1:])}


def _box(a: np.ndarray) -> dict[str, Any]:
    """A Gymnasium Box space of one row of ``a``, as Minari serialises it (the bounds of its dtype)."""
    info = np.iinfo(a.dtype) if np.issubdtype(a.dtype, np.integer) else None
    low, high = (int(info.min), int(info.max)) if info else (-np.inf, np.inf)
    return {"type": "Box", "dtype": str(a.dtype), "shape": list(a.shape[1:]),
            "low": np.full(a.shape[1:], low).tolist(), "high": np.full(a.shape[1:], high).tolist()}


@dataclass(frozen=True)
class StoreOptions:
    """The options every dataset builder has; an env's own options follow them."""

    rebuild: bool = option(False, "build again even when a matching set is cached")
    import_: str = option("", "read demonstrations from this local path instead (a file `--export` "
                              "wrote, or the env's own layouts)")
    name: str = option("", "dataset name for --import (default: the name an export carries, else "
                           "<env>-imported; kitchen-real-v0 trains on kitchen-imported)")
    export: str = option("", "then write the dataset to this .hdf5 file (Minari's layout, one file; "
                             "`harness data <env> --import FILE` stores it elsewhere with the same "
                             "fingerprint)")

    def __post_init__(self) -> None:
        if self.name:
            check_name(self.name)
        if self.export and Path(self.export).suffix.lower() not in EXPORT_SUFFIXES:
            raise ValueError(f"--export {self.export}: name an {' or '.join(EXPORT_SUFFIXES)} file")


class StoreBuilder(DataBuilder):
    """``harness data <env>`` for an env whose sets live in a :class:`Store`: import, verify or build the set
    its options name, write its card beside it, export it when asked, and print its summary."""

    store: ClassVar[Store[Any]]

    @abstractmethod
    def dataset(self, config: Any, quiet: bool) -> tuple[Any, bool]:
        """The set ``config`` names (imported, found cached or built now) and whether it was made now."""

    def build(self, config: Any, quiet: bool = False) -> DataResult:
        data, made = self.dataset(config, quiet)
        directory = data_dir() / data.name
        card = self.store.write_card(data, directory)
        s = self.store.summary(data) | {"built_now": made, "path": str(directory), "card": str(card)}
        del data  # an export reads the set again, checked (aim: 0.7 GB of frames)
        verb = "imported" if config.import_ else "built" if made else "verified cached"
        text = f"{verb} {self.store.summary_text(s)}\n  stored in {directory}; card {card}"
        if config.export:
            s["export"] = str(self.store.export(directory, Path(config.export)))
            text += f"\n  exported to {s['export']} (fingerprint {s['fingerprint']})"
        return DataResult(s, text)
