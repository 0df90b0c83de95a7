"""What the sections of ``lfnet-report`` share (:mod:`lfnet.report.sections`): the evaluation run they read, the
folder their figures go to and the list of files read (:class:`ReportContext`); where the sweep's results are
(:func:`find_sweep`) and which warp each network corrects (:func:`warp_bases`).
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["ReportContext", "find_sweep", "warp_bases"]


def find_sweep(eval_dir: Path, sweep_dir) -> Path | None:
    """The sweep's ``sweep.json``: in ``sweep_dir`` when given, else in ``eval_dir/sweep`` or ``eval_dir``."""
    cands = [Path(str(sweep_dir)).expanduser()] if sweep_dir else [eval_dir / "sweep", eval_dir]
    return next((c / "sweep.json" for c in cands if (c / "sweep.json").is_file()), None)


def warp_bases(entries: list[dict]) -> dict[str, str]:
    """Network method → the warp-only method with the same heuristic and refinement (the warp it corrects).

    Args:
        entries: ``run.json``'s ``methods``.
    """
    kinds = {e["name"]: e for e in entries}
    bases = {}
    for name in (e["name"] for e in entries):
        k = kinds[name]
        if k["kind"] == "warp":
            continue
        base = next(
            (
                b["name"]
                for b in entries
                if b["kind"] == "warp" and b["heuristic"] == k["heuristic"] and b["refine_steps"] == k["refine_steps"]
            ),
            None,
        )
        if base:
            bases[name] = base
    return bases


@dataclass
class ReportContext:
    """What the sections share: the evaluation run, where figures go, and the list of files read.

    Attributes:
        eval_dir: the ``lfnet-eval`` output folder.
        figs: the folder the sections write their figures to (``img`` blocks name them ``figures/NAME``).
        run: ``run.json``.
        metrics: ``metrics.json`` (split → method → entry).
        read: every input file read so far, in reading order (duplicates allowed).
        methods: the method names, in ``run.json``'s order.
        kinds: method name → its ``run.json`` entry.
        grid: the angular grid ``[rows, cols]``.
        splits: the evaluated splits, in ``metrics.json``'s order.
        diff_to: network method → the warp-only method it corrects (see :func:`warp_bases`).
    """

    eval_dir: Path
    figs: Path
    run: dict
    metrics: dict
    read: list[Path] = field(default_factory=list)
    methods: list[str] = field(init=False)
    kinds: dict[str, dict] = field(init=False)
    grid: list[int] = field(init=False)
    splits: list[str] = field(init=False)
    diff_to: dict[str, str] = field(init=False)

    def __post_init__(self) -> None:
        self.grid = self.run["data"]["grid"]
        self.methods = [m["name"] for m in self.run["methods"]]
        self.kinds = {m["name"]: m for m in self.run["methods"]}
        self.splits = list(self.metrics)
        self.diff_to = warp_bases(self.run["methods"])

    @classmethod
    def load(cls, eval_dir: Path, figs: Path) -> ReportContext:
        """Read ``metrics.json`` and ``run.json`` of ``eval_dir`` and create ``figs``.

        Raises:
            FileNotFoundError: when ``eval_dir`` holds no ``metrics.json`` / ``run.json``.
        """
        read: list[Path] = []
        metrics, run = _load_json(eval_dir / "metrics.json", read), _load_json(eval_dir / "run.json", read)
        if metrics is None or run is None:
            raise FileNotFoundError(f"{eval_dir} is not an lfnet-eval folder: metrics.json or run.json is missing")
        figs.mkdir(parents=True, exist_ok=True)
        return cls(eval_dir, figs, run, metrics, read)

    def mark(self, path: Path) -> Path:
        """``path``, noted as read."""
        self.read.append(Path(path))
        return Path(path)

    def load_json(self, path: Path):
        """The JSON at ``path`` (noted as read), or ``None`` when there is no such file."""
        return _load_json(path, self.read)

    def read_csv(self, path: Path) -> list[dict]:
        """The rows of the CSV at ``path`` (noted as read), or ``[]`` when there is no such file."""
        if not path.is_file():
            return []
        with open(self.mark(path), newline="") as f:
            return list(csv.DictReader(f))


def _load_json(path: Path, read: list):
    if not Path(path).is_file():
        return None
    read.append(Path(path))
    return json.loads(Path(path).read_text())
