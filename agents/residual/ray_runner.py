"""Training trials on Ray: a local instance by default, a cluster by address (docs/distributed.md).

A trial is one call of :func:`agents.residual.seeds.train_seed` (its options in, its JSON result
out), run as a Ray task that declares its CPUs, so Ray never places more trials on a node than
it has cores, and with ``OMP_NUM_THREADS`` (and the BLAS and numba thread counts) set to those
CPUs in its ``runtime_env``; ``train_seed`` itself trains with one torch thread.

- :func:`connect` starts a local Ray instance with one CPU slot per core, or joins the cluster
  at ``address`` (or ``RAY_ADDRESS``), shipping this checkout's ``agents`` and ``dvsa_gym``
  packages to the nodes (``py_modules``).
- :class:`TrialBatch` runs trials as tasks and hands each result back as it finishes. A trial
  whose task raised or whose worker died (a node lost, a process killed) comes back as a
  ``failed`` result with the error, after ``retries`` retries; the others go on.
- :func:`tune_search` runs a Ray Tune search over train.py's options with any of Tune's search
  algorithms, minimizing the validation selection score S (Eq. RL5).

Ray is an optional extra (``pip install -e ".[ray]"``); without it :func:`import_ray` raises
:class:`RayMissing`, whose message says how to install it.
"""

from __future__ import annotations

import io
import os
import tarfile
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

INSTALL_HINT = (
    'Ray is not installed; install the extra with  pip install -e ".[ray]"  '
    '(or  pip install "ray[tune]"), then run the command again'
)

THREAD_VARIABLES = (
    "OMP_NUM_THREADS",
    "MKL_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "NUMBA_NUM_THREADS",
)
"""Thread counts set per trial to its CPUs, so that no library of a trial starts one thread per
core of the node."""


class RayMissing(ImportError):
    """Ray (the ``ray`` extra) is not installed; the message says how to install it."""


def import_ray():
    """The ``ray`` module, or :class:`RayMissing` with the install command."""
    try:
        import ray
    except ImportError as error:
        raise RayMissing(INSTALL_HINT) from error
    return ray


def import_tune():
    """``ray.tune``, or :class:`RayMissing` with the install command."""
    import_ray()
    try:
        from ray import tune
    except ImportError as error:
        raise RayMissing(INSTALL_HINT) from error
    return tune


def trial_runtime_env(cpus_per_trial: int, ship_code: bool) -> dict[str, Any]:
    """The ``runtime_env`` of every trial: its thread counts, and on a cluster this checkout's
    packages (the nodes need the same Python environment: numpy, torch, stable-baselines3)."""
    env: dict[str, Any] = {"env_vars": {name: str(cpus_per_trial) for name in THREAD_VARIABLES}}
    if ship_code:
        import agents
        import dvsa_gym

        env["py_modules"] = [agents, dvsa_gym]
        env["excludes"] = ["__pycache__", "*.pyc"]
    return env


def connect(
    address: str | None = None, num_cpus: int | None = None, cpus_per_trial: int = 1
) -> dict[str, Any]:
    """Start or join Ray; returns what was joined: ``address`` (None for a local instance),
    ``cpus`` (the cluster's CPUs), ``nodes`` and ``init_s`` (seconds to start or join).

    Args:
        address: a cluster's address (``ray://host:10001`` or ``host:6379``); None reads
            ``RAY_ADDRESS`` and, if that is unset too, starts a local instance.
        num_cpus: CPUs of the local instance (default: every core, ``os.cpu_count()``);
            ignored on a cluster, whose nodes declare their own.
        cpus_per_trial: CPUs each trial declares; sets the trials' thread counts.
    """
    ray = import_ray()
    address = address or os.environ.get("RAY_ADDRESS") or None
    start = time.perf_counter()
    if ray.is_initialized():
        ray.shutdown()
    if address:
        ray.init(address=address, runtime_env=trial_runtime_env(cpus_per_trial, ship_code=True))
    else:
        os.environ.pop("RAY_ADDRESS", None)
        ray.init(
            num_cpus=num_cpus or os.cpu_count(),
            include_dashboard=False,
            runtime_env=trial_runtime_env(cpus_per_trial, ship_code=False),
        )
    resources = ray.cluster_resources()
    return {
        "address": address,
        "cpus": int(resources.get("CPU", 0)),
        "nodes": len([n for n in ray.nodes() if n.get("Alive")]),
        "init_s": round(time.perf_counter() - start, 1),
    }


def shutdown() -> None:
    """Leave Ray (and stop the local instance if this process started it)."""
    ray = import_ray()
    if ray.is_initialized():
        ray.shutdown()


