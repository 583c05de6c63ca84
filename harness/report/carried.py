"""What a report's tables need from the demonstrations, carried in a run export, so that a report built from
the export alone (``harness report --from``) needs no demonstrations on its machine.

Some tables read the dataset the runs trained on, not only the runs: the kitchen's reference rows and dataset
card, the aim table's human row. Each reads it as :class:`Facts`: JSON values that one function of its report
module computes from the local dataset, declared on the report with :func:`carries`. ``harness export`` asks
those functions for the facts of the exported runs' datasets that are on its machine with the runs'
fingerprint, and writes them to ``datasets/<name>-<fingerprint>/facts.json`` in the export, with the files
they name beside it (the kitchen card's figure); the export's ``manifest.json`` lists them and where they came
from. A report reads a dataset's facts from the local dataset where it is there with the runs' fingerprint,
else from the export the runs come from; as a table is drawn from the facts only, both give the same table.

Facts may also say that a dataset's bytes depend on the CPU that generated it (``cpu_dependent``, and where it
was built, ``built_on``): runs trained on such data are labelled (:func:`labels`) under their tables, on the
index page and in the export's manifest, until they are trained again on data every machine rebuilds.
"""

from __future__ import annotations

import json
import shutil
from collections import defaultdict
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

from harness.tracking import RunRecord

DIR = "datasets"
FILE = "facts.json"
#: the source of facts a report's own function computed from the dataset
COMPUTED = "computed at export from the dataset on the exporting machine (the runs' fingerprint)"

R = TypeVar("R")


@dataclass
class Facts:
    """What the tables need from one dataset (``name`` with ``fingerprint``)."""

    name: str
    fingerprint: str
    values: dict[str, Any]
    #: how the values were obtained: :data:`COMPUTED`, or the account of a migration
    source: str = COMPUTED
    #: the files the values name (the kitchen card's figure): file name -> where it lies now
    files: dict[str, Path] = field(default_factory=dict)

    @property
    def key(self) -> str:
        return f"{self.name}-{self.fingerprint}"

    def merge(self, other: Facts) -> None:
        """Take in ``other``'s values (of the same dataset; nested dicts joined key by key) and files."""
        _merge(self.values, other.values)
        self.files.update(other.files)


def _merge(into: dict[str, Any], new: Mapping[str, Any]) -> None:
    for k, v in new.items():
        if isinstance(v, Mapping) and isinstance(into.get(k), dict):
            _merge(into[k], v)
        else:
            into[k] = v


def key_of(run: RunRecord) -> str:
    """The facts key of the dataset a run trained on (a run on a fixed-seed subset records
    ``<fingerprint>:<size>``: its set's fingerprint is the part before the colon)."""
    return f"{run.tags.get('dataset', '')}-{run.tags.get('dataset_fingerprint', '').split(':')[0]}"


#: computes the facts of the datasets of ``runs`` (one suite, one budget) that are on this machine; files go
#: under ``scratch``
FactsFn = Callable[[Sequence[RunRecord], Path], list[Facts]]


def carries(facts: FactsFn) -> Callable[[R], R]:
    """Decorator of a report (under ``@REPORTS.register``): ``facts(runs, scratch)`` computes what it reads
    from the runs' datasets, for ``harness export`` to carry."""
    def deco(report: R) -> R:
        report.dataset_facts = facts  # type: ignore[attr-defined]
        return report
    return deco


def collect(runs: Sequence[RunRecord], scratch: Path) -> list[Facts]:
    """The facts the reports of ``runs`` read, for the datasets on this machine: each suite's reports asked
    once per suite and budget, with the runs a report would show (``harness.report.build``)."""
    from harness.registry import REPORTS, SUITES, RegistryError
    from harness.rescore import one_protocol, rescorable_of

    out: dict[str, Facts] = {}
    for (suite_name, _), group in sorted(groups(runs).items()):
        try:
            suite = SUITES.get(suite_name)
        except RegistryError:
            continue  # no tables, nothing they read
        fns = dict.fromkeys(fn for feed in suite.feeds
                            if (fn := getattr(REPORTS.get(feed), "dataset_facts", None)))
        for fn in fns:
            for f in fn(one_protocol(group, rescorable_of(suite.env)), scratch):
                if f.key in out:
                    out[f.key].merge(f)
                else:
                    out[f.key] = f
    return [out[k] for k in sorted(out)]


def groups(runs: Sequence[RunRecord]) -> dict[tuple[str, str], list[RunRecord]]:
    """Runs by (suite, budget), as the reports take them."""
    out: dict[tuple[str, str], list[RunRecord]] = defaultdict(list)
    for r in runs:
        out[(r.tags.get("suite", r.experiment), r.tags.get("budget", "?"))].append(r)
    return dict(out)


def write(facts: Iterable[Facts], export: Path) -> dict[str, str]:
    """Write ``facts`` into the export folder ``export`` (``datasets/<key>/``); {key: source} for its
    manifest."""
    sources = {}
    for f in facts:
        d = export / DIR / f.key
        d.mkdir(parents=True, exist_ok=True)
        for name, src in sorted(f.files.items()):
            shutil.copyfile(src, d / name)
        (d / FILE).write_text(json.dumps({"name": f.name, "fingerprint": f.fingerprint, "source": f.source,
                                          "files": sorted(f.files), "values": f.values}, indent=1,
                                         sort_keys=True)
                              + "\n")
        sources[f.key] = f.source
    return sources


def read(export: Path) -> dict[str, Facts]:
    """The facts an export carries, by key (none for an export made before it carried them)."""
    out = {}
    for path in sorted((Path(export) / DIR).glob(f"*/{FILE}")):
        try:
            d = json.loads(path.read_text())
            f = Facts(d["name"], d["fingerprint"], d["values"], d["source"],
                      {n: path.parent / n for n in d.get("files", [])})
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise ValueError(f"{path}: not the facts of a dataset ({e})") from None
        missing = [n for n, p in f.files.items() if not p.is_file()]
        if missing:
            raise ValueError(f"{path}: names {', '.join(missing)}, which "
                             f"{'is' if len(missing) == 1 else 'are'} not beside it")
        out[f.key] = f
    return out


def labels(runs: Sequence[RunRecord], facts: Mapping[str, Facts]) -> list[str]:
    """One line per dataset and precision for the runs trained on demonstrations whose bytes depend on the CPU
    (their facts say ``cpu_dependent``), from what the runs recorded (``dataset_fingerprint``,
    ``budget.precision``): which runs, on which data, in which precision, and that they stay until trained
    again."""
    by: dict[tuple[str, str], list[RunRecord]] = defaultdict(list)
    for r in runs:
        f = facts.get(key_of(r))
        if f is not None and f.values.get("cpu_dependent"):
            by[(f.key, r.params.get("budget.precision", ""))].append(r)
    out = []
    for (key, precision), rs in sorted(by.items()):
        f = facts[key]
        gen = f.values.get("manifest", {}).get("generator", "?")
        where = f"built on {f.values['built_on']}, " if f.values.get("built_on") else ""
        low = precision not in ("", "float32")
        out.append(f"Trained on old CPU-dependent data{f' and in {precision}' if low else ''}: {len(rs)} of "
                   f"{len(runs)} runs (dataset {f.name} {f.fingerprint} from generator {gen}, whose "
                   f"demonstrations depend on the CPU that builds them: {where}another CPU builds other "
                   "bytes, so the set cannot be rebuilt "
                   f"elsewhere{f'; budget.precision {precision}' if precision else ''}). Kept, labelled, "
                   "until the grid is trained again.")
    return out
