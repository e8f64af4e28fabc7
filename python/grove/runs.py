"""``grove.train``, ``grove.sweep``, ``grove.merge``, ``grove.bench``, ``grove.evaluate``: the CLI's
commands (``grove train``, ``grove sweep``, ``grove sweep merge``, ``grove bench``, ``grove eval``)
as function calls of the same Rust code, with the flags as keyword arguments. Each runs without
the GIL; Ctrl-C stops it (a training run keeps its last checkpoint: ``train(resume=path)``
continues it)."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, Callable, Dict, List, NamedTuple, Optional, Sequence, Union

from . import _grove

PathLike = Union[str, "os.PathLike[str]"]
Budget = Union[str, float, int, Dict[str, float]]
Progress = Optional[Callable[[Dict[str, Any]], Any]]


class RunResult(NamedTuple):
    """What ``train``, ``sweep`` and ``bench`` return: the folder they wrote and its parsed
    summary (``summary.json`` of a run; the outcome and merged results of a sweep; the rows of
    ``bench.jsonl`` of a bench)."""

    path: Path
    summary: Any


def train(
    env: str = "cartpole",
    preset: str = "thesis",
    *,
    budget: Optional[Budget] = None,
    seed: Optional[int] = None,
    n_mcts: Optional[int] = None,
    adaptive: bool = False,
    adaptive_tau: bool = False,
    actors: Optional[int] = None,
    hidden: Optional[int] = None,
    lr: Optional[float] = None,
    episode_limit: Optional[int] = None,
    threads: Optional[int] = None,
    trainer: Optional[str] = None,
    backend: Optional[str] = None,
    adapter: Optional[str] = None,
    config: Union[PathLike, Dict[str, Any], None] = None,
    out: PathLike = "runs",
    resume: Optional[PathLike] = None,
    progress: Progress = None,
) -> RunResult:
    """Trains an AlphaZero agent under a budget, as ``grove train`` does, and returns
    ``RunResult(path, summary)``: the run folder (``config.toml``, ``episodes.csv``,
    ``decisions.jsonl``, ``weights.safetensors``, ``summary.json``...) and its summary as a dict.

    Arguments are ``grove train``'s flags: ``budget`` is wall-clock (``"120s"``, ``"5m"``, or a
    number of seconds), simulations (``"200000sims"``: reproducible) or a cost model
    (``{"cost": 400000, "simulation": 1, "train_step": 4.3, "env_step": 0}`` or the string
    ``"cost=400000,train_step=4.3"``: every simulation and training minibatch charged its price,
    with ``"decision"`` and ``"episode"`` fixed prices per decision and per episode begun;
    also reproducible); ``config`` is a TOML
    file or a dict of config keys (``{"net": {"hidden": 64}, "replay_size": 2000}``), applied
    over the preset and under the other arguments; ``resume`` continues a run folder from its last
    checkpoint (the other arguments are then ignored). ``progress`` is called after every
    finished episode with a dict (episodes, last_return, mean20, simulations, elapsed_s,
    sims_per_s, spent); an exception it raises stops the run and is raised here.

    ``Planner(env, weights=result.path)`` plans with the trained network.
    """
    path, summary = _grove.train(
        env,
        preset,
        budget=budget,
        seed=seed,
        n_mcts=n_mcts,
        adaptive=adaptive,
        adaptive_tau=adaptive_tau,
        actors=actors,
        hidden=hidden,
        lr=lr,
        episode_limit=episode_limit,
        threads=threads,
        trainer=trainer,
        backend=backend,
        adapter=adapter,
        config=_config_arg(config),
        out=os.fspath(out),
        resume=None if resume is None else os.fspath(resume),
        progress=progress,
    )
    return RunResult(Path(path), json.loads(summary))


def _config_arg(config):
    if config is None or isinstance(config, dict):
        return config
    return os.fspath(config)


def _strings(xs) -> List[str]:
    if isinstance(xs, (str, int)):
        xs = [xs]
    return [str(x) for x in xs]


def sweep(
    env: Union[str, Sequence[str]] = "cartpole",
    *,
    n_mcts: Union[int, str, Sequence[Union[int, str]], None] = None,
    variants: Union[str, Sequence[str]] = "chapter4",
    seeds: Union[int, Sequence[int]] = 3,
    budget: Budget = "120s",
    jobs: int = 1,
    cell: Optional[int] = None,
    threads: Optional[int] = None,
    episode_limit: Optional[int] = None,
    config: Union[PathLike, Dict[str, Any], None] = None,
    out: PathLike = "sweeps/sweep",
    adaptive: bool = False,
    progress: Progress = None,
) -> RunResult:
    """Runs a grid of training runs (environment x n_MCTS x variant x seed), as ``grove sweep``
    does: resumable (finished cells are skipped), ``jobs`` cells at once, then merged
    (``results.csv``, ``figures/``, ``report.md``) unless ``cell`` runs one cell alone. Returns
    ``RunResult(path, summary)`` with ``summary`` = {ran, skipped, busy, cells: [one dict per
    finished cell: final_return, best_mean20, ...], missing, results_csv, report_md, figures}.

    ``n_mcts``: values (``adaptive`` allowed), default each environment's grid; ``variants``:
    original, no-bias, parent-init, reward-norm, adaptive-norm, chapter4; ``seeds``: a count N
    (seeds 0..N-1) or a list. Failed cells raise a ``RuntimeError`` listing them (the others are
    kept). ``progress`` is called with a dict per event (``event``: plan, skipped, busy,
    started, progress, finished, failed).
    """
    envs = _strings(env)
    sims = [] if n_mcts is None else _strings(n_mcts)
    seed_list = list(range(seeds)) if isinstance(seeds, int) else [int(s) for s in seeds]
    args = [f"env={','.join(envs)}", f"variants={variants!r}", f"seeds={seeds!r}"]
    if sims:
        args.append(f"n_mcts={','.join(sims)}")
    command = "grove.sweep(" + ", ".join(args) + f", budget={budget!r}, out={os.fspath(out)!r})"
    path, summary = _grove.sweep(
        envs,
        sims,
        _strings(variants),
        seed_list,
        budget,
        jobs=jobs,
        cell=cell,
        threads=threads,
        episode_limit=episode_limit,
        config=_config_arg(config),
        out=os.fspath(out),
        adaptive=adaptive,
        command=command,
        progress=progress,
    )
    return RunResult(Path(path), json.loads(summary))


def merge(path: PathLike) -> Dict[str, Any]:
    """Collects a sweep folder's finished cells into ``results.csv``, ``figures/`` and
    ``report.md`` (``grove sweep merge``); returns what ``sweep`` returns as ``summary`` (the cells,
    the missing ones, the files)."""
    return json.loads(_grove.merge(os.fspath(path)))


def bench(
    env: str = "cartpole",
    *,
    batch: Union[int, Sequence[int]] = (1, 16, 256, 1024),
    sims: Union[int, Sequence[int]] = 32,
    net: Union[str, Sequence[str]] = ("mlp", "uniform"),
    hidden: int = 256,
    backend: Union[str, Sequence[str]] = "cpu",
    adapter: str = "auto",
    repeats: int = 7,
    threads: int = 0,
    preset: Union[str, Sequence[str]] = "thesis",
    out: PathLike = "runs/bench",
    progress: Progress = None,
) -> RunResult:
    """Simulations per second of the Rust planner, as ``grove bench`` measures it: per backend x
    preset x network x B x n_MCTS, one warm-up search, ``repeats`` timed searches over B fresh roots (the
    median is reported), one profiled search for the phase shares. Writes ``bench.jsonl`` and
    ``bench.png`` into ``out``; returns ``RunResult(path, rows)``, one dict per case (sims_per_s,
    median_s, select/expand/evaluate/backup/other shares, ...)."""
    as_list = lambda x: [x] if isinstance(x, (int, str)) else list(x)  # noqa: E731
    path, rows = _grove.bench(
        env,
        [int(b) for b in as_list(batch)],
        [int(n) for n in as_list(sims)],
        [str(n) for n in as_list(net)],
        hidden=hidden,
        backend=[str(b) for b in as_list(backend)],
        adapter=adapter,
        repeats=repeats,
        threads=threads,
        preset=[str(p) for p in as_list(preset)],
        out=os.fspath(out),
        progress=progress,
    )
    return RunResult(Path(path), json.loads(rows))


def evaluate(run: PathLike, episodes: int = 20, seed: int = 12345) -> List[float]:
    """Plays a trained agent (search with the run's network, no training; c at the end of its
    schedule) for ``episodes`` episodes at once, as ``grove eval`` does; returns their returns."""
    return list(_grove.evaluate(os.fspath(run), episodes, seed))


def envs() -> List[Dict[str, Any]]:
    """Every environment grove knows (``grove envs``): name, names (with the ``-norm`` reward
    variant), state_size S, obs_size O, num_actions A, episode_limit, description, rewards."""
    return list(_grove.env_specs())
