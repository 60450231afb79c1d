"""Running the runs of an experiment suite: locally in a process pool or as Ray tasks, resumably.

A suite is a list of :class:`RunSpec` (one training run each, per seed, plus its evaluations).
The driver turns each into a JSON-able task; :func:`execute_task` does one in a worker process
(or a Ray task) and writes everything into the run's own folder
``<suite dir>/runs/<name>__s<seed>/``: the training run (:func:`start_run`, or :func:`resume_run`
after a kill), then ``evals/<evaluation>.json`` per evaluation (:func:`evaluate`). A run is
finished when its folder has its final model and every evaluation JSON; a finished run is
skipped, a killed one resumes from its latest checkpoint. A run that fails is reported and the
others go on; a run whose budget derives from a failed run fails with it. A finished run of the
same config in another suite folder of the same code version is copied instead of retrained.
"""
from __future__ import annotations

import hashlib
import json
import logging
import shutil
import socket
import sys
import time
import traceback
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

from icl_policy_node.core.train_config import TrainConfig
from icl_policy_node.experiments.evaluation_record import write_evaluation

LOG = logging.getLogger("icl.experiments")
MODEL_FILE = Path("checkpoints") / "model.pt"
PEER_MODEL_FILE = Path("checkpoints") / "model.zip"
SUITE_FILE = "suite.json"
#: Source folders whose code decides a run's numbers (the code-version stamp hashes them).
VERSIONED_PACKAGES = ("icl_instruction_node.core", "icl_sim_node.core", "icl_policy_node.core",
                      "icl_policy_node.training", "icl_policy_node.experiments")
#: Modules of those folders that only present results (changing them keeps the version).
UNVERSIONED_MODULES = ("cli.py", "report.py", "results_doc.py")
#: Config fields that do not change what a run computes (ignored when looking for a twin run).
NOT_IDENTITY = ("run.exp_name", "run.runs_dir", "run.device")
RAY_CONNECT_TIMEOUT_S = 3.0


class SuiteError(ValueError):
    """A bad request (unknown suite, bad seeds or budget, unreachable Ray cluster); the message says which."""


@dataclass(frozen=True)
class EvalSpec:
    """One evaluation of a run's checkpoint: ``stage`` (1-based, None: the checkpoint's own), layout, poses."""

    name: str
    checkpoint: str = "model.pt"
    stage: int | None = None
    layout: str | None = None
    poses: str = "heldout"


@dataclass(frozen=True)
class RunSpec:
    """One run of a suite (per seed): config changes on the suite's base, its evaluations, and
    optionally a run of the same seed that it waits for and whose totals ``derive`` turns into
    more changes (e.g. the same number of episodes played)."""

    name: str
    changes: dict[str, Any]
    evaluations: tuple[EvalSpec, ...]
    depends_on: str | None = None
    derive: Callable[[dict[str, Any]], dict[str, Any]] | None = None
    kind: str = "icl"  # "icl": our trainer; "sb3": the Stable-Baselines3 peer (icl_policy_node.experiments.peer)


@dataclass
class Outcome:
    """What happened to one run in this invocation."""

    key: str
    status: str = "pending"  # finished | failed
    trained: bool = False  # trained (or resumed) in this invocation
    evaluated: int = 0  # evaluations run in this invocation
    reused_from: str = ""
    error: str = ""
    seconds: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)


def run_key(name: str, seed: int) -> str:
    """The run's folder name: ``<name>__s<seed>``."""
    return f"{name}__s{seed}"


def code_version() -> str:
    """A 12-hex stamp of the sources that decide the numbers (see :data:`VERSIONED_PACKAGES`)."""
    import importlib

    digest = hashlib.sha256()
    for package in VERSIONED_PACKAGES:
        folder = Path(importlib.import_module(package).__file__).parent
        for path in sorted(folder.glob("*.py")):
            if path.name not in UNVERSIONED_MODULES:
                digest.update(f"{package}/{path.name}\0".encode() + path.read_bytes())
    return digest.hexdigest()[:12]