def _pack(folders: Mapping[str, str]) -> dict[str, bytes]:
    """Each folder as tar bytes (names relative to it), for a driver on another node."""
    archives = {}
    for key, folder in folders.items():
        buffer = io.BytesIO()
        with tarfile.open(fileobj=buffer, mode="w:gz") as tar:
            if Path(folder).is_dir():
                tar.add(folder, arcname=".")
        archives[key] = buffer.getvalue()
    return archives


def _unpack(archives: Mapping[str, bytes], folders: Mapping[str, str]) -> None:
    for key, data in archives.items():
        target = Path(folders[key])
        target.mkdir(parents=True, exist_ok=True)
        with tarfile.open(fileobj=io.BytesIO(data), mode="r:gz") as tar:
            tar.extractall(target, filter="data")


def _remote_trial(
    function: Callable[[dict[str, Any]], dict[str, Any]], options: dict[str, Any], driver: str
) -> dict[str, Any]:
    """One trial inside its Ray worker: the function (its CPU time added to the result as
    ``cpu_s``, with the worker's ``node`` and ``pid``), then its folders for a remote driver."""
    import ray

    cpu = time.process_time()
    result = function(options)
    result["cpu_s"] = round(time.process_time() - cpu, 1)  # every thread of the trial's process
    result["node"] = ray.get_runtime_context().get_node_id()
    result["pid"] = os.getpid()
    if result["node"] != driver:  # the driver's disk is not this node's: send the folders
        result["_archives"] = _pack({"out": options["out"], "logdir": options["logdir"]})
    return result


def failed_result(options: Mapping[str, Any], error: BaseException) -> dict[str, Any]:
    """A trial whose task never returned (its worker died, the task raised): status
    ``failed`` with the error, in :func:`agents.residual.seeds.train_seed`'s result shape."""
    first_line = (str(error).strip().splitlines() or [""])[0]
    return {
        "seed": int(options["seed"]),
        "out": str(options["out"]),
        "logdir": str(options["logdir"]),
        "suite": options.get("suite"),
        "base": options.get("base"),
        "status": "failed",
        "error": f"{type(error).__name__}: {first_line}",
        "wall_time_s": None,
    }


class TrialBatch:
    """Trials submitted as Ray tasks (after :func:`connect`); iterate to get ``(options,
    result)`` in the order they finish, while the driver does other work in between.

    Args:
        trials: the options of each trial (train.py's, with ``seed``, ``out``, ``logdir``,
            ``suite``; see :func:`agents.residual.seeds.train_seed`).
        function: what a trial runs (default :func:`agents.residual.seeds.train_seed`; it
            must be importable on the nodes).
        cpus_per_trial: CPUs each task declares (Ray runs at most CPUs / this at once per node).
        retries: times Ray reruns a trial whose worker died (a killed process, a lost node);
            a rerun trains the seed again from scratch into the same folders. 0 reports it
            as failed at once.
    """

    def __init__(
        self,
        trials: Sequence[dict[str, Any]],
        function: Callable[[dict[str, Any]], dict[str, Any]] | None = None,
        cpus_per_trial: int = 1,
        retries: int = 0,
    ) -> None:
        ray = import_ray()
        if function is None:
            from agents.residual.seeds import train_seed

            function = train_seed
        task = ray.remote(_remote_trial).options(
            num_cpus=cpus_per_trial, max_retries=retries, retry_exceptions=False
        )
        driver = ray.get_runtime_context().get_node_id()
        self._ray = ray
        self._pending = {
            task.remote(function, dict(options), driver): options for options in trials
        }

    def __iter__(self) -> Iterator[tuple[dict[str, Any], dict[str, Any]]]:
        while self._pending:
            done, _ = self._ray.wait(list(self._pending), num_returns=1)
            options = self._pending.pop(done[0])
            try:
                result = self._ray.get(done[0])
            except Exception as error:  # a dead worker or a raising task: this trial only
                result = failed_result(options, error)
            archives = result.pop("_archives", None)
            if archives:
                _unpack(archives, {"out": options["out"], "logdir": options["logdir"]})
            yield options, result


def map_tasks(
    function: Callable[..., Any], arguments: Sequence[tuple], cpus_per_task: int = 1
) -> list[Any]:
    """``[function(*a) for a in arguments]`` as Ray tasks, in order (after :func:`connect`)."""
    ray = import_ray()
    task = ray.remote(function).options(num_cpus=cpus_per_task)
    return ray.get([task.remote(*a) for a in arguments])


