"""The `macmarl` command: tables, JSON, rollouts, renders, training runs and one-line errors."""

from __future__ import annotations

import csv
import json

import pytest

from macmarl.cli import main


def run(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_envs_json_lists_every_registered_env(capsys):
    code, out, _ = run(capsys, "envs", "--json")
    assert code == 0
    rows = {r["name"]: r for r in json.loads(out)["envs"]}
    assert {"box-pushing-4x4", "box-pushing-30x30"} <= set(rows)
    bp = rows["box-pushing-6x6"]
    assert bp["agents"] == 2 and bp["num_actions"] == [8, 8] and bp["obs_sizes"] == [5, 5]
    assert bp["optimal_return"] == pytest.approx(270.6055, abs=1e-4)


def test_envs_table(capsys):
    code, out, _ = run(capsys, "envs")
    assert code == 0 and "box-pushing-14x14" in out and "optimal" in out


@pytest.mark.parametrize("primitive", [False, True])
def test_rollout_optimal_reaches_the_spec_optimum(capsys, primitive):
    argv = ["rollout", "box-pushing-6x6", "--policy", "optimal", "--episodes", "2", "--json"]
    code, out, _ = run(capsys, *argv, *(["--primitive"] if primitive else []))
    result = json.loads(out)
    assert code == 0
    assert result["mean_return"] == pytest.approx(270.6055, abs=1e-4)
    assert result["min_return"] == result["max_return"]


def test_rollout_random_reports_spread(capsys):
    code, out, _ = run(capsys, "rollout", "box-pushing-6x6", "--episodes", "64", "--json")
    result = json.loads(out)
    assert code == 0 and result["min_return"] < result["mean_return"] < result["max_return"]


def test_render_writes_a_gif(capsys, tmp_path):
    from PIL import Image

    path = tmp_path / "ep.gif"
    code, out, _ = run(capsys, "render", "box-pushing-6x6", "--policy", "optimal", "--out", str(path))
    assert code == 0 and "discounted return 270.605" in out
    with Image.open(path) as gif:
        assert gif.n_frames == 7  # reset + 6 steps of the optimal episode


@pytest.mark.parametrize(
    "argv, message",
    [
        (["rollout", "box-pushin-6x6"], "unknown environment 'box-pushin-6x6'. Did you mean 'box-pushing-6x6'"),
        (["rollout", "box-pushing-7x7"], "Did you mean 'box-pushing-8x8', 'box-pushing-6x6'"),
        (["train", "box-pushing-6x6", "mac-dec-q", "--set", "horizon=0"], "horizon must be at least 1"),
        (["train", "box-pushing-6x6", "mac-dec-q", "--set", "sample_episodes=maybe"], "must be true or false"),
        (["train", "box-pushing-6x6", "mac-dec"], "unknown algorithm 'mac-dec'"),
        (["train", "box-pushing-6x6", "mac-dec-q", "--set", "lr=fast"], "config field 'lr' must be a number"),
        (["train", "box-pushing-6x6", "mac-dec-q", "--set", "batch_size=0"], "'batch_size' must be at least 1"),
        (["train", "box-pushing-6x6", "mac-dec-q", "--set", "gama=0.9"], "unknown config field 'gama'"),
        (["train", "box-pushing-6x6", "mac-dec-q", "--set", "gamma"], "must look like field=value"),
        (["train", "box-pushing-6x6", "mac-dec-q", "--config", "nope.yaml"], "config file 'nope.yaml' does not exist"),
        (["eval", "/nonexistent/run"], "is not a run directory"),
    ],
)
def test_bad_input_is_one_line_naming_the_fix(capsys, argv, message):
    code, out, err = run(capsys, *argv)
    assert code == 2
    assert message in err
    assert len(err.strip().splitlines()) == 1
    assert "Traceback" not in err


@pytest.fixture(scope="module")
def trained_run(tmp_path_factory):
    """One short two-seed training run, shared by the tests below (compiling is the slow part)."""
    out = tmp_path_factory.mktemp("cli") / "run"
    argv = ["train", "box-pushing-4x4", "mac-dec-q", "--seeds", "2", "--episodes", "20", "--quiet", "--json",
            "--out", str(out), "--set", "start_train=5", "eval_freq=10", "buffer_size=500", "batch_size=8"]
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(argv)
    assert code == 0, buf.getvalue()
    return out, json.loads(buf.getvalue())


def test_train_writes_a_complete_run_directory(trained_run):
    out, summary = trained_run
    assert summary["seeds"] == [0, 1] and len(summary["final_eval_return_per_seed"]) == 2
    for name in ("config.yaml", "metrics.csv", "params_final.msgpack", "params_best.msgpack",
                 "learning_curve.png", "summary.json"):
        assert (out / name).is_file(), name
    rows = list(csv.DictReader((out / "metrics.csv").open()))
    assert {"seed", "episodes", "env_steps", "eval_return", "wall_s"} <= set(rows[0])
    assert sorted({int(r["episodes"]) for r in rows}) == [0, 10, 20]
    assert not list(out.glob(".*")), "temporary files left behind"


def test_eval_and_render_use_the_trained_run(capsys, trained_run, tmp_path):
    out, summary = trained_run
    code, stdout, _ = run(capsys, "eval", str(out), "--episodes", "1", "--json")
    assert code == 0
    evaluated = json.loads(stdout)["eval_return_per_seed"]
    # deterministic env + greedy policy: re-evaluation equals the run's final evaluation
    assert evaluated == pytest.approx(summary["final_eval_return_per_seed"], abs=1e-4)
    code, stdout, _ = run(capsys, "render", str(out), "--out", str(tmp_path / "learned.gif"))
    assert code == 0 and (tmp_path / "learned.gif").is_file()


def test_a_run_directory_is_never_overwritten(capsys, trained_run):
    out, _ = trained_run
    code, _, err = run(capsys, "train", "box-pushing-4x4", "mac-dec-q", "--episodes", "10", "--out", str(out))
    assert code == 2 and "already holds a run" in err


def test_corrupt_parameters_are_reported(capsys, trained_run, tmp_path):
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(trained_run[0], copy)
    (copy / "params_final.msgpack").write_bytes(b"not msgpack")
    code, _, err = run(capsys, "eval", str(copy))
    assert code == 2 and "corrupt" in err and len(err.strip().splitlines()) == 1
    (copy / "config.yaml").write_text("- just a list")
    code, _, err = run(capsys, "eval", str(copy))
    assert code == 2 and "config.yaml is corrupt" in err


def test_plot_draws_runs_and_rejects_bad_input(capsys, trained_run, tmp_path):
    from macmarl import plots, runs

    out = tmp_path / "fig.png"
    code, stdout, _ = run(capsys, "plot", str(trained_run[0]), str(trained_run[0]), "--out", str(out), "--smooth", "1")
    assert code == 0 and out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and "2 curve(s)" in stdout
    x, mean, se = plots.curve(runs.read_metrics(trained_run[0]))
    assert list(x) == [0, 10, 20] and mean.shape == se.shape == (3,)
    code, _, err = run(capsys, "plot", str(trained_run[0]), "--labels", "a", "b", "--out", str(out))
    assert code == 2 and "one label per run" in err
    (tmp_path / "half").mkdir()
    (tmp_path / "half" / "config.yaml").write_text((trained_run[0] / "config.yaml").read_text())
    (tmp_path / "half" / "metrics.csv").write_text("seed,episodes\n0,zero\n")
    code, _, err = run(capsys, "plot", str(tmp_path / "half"), "--out", str(out))
    assert code == 2 and "metrics.csv is corrupt" in err and len(err.strip().splitlines()) == 1


def test_standard_error_is_sample_std_over_root_count_ignoring_gaps():
    import numpy as np

    from macmarl.plots import standard_error

    table = np.array([[1.0, 5.0, np.nan], [2.0, np.nan, 2.0], [3.0, np.nan, 4.0], [6.0, np.nan, np.nan]])
    brute = []
    for col in table.T:
        xs = [x for x in col if not np.isnan(x)]
        m = sum(xs) / len(xs)
        brute.append((sum((x - m) ** 2 for x in xs) / (len(xs) - 1) / len(xs)) ** 0.5 if len(xs) > 1 else 0.0)
    np.testing.assert_allclose(standard_error(table, axis=0), brute, rtol=1e-12)
    assert brute[0] == pytest.approx(np.std([1, 2, 3, 6], ddof=1) / 2)
    assert float(standard_error(np.array([4.0]))) == 0.0


def macro_only(horizon: int = 12):
    """A user's env factory with no ``primitive`` option (the toy env, macro-actions only)."""
    from toy_env import Workers

    return Workers(horizon=horizon)


def test_macro_only_user_env_works_where_the_cli_asks_for_the_macro_variant(capsys, monkeypatch):
    from macmarl.envs import make, registry

    monkeypatch.setitem(registry._REGISTRY, "macro-only-toy", (macro_only, {}))
    monkeypatch.setattr(registry, "_BUILT", {})
    assert make("macro-only-toy", primitive=False) is make("macro-only-toy")
    with pytest.raises(registry.EnvOptionError, match="bad option for environment 'macro-only-toy'"):
        make("macro-only-toy", primitive=True)
    code, out, _ = run(capsys, "rollout", "macro-only-toy", "--episodes", "4", "--json")
    assert code == 0 and json.loads(out)["episodes"] == 4