def suite_folder(root: Path, suite: str, budget: str, version: str) -> Path:
    """``root/<suite>`` (``<suite>-<budget>`` below the standard budget's), or, when that folder holds
    results of another code version, ``...@<version>`` next to it (with a warning)."""
    base = root / (suite if budget == "standard" else f"{suite}-{budget}")
    marker = base / SUITE_FILE
    if marker.is_file():
        found = json.loads(marker.read_text()).get("code_version")
        if found != version:
            apart = base.with_name(f"{base.name}@{version}")
            message = (f"icl experiments: {base} holds results of code version {found}, this code is {version}; "
                       f"keeping them apart: writing to {apart}")
            LOG.warning(message)
            print(message, file=sys.stderr)
            return apart
    return base


def fingerprint(config: dict[str, Any]) -> str:
    """The identity of a run's config (every field but :data:`NOT_IDENTITY`)."""
    data = {k: v for k, v in TrainConfig.from_dict(config).fields().items() if k not in NOT_IDENTITY}
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()


def find_twin(root: Path, config: dict[str, Any], version: str, exclude: Path) -> Path | None:
    """A finished run folder under ``root/*/runs/`` of code ``version`` with the same config identity."""
    wanted = fingerprint(config)
    for marker in sorted(root.glob(f"*/{SUITE_FILE}")):
        if json.loads(marker.read_text()).get("code_version") != version:
            continue
        for path in sorted(marker.parent.glob("runs/*/config.json")):
            run_dir = path.parent
            if run_dir != exclude and (run_dir / MODEL_FILE).is_file() \
                    and fingerprint(json.loads(path.read_text())) == wanted:
                return run_dir
    return None


def finished(task: dict[str, Any]) -> bool:
    """True when the task's folder has its final model and every evaluation JSON."""
    run_dir = Path(task["run_dir"])
    model = PEER_MODEL_FILE if task["kind"] == "sb3" else MODEL_FILE
    return (run_dir / model).is_file() and all((run_dir / "evals" / f"{e['name']}.json").is_file()
                                               for e in task["evaluations"])


def execute_task(task: dict[str, Any]) -> dict[str, Any]:
    """Train (or resume, or skip) one run and run its missing evaluations; never raises.

    Returns ``{"status", "trained", "evaluated", "error", "seconds"}``.
    """
    started = time.perf_counter()
    result = {"status": "finished", "trained": False, "evaluated": 0, "error": "", "seconds": 0.0}
    try:
        import torch

        torch.set_num_threads(1)
        if task["kind"] == "sb3":
            from icl_policy_node.experiments.peer import run_peer

            result["trained"], result["evaluated"] = run_peer(task)
        else:
            result["trained"] = _train(task)
            result["evaluated"] = _evaluate_all(task)
    except Exception as error:  # noqa: BLE001 - a failing run is reported, the suite goes on
        result["status"] = "failed"
        result["error"] = f"{type(error).__name__}: {error}"
        LOG.error("run %s failed:\n%s", task["run_dir"], traceback.format_exc())
    result["seconds"] = round(time.perf_counter() - started, 1)
    return result


def _train(task: dict[str, Any]) -> bool:
    from icl_policy_node.core.train_config import TrainConfig
    from icl_policy_node.training.training_run import resume_run, start_run

    run_dir = Path(task["run_dir"])
    if (run_dir / MODEL_FILE).is_file():
        return False
    if (run_dir / "checkpoints" / "latest.pt").is_file():
        LOG.info("resuming %s", run_dir)
        resume_run(run_dir, show_progress=False)
        _final_model_after_last_stage(run_dir, task["config"]["task"]["instruction"])
        return True
    if run_dir.exists():  # killed before its first checkpoint: start again
        shutil.rmtree(run_dir)
    run_dir.parent.mkdir(parents=True, exist_ok=True)
    start_run(TrainConfig.from_dict(task["config"]), show_progress=False, run_dir=run_dir)
    return True