def search_space(space: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """A sweep config's ``search.space`` as Tune's sample domains: each entry names one Tune
    domain and its arguments, ``{"choice": [...]}``, ``{"uniform": [low, high]}``,
    ``{"loguniform": [low, high]}``, ``{"randint": [low, high]}``, ``{"quniform": [low,
    high, q]}`` or ``{"grid_search": [...]}`` (the last with the ``basic`` search only)."""
    tune = import_tune()
    domains = {"choice", "uniform", "loguniform", "randint", "quniform", "grid_search"}
    out = {}
    for key, spec in space.items():
        if not isinstance(spec, Mapping) or len(spec) != 1 or next(iter(spec)) not in domains:
            raise ValueError(
                f"search.space.{key}: expected one of {sorted(domains)} with its arguments, "
                f'e.g. {{"choice": [0.1, 0.2]}}, got {spec!r}'
            )
        ((kind, arguments),) = spec.items()
        if kind in ("choice", "grid_search"):
            out[key] = getattr(tune, kind)(list(arguments))
        else:
            out[key] = getattr(tune, kind)(*arguments)
    return out


def tune_search(
    base: Mapping[str, Any],
    space: Mapping[str, Mapping[str, Any]],
    trial_options: Callable[[dict[str, Any], str], dict[str, Any]],
    storage: str | os.PathLike,
    algorithm: str = "basic",
    num_samples: int = 8,
    max_concurrent: int | None = None,
    cpus_per_trial: int = 1,
    retries: int = 0,
    function: Callable[[dict[str, Any]], dict[str, Any]] | None = None,
) -> list[dict[str, Any]]:
    """A Ray Tune search over train.py's options (after :func:`connect`): minimizes the kept
    model's validation selection score S (Eq. RL5; ``selection`` must be ``families``), so
    the search never sees the suite a trial is scored on.

    Args:
        base: train.py's options shared by every trial.
        space: ``{option: {domain: arguments}}``, see :func:`search_space`.
        trial_options: ``(sampled options, trial id) -> train_seed's options`` (its folders).
        storage: Tune's storage folder (absolute; on a cluster, one every node can reach).
        algorithm: ``basic`` (Tune's random and grid variant generator) or any name of
            ``tune.create_searcher`` (``optuna``, ``hyperopt``, ``bayesopt``, ``ax``, ...;
            each needs its own package).
        num_samples: sampled points (times the grid, for ``grid_search`` entries).
        max_concurrent: trials at once (default: as many as the CPUs allow).
        cpus_per_trial: CPUs each trial declares.
        retries: Tune's ``max_failures`` per trial.

    Returns:
        One train_seed result per trial, with ``trial_id`` and ``params`` (the sampled values).
    """
    tune = import_tune()
    if function is None:
        from agents.residual.seeds import train_seed

        function = train_seed

    def trainable(config: dict[str, Any]) -> None:
        trial_id = tune.get_context().get_trial_id()
        options = trial_options({**dict(base), **config}, trial_id)
        result = function(options)
        selected = result.get("selected") if isinstance(result.get("selected"), dict) else {}
        score = (selected.get("ratios") or {}).get("worst")
        tune.report(
            {
                "selection_score": float("inf") if score is None else float(score),
                "status": result["status"],
                "result": result,
            }
        )

    searcher = None
    if algorithm != "basic":
        searcher = tune.create_searcher(algorithm, metric="selection_score", mode="min")
        if max_concurrent:
            searcher = tune.search.ConcurrencyLimiter(searcher, max_concurrent=max_concurrent)
    tuner = tune.Tuner(
        tune.with_resources(trainable, {"cpu": cpus_per_trial}),
        param_space=search_space(space),
        tune_config=tune.TuneConfig(
            metric="selection_score",
            mode="min",
            search_alg=searcher,
            num_samples=num_samples,
            max_concurrent_trials=max_concurrent if algorithm == "basic" else None,
        ),
        run_config=tune.RunConfig(
            storage_path=str(Path(storage).resolve()),
            name="search",
            failure_config=tune.FailureConfig(max_failures=retries),
            verbose=1,
        ),
    )
    grid = tuner.fit()
    results = []
    for trial in grid:
        metrics = trial.metrics or {}
        params = {k: trial.config[k] for k in space if k in (trial.config or {})}
        if "result" in metrics:
            result = dict(metrics["result"])
        else:
            result = {"status": "failed", "error": repr(trial.error), "seed": base.get("seed")}
        result["trial_id"] = metrics.get("trial_id", getattr(trial, "path", None))
        result["params"] = params
        results.append(result)
    return results
