"""grove.train, grove.sweep, grove.merge, grove.bench, grove.evaluate, grove.envs: thin calls of the
CLI's code, returning the folder and the parsed summary."""

import csv
import json
import signal
import threading
import time

import pytest

import grove


def test_envs_lists_every_environment():
    specs = {e["name"]: e for e in grove.envs()}
    assert set(specs) == {"cartpole", "mountaincar", "acrobot", "racecar", "tictactoe"}
    assert (specs["acrobot"]["state_size"], specs["acrobot"]["obs_size"]) == (4, 6)
    assert specs["cartpole"]["names"] == ["cartpole", "cartpole-norm"]
    # A game has no normalized-reward variant.
    assert specs["tictactoe"]["names"] == ["tictactoe"]
    assert specs["tictactoe"]["num_actions"] == 9


def test_train_returns_the_run_folder_and_summary(tmp_path):
    seen = []
    run = grove.train(
        "cartpole",
        budget="3000sims",
        seed=1,
        n_mcts=8,
        hidden=16,
        config={"replay_size": 200, "log_decisions_every": 0},
        out=tmp_path,
        progress=seen.append,
    )
    assert run.path.is_dir() and run.path.parent == tmp_path
    on_disk = json.loads((run.path / "summary.json").read_text())
    assert run.summary == on_disk
    assert run.summary["simulations"] >= 3000 and run.summary["episodes"] == len(seen) > 0
    assert {"episodes", "mean20", "spent", "sims_per_s"} <= set(seen[-1])
    assert (run.path / "weights.safetensors").is_file()
    # The trained network plans from Python, and `evaluate` plays it.
    planner = grove.Planner("cartpole", trees=2, simulations=8, weights=run.path)
    assert planner.evaluator == "mlp" and planner.weights()["l1.weight"].shape == (16, 4)
    returns = grove.evaluate(run.path, episodes=2)
    assert len(returns) == 2 and all(r > 0 for r in returns)
    # A simulation budget is reproducible: the same records again.
    again = grove.train(
        "cartpole",
        budget="3000sims",
        seed=1,
        n_mcts=8,
        hidden=16,
        config={"replay_size": 200, "log_decisions_every": 0},
        out=tmp_path / "again",
    )
    strip = lambda p: [r[:2] + r[3:14] for r in csv.reader(open(p / "episodes.csv"))]  # noqa
    assert strip(run.path) == strip(again.path)


def test_train_bad_arguments_raise(tmp_path):
    with pytest.raises(ValueError, match="valid names"):
        grove.train("cartpol", out=tmp_path)
    with pytest.raises(ValueError, match="budget"):
        grove.train("cartpole", budget="10 parsecs", out=tmp_path)
    with pytest.raises(ValueError, match="unknown field|bogus"):
        grove.train("cartpole", config={"bogus": 1}, out=tmp_path)
    with pytest.raises(ValueError, match="trainer"):
        grove.train("cartpole", trainer="sgd", out=tmp_path)
    with pytest.raises(ValueError, match="actors"):
        grove.train("cartpole", actors=0, out=tmp_path)
    with pytest.raises(FileNotFoundError):
        grove.train(resume=tmp_path / "nothing")
    with pytest.raises(FileNotFoundError):
        grove.train("cartpole", config=tmp_path / "missing.toml", out=tmp_path)


def test_progress_exception_stops_training(tmp_path):
    class Stop(Exception):
        pass

    def progress(p):
        raise Stop(p["episodes"])

    t0 = time.perf_counter()
    with pytest.raises(Stop):
        grove.train("cartpole", budget="60s", hidden=16, out=tmp_path, progress=progress)
    assert time.perf_counter() - t0 < 30
    # The stop request was withdrawn: the next call runs.
    grove.bench(batch=2, sims=2, net="uniform", repeats=1, out=tmp_path / "bench")


def test_ctrl_c_stops_training_and_keeps_a_resumable_run(tmp_path, sigint_raises):
    timer = threading.Timer(1.5, signal.raise_signal, args=(signal.SIGINT,))
    timer.start()
    t0 = time.perf_counter()
    with pytest.raises(KeyboardInterrupt):
        grove.train("cartpole", budget="60s", hidden=16, out=tmp_path)
    timer.join()
    assert time.perf_counter() - t0 < 20
    (run,) = list(tmp_path.iterdir())
    assert (run / "checkpoint.json").is_file() and not (run / "summary.json").exists()
    # The run resumes from its last checkpoint (and is stopped again).
    timer = threading.Timer(1.0, signal.raise_signal, args=(signal.SIGINT,))
    timer.start()
    with pytest.raises(KeyboardInterrupt):
        grove.train(resume=run)
    timer.join()
    assert json.loads((run / "checkpoint.json").read_text())["elapsed_s"] >= 0
    assert (run / "episodes.csv").is_file()


def test_sweep_and_merge(tmp_path):
    events = []
    out = tmp_path / "sweep"
    result = grove.sweep(
        "cartpole",
        n_mcts=[4, 8],
        seeds=1,
        budget="800sims",
        config={"net": {"hidden": 16}, "log_decisions_every": 0},
        out=out,
        progress=events.append,
    )
    assert result.path == out
    s = result.summary
    assert s["ran"] == 2 and s["skipped"] == 0 and len(s["cells"]) == 2
    assert {c["n_mcts"] for c in s["cells"]} == {"4", "8"}
    assert (out / "results.csv").is_file() and (out / "report.md").is_file()
    kinds = {e["event"] for e in events}
    assert {"plan", "started", "finished"} <= kinds
    # Resumable: a rerun skips both cells.
    again = grove.sweep(
        "cartpole",
        n_mcts=[4, 8],
        seeds=1,
        budget="800sims",
        config={"net": {"hidden": 16}, "log_decisions_every": 0},
        out=out,
    )
    assert again.summary["ran"] == 0 and again.summary["skipped"] == 2
    merged = grove.merge(out)
    assert len(merged["cells"]) == 2 and merged["missing"] == []
    with pytest.raises(ValueError, match="variant"):
        grove.sweep("cartpole", variants="nope", budget="800sims", out=out)


def test_bench_rows(tmp_path):
    result = grove.bench(
        batch=[1, 8], sims=4, net=["uniform", "mlp"], hidden=8, repeats=2, out=tmp_path
    )
    rows = result.summary
    assert len(rows) == 4 and (tmp_path / "bench.jsonl").is_file()
    assert {(r["net"], r["batch"]) for r in rows} == {
        ("uniform", 1),
        ("uniform", 8),
        ("mlp", 1),
        ("mlp", 8),
    }
    assert all(r["sims_per_s"] > 0 for r in rows)
    with pytest.raises(ValueError, match="network"):
        grove.bench(net="cnn", out=tmp_path)
    with pytest.raises(ValueError, match="B must be at least 1"):
        grove.bench(batch=0, out=tmp_path)