def _final_model_after_last_stage(run_dir: Path, instruction: str) -> None:
    """A run killed between its last stage's checkpoint and ``model.pt`` resumes with nothing left to
    train: its final model is that stage's checkpoint (what the trainer would have saved)."""
    from icl_instruction_node.core.parser import parse_instruction

    last = run_dir / "checkpoints" / f"stage{parse_instruction(instruction).n_stages}.pt"
    if not (run_dir / MODEL_FILE).is_file() and last.is_file():
        shutil.copyfile(last, run_dir / MODEL_FILE)


def _evaluate_all(task: dict[str, Any]) -> int:
    from icl_policy_node.training.evaluate import evaluate

    run_dir, done = Path(task["run_dir"]), 0
    for spec in task["evaluations"]:
        path = run_dir / "evals" / f"{spec['name']}.json"
        if path.is_file():
            continue
        report = evaluate(run_dir / "checkpoints" / spec["checkpoint"], episodes=task["eval_episodes"],
                          seed=task["eval_seed"], layout=spec["layout"], poses=spec["poses"], stage=spec["stage"],
                          maxtime=task["eval_maxtime"], device=task["config"]["run"]["device"])
        write_evaluation(path, report.to_dict(), spec, task)
        done += 1
    return done


class LocalExecutor:
    """Tasks in a pool of ``workers`` processes (spawned; 0: in this process, one after another)."""

    def __init__(self, workers: int) -> None:
        if workers < 0:
            raise SuiteError(f"--workers must be >= 0, got {workers}")
        self.workers = workers

    def run(self, tasks: Sequence[dict[str, Any]]) -> Iterator[tuple[int, dict[str, Any]]]:
        """Yield ``(index, result)`` as tasks finish."""
        if self.workers == 0:
            for index, task in enumerate(tasks):
                yield index, execute_task(task)
            return
        with ProcessPoolExecutor(self.workers, mp_context=get_context("spawn")) as pool:
            futures = {pool.submit(execute_task, task): index for index, task in enumerate(tasks)}
            for future in as_completed(futures):
                try:
                    yield futures[future], future.result()
                except Exception as error:  # noqa: BLE001 - a worker that died (e.g. out of memory)
                    yield futures[future], {"status": "failed", "trained": False, "evaluated": 0, "seconds": 0.0,
                                            "error": f"worker died: {type(error).__name__}: {error}"}


class RayExecutor:
    """Each task a Ray task (one CPU) on the cluster at ``address`` ("auto": the one this machine
    belongs to; "local": start one here); every task writes its own run folder."""

    def __init__(self, address: str) -> None:
        try:
            import ray
        except ImportError:
            raise SuiteError("--ray needs the ray package: pip install ray==2.61.0") from None
        self.ray = ray
        if not ray.is_initialized():
            connect_ray(ray, address)
        self.remote = ray.remote(num_cpus=1, max_retries=0)(execute_task)

    def run(self, tasks: Sequence[dict[str, Any]]) -> Iterator[tuple[int, dict[str, Any]]]:
        """Yield ``(index, result)`` as the Ray tasks finish."""
        refs = {self.remote.remote(task): index for index, task in enumerate(tasks)}
        waiting = list(refs)
        while waiting:
            done, waiting = self.ray.wait(waiting, num_returns=1)
            try:
                yield refs[done[0]], self.ray.get(done[0])
            except Exception as error:  # noqa: BLE001 - a task whose worker died
                yield refs[done[0]], {"status": "failed", "trained": False, "evaluated": 0, "seconds": 0.0,
                                      "error": f"ray task died: {type(error).__name__}: {error}"}


