"""Run outputs: per-episode and per-check CSVs, TensorBoard scalars and per-stage learning-curve PNGs."""
from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen first)
import numpy as np  # noqa: E402
from torch.utils.tensorboard import SummaryWriter  # noqa: E402

#: Columns of ``metrics.csv`` (one row per finished training episode; ``object`` and ``layout``: what
#: the episode was about and where; ``check_episodes``: greedy-check episodes played so far in the run,
#: which count toward the stage budgets too; ``attempt``: the stage's attempt, 1 unless it was retried,
#: ``stage_retries``, and ``stage_episode`` counts from 1 again in each attempt; ``guided`` 1: the previous
#: stage rolled the episode in, ``guide_fraction``; ``failed_start`` 1: it started where an episode of the
#: latest greedy check failed, ``failed_start_fraction``).
EPISODE_FIELDS: tuple[str, ...] = ("episode", "stage", "stage_episode", "object", "layout", "return", "length",
                                   "success", "epsilon", "td_loss", "env_steps", "sps", "wall_time", "check_episodes",
                                   "attempt", "guided", "failed_start")
#: The text columns of ``metrics.csv`` (the rest are numbers).
TEXT_FIELDS: tuple[str, ...] = ("object", "layout")
#: Columns of ``checks.csv`` (one row per greedy check: after ``stage_episode`` training episodes of
#: ``stage``, ``episodes`` greedy episodes with frozen weights, ``env_steps`` of them; ``complete``: 1,
#: every check plays all its episodes).
CHECK_FIELDS: tuple[str, ...] = ("stage", "stage_episode", "episodes", "greedy_success", "env_steps",
                                 "check_episodes", "wall_time", "complete", "attempt")


def read_metrics(path: str | Path) -> list[dict[str, Any]]:
    """The rows of a ``metrics.csv`` with numeric fields converted."""
    with open(path, newline="") as stream:
        rows = list(csv.DictReader(stream))
    numeric = (set(EPISODE_FIELDS) | set(CHECK_FIELDS)) - set(TEXT_FIELDS)
    return [{k: (float(v) if k in numeric and v != "" else v) for k, v in row.items()} for row in rows]


class MetricsLogger:
    """Appends episodes to ``metrics.csv``, checks to ``checks.csv`` and both to TensorBoard; on resume
    (``resume_after`` = the checkpoint's training and check episode counts), drops rows after the checkpoint."""

    def __init__(self, run_dir: Path, resume_after: tuple[int, int] | None = None) -> None:
        self.csv_path = run_dir / "metrics.csv"
        self.checks_path = run_dir / "checks.csv"
        self._streams: list[Any] = []
        episodes, checks = resume_after if resume_after is not None else (None, None)
        self._csv = self._open(self.csv_path, EPISODE_FIELDS, "episode", episodes)
        self._checks = self._open(self.checks_path, CHECK_FIELDS, "check_episodes", checks)
        purge_step = None if episodes is None else episodes + 1
        self.writer = SummaryWriter(str(run_dir / "tensorboard"), purge_step=purge_step)

    def _open(self, path: Path, fields: tuple[str, ...], counter: str, keep_until: int | None) -> csv.DictWriter:
        """(Re)write ``path`` with its header and, on resume, the rows whose ``counter`` is at most
        ``keep_until``; then open it for appending."""
        kept: list[dict[str, Any]] = []
        if keep_until is not None and path.exists():
            kept = [row for row in read_metrics(path) if row[counter] <= keep_until]
        with open(path, "w", newline="") as stream:
            writer = csv.DictWriter(stream, fieldnames=fields)
            writer.writeheader()
            for row in kept:
                writer.writerow({k: _csv_value(row.get(k, "")) for k in fields})
        stream = open(path, "a", newline="", buffering=1)  # line-buffered: rows show at once
        self._streams.append(stream)
        return csv.DictWriter(stream, fieldnames=fields)

    def log_episode(self, row: dict[str, Any], success_rate: float) -> None:
        """One finished episode (``row`` has every :data:`EPISODE_FIELDS` key)."""
        self._csv.writerow({k: _csv_value(row[k]) for k in EPISODE_FIELDS})
        step = int(row["episode"])
        self.writer.add_scalar("charts/success_rate", success_rate, step)
        self.writer.add_scalar("charts/episode_length", row["length"], step)
        self.writer.add_scalar("charts/return", row["return"], step)
        self.writer.add_scalar("charts/epsilon", row["epsilon"], step)
        self.writer.add_scalar("curriculum/stage", row["stage"], step)
        self.writer.add_scalar("charts/SPS", row["sps"], step)
        if row["td_loss"] != "":
            self.writer.add_scalar("losses/td_loss", row["td_loss"], step)

    def log_check(self, row: dict[str, Any], episode: int) -> None:
        """One greedy check (``row`` has every :data:`CHECK_FIELDS` key), after training episode ``episode``."""
        self._checks.writerow({k: _csv_value(row[k]) for k in CHECK_FIELDS})
        self.writer.add_scalar("charts/greedy_success", row["greedy_success"], episode)
        self.writer.add_scalar("charts/check_episodes", row["check_episodes"], episode)

    def flush(self) -> None:
        """Push buffered rows to disk (done before each checkpoint)."""
        for stream in self._streams:
            stream.flush()
        self.writer.flush()

    def close(self) -> None:
        """Flush and close the CSV and TensorBoard files."""
        self.flush()
        for stream in self._streams:
            stream.close()
        self.writer.close()


def _csv_value(value: Any) -> Any:
    return f"{value:.6g}" if isinstance(value, float) else value


def rolling_mean(values: np.ndarray, window: int) -> np.ndarray:
    """Mean over the last ``window`` values at each point (shorter at the start)."""
    sums = np.cumsum(np.insert(np.asarray(values, dtype=float), 0, 0.0))
    index = np.arange(1, len(values) + 1)
    start = np.maximum(0, index - window)
    return (sums[index] - sums[start]) / (index - start)


def plot_stage_curve(rows: list[dict[str, Any]], title: str, path: Path, window: int = 100) -> Path:
    """Success rate and return over the stage's episodes (rolling ``window``) as a PNG."""
    success = np.array([row["success"] for row in rows], dtype=float)
    returns = np.array([row["return"] for row in rows], dtype=float)
    episodes = np.arange(1, len(rows) + 1)
    figure, (top, bottom) = plt.subplots(2, 1, figsize=(6, 5), sharex=True)
    top.plot(episodes, rolling_mean(success, window), color="tab:blue")
    top.set_ylabel(f"success (last {window})")
    top.set_ylim(-0.02, 1.02)
    top.grid(alpha=0.3)
    bottom.plot(episodes, rolling_mean(returns, window), color="tab:orange")
    bottom.set_ylabel("return")
    bottom.set_xlabel("episode")
    bottom.grid(alpha=0.3)
    top.set_title(title, fontsize=9)
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=100)
    plt.close(figure)
    return path