def connect_ray(ray: Any, address: str) -> None:
    """``ray.init`` for ``address``; a host:port that does not answer within
    :data:`RAY_CONNECT_TIMEOUT_S` is a :class:`SuiteError` at once (ray itself retries for a minute)."""
    if address == "local":
        ray.init(include_dashboard=False, log_to_driver=False)
        return
    if address != "auto":
        host, _, port = address.removeprefix("ray://").rpartition(":")
        if not host or not port.isdigit():
            raise SuiteError(f"--ray address {address!r} is not HOST:PORT, ray://HOST:PORT, auto or local")
        try:
            socket.create_connection((host, int(port)), timeout=RAY_CONNECT_TIMEOUT_S).close()
        except OSError as error:
            raise SuiteError(f"cannot reach the Ray cluster at {address!r} within {RAY_CONNECT_TIMEOUT_S:.0f} s "
                             f"({error}); is `ray start --head` running there, and is the port open?") from None
    try:
        ray.init(address=address, log_to_driver=False)
    except (ConnectionError, RuntimeError, ValueError) as error:
        raise SuiteError(f"cannot connect to the Ray cluster {address!r}: {error}") from None


def execute(specs: Sequence[RunSpec], seeds: Sequence[int], make_task: Callable[[RunSpec, int, dict], dict],
            executor: LocalExecutor | RayExecutor, totals: Callable[[Path], dict[str, Any]],
            root: Path, version: str) -> dict[str, Outcome]:
    """Run every (spec, seed), dependencies first; returns an :class:`Outcome` per run key."""
    by_name = {spec.name: spec for spec in specs}
    outcomes: dict[str, Outcome] = {}
    pending = [(spec, seed) for seed in seeds for spec in specs]
    while pending:
        wave, later = [], []
        for spec, seed in pending:
            key = run_key(spec.name, seed)
            dependency = outcomes.get(run_key(spec.depends_on, seed)) if spec.depends_on else None
            if spec.depends_on and dependency is None:
                later.append((spec, seed))
            elif dependency is not None and dependency.status != "finished":
                outcomes[key] = Outcome(key, "failed", error=f"depends on {dependency.key}, which failed")
            else:
                try:
                    derived = (spec.derive(totals(Path(dependency.extra["run_dir"])))
                               if dependency and spec.derive else {})
                    wave.append((key, make_task(spec, seed, derived)))
                except Exception as error:  # noqa: BLE001 - e.g. a variant whose config is invalid
                    outcomes[key] = Outcome(key, "failed", error=f"{type(error).__name__}: {error}")
        if not wave and later:
            missing = sorted({spec.depends_on for spec, _ in later if spec.depends_on not in by_name})
            raise SuiteError(f"runs depend on runs the suite does not have: {missing}")
        pending = later
        _run_wave(wave, executor, outcomes, root, version)
    return outcomes


def _run_wave(wave: list[tuple[str, dict]], executor: LocalExecutor | RayExecutor, outcomes: dict[str, Outcome],
              root: Path, version: str) -> None:
    todo = []
    for key, task in wave:
        outcome = outcomes[key] = Outcome(key, extra={"run_dir": task["run_dir"]})
        if finished(task):
            outcome.status = "finished"
            continue
        run_dir = Path(task["run_dir"])
        twin = None if task["kind"] != "icl" or run_dir.exists() else find_twin(root, task["config"], version,
                                                                               run_dir)
        if twin is not None:
            LOG.info("%s: reusing the finished run %s (same config)", key, twin)
            shutil.copytree(twin, run_dir, ignore=shutil.ignore_patterns("evals", "tensorboard", "*.tmp"))
            outcome.reused_from = str(twin)
        todo.append((key, task))
    for index, result in executor.run([task for _, task in todo]):
        outcome = outcomes[todo[index][0]]
        outcome.status, outcome.trained, outcome.evaluated = result["status"], result["trained"], result["evaluated"]
        outcome.error, outcome.seconds = result["error"], result["seconds"]
        LOG.info("%s: %s%s (%.0f s)", outcome.key, outcome.status, f" ({outcome.error})" if outcome.error else "",
                 outcome.seconds)
