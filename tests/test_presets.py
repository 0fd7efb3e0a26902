"""Presets (configs/<env>/<algo>[-primitive].yaml) and the paper's figures (configs/figures/).

The hand-typed cells below were copied from spec algorithms.md §11 (not from the files): each is
"a_lr/c_lr, train_freq/n_env, critic-target period, n_step_TD" plus the row's γ, ε and budget.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
import yaml

from macmarl import experiment
from macmarl.algos.actor_critic import ActorCriticConfig
from macmarl.algos.ppo import PPOConfig
from macmarl.algos.value_based import ValueConfig
from macmarl.cli import main
from macmarl.config import ConfigError
from macmarl.envs import make, names
from macmarl.figures import Figure, FigureError, figure_names, figures, load_figure

AC = ("mac-iac", "mac-cac", "naive-mac-iacc", "mac-iaicc")
VB = ("mac-dec-q", "mac-cen-q", "mac-dec-ddrqn", "parallel-mac-dec-ddrqn")
PPO = ("mac-ippo", "mac-mappo")
SHIPPED = [(env, name) for env, name in experiment.presets() if env in names()]


def split(name: str) -> tuple[str, bool]:
    algo = name.removesuffix("-primitive")
    return algo, algo != name


# ------------------------------------------------------------------------------ every preset
@pytest.mark.parametrize("env,name", SHIPPED, ids=[f"{e}/{n}" for e, n in SHIPPED])
def test_every_preset_resolves_and_names_its_source(env, name):
    algo, primitive = split(name)
    cfg = experiment.resolve_config(env, algo, primitive=primitive)
    assert cfg.env == env and cfg.algo == algo and cfg.primitive == primitive
    assert isinstance(cfg, ActorCriticConfig if algo in AC else PPOConfig if algo in PPO else ValueConfig)
    built = experiment.make_env(cfg)
    assert built.primitive == primitive
    text = experiment.preset_path(env, algo, primitive).read_text()
    first = text.splitlines()[0]
    source = ("docs/decisions.md",) if algo in PPO else ("section 11", "14.1")  # PPO: no script cell
    assert first.startswith("# ") and any(s in first for s in source), first
    # YAML 1.1 reads 3e-05 (no dot) as a string: every number in a preset must load as a number
    assert not [k for k, v in yaml.safe_load(text).items() if isinstance(v, str) and re.fullmatch(r"[-+.\deE]+", v)]
    if algo in AC:  # the reference runner's batches, like the paper's curves (docs/decisions.md)
        assert cfg.ref_collection


def test_only_env_folders_the_quickstart_and_the_tuned_hold_presets():
    folders = {env for env, _ in experiment.presets()}
    assert folders - set(names()) == {"quickstart", "tuned"}
    assert "figures" not in folders


TUNED = sorted((experiment.CONFIG_DIR / "tuned").glob("*.yaml"))


@pytest.mark.parametrize("path", TUNED, ids=[p.stem for p in TUNED])
def test_every_tuned_preset_is_its_shipped_preset_with_the_fields_it_lists(path):
    listed = yaml.safe_load(path.read_text())
    env, name = listed.pop("extends").split("/")
    algo, primitive = split(name)
    assert path.stem.startswith(f"{env}-{name}-")
    tuned = experiment.resolve_config(env, algo, path, primitive=primitive)
    shipped = experiment.resolve_config(env, algo, primitive=primitive)
    changed = {k: getattr(tuned, k) for k in vars(shipped) if getattr(tuned, k) != getattr(shipped, k)}
    assert changed == listed and changed
    assert "docs/results.md" in path.read_text().split("\nextends:")[0]  # the comment names its evidence


def test_a_tuned_preset_goes_only_with_the_pair_it_extends(tmp_path):
    path = tmp_path / "tuned.yaml"
    path.write_text("extends: box-pushing-6x6/mac-cac\ntrain_freq: 32\n")
    assert experiment.resolve_config("box-pushing-6x6", "mac-cac", path).train_freq == 32
    for env, primitive in (("box-pushing-10x10", False), ("box-pushing-6x6", True)):
        with pytest.raises(ConfigError, match="extends the preset 'box-pushing-6x6/mac-cac', so it is for that pair"):
            experiment.resolve_config(env, "mac-cac", path, primitive=primitive)


# Every cell of spec §11 that has an env here (Overcooked map C is not in the paper and not
# implemented; Warehouse has no primitive-action variant), plus the value-based presets built
# without a script and the primitive value-based baselines of Figure 7.
EXPECTED = (
    [(f"box-pushing-{n}x{n}", a) for n in (6, 8, 10, 12, 14) for a in AC + ("mac-iac-primitive", "mac-cac-primitive")]
    + [(f"box-pushing-{n}x{n}", a + s) for n in (8, 10, 12, 20, 30) for a in VB
       for s in ("", "-primitive") if not (s and "ddrqn" in a)]
    + [(f"overcooked-{m}", a) for m in "ab" for a in AC + ("mac-iac-primitive", "mac-cac-primitive") + VB
       + ("mac-dec-q-primitive", "mac-cen-q-primitive")]
    + [(f"warehouse-{s}", a) for s in ("a", "b", "c", "d", "e", "ablation") for a in AC]
    + [(f"warehouse-{s}", a) for s in "abe" for a in VB]
    + [("warehouse-b-3robots", "mac-iaicc"), ("warehouse-b-3robots", "naive-mac-iacc")]
    # macro-action PPO (issue 14, no script cells): every env of a figure panel where Mac-IAICC appears
    + [(f"box-pushing-{n}x{n}", a) for n in (6, 8, 10, 12, 14) for a in PPO]
    + [(f"warehouse-{s}", a) for s in "abcde" for a in PPO]
    + [(f"overcooked-{m}", a) for m in "ab" for a in PPO]
)


def test_every_spec_cell_has_a_preset_and_nothing_else_ships():
    # Box Pushing 30 + 30, Overcooked 2 x 12, Warehouse 24 + 12 + 2, PPO 2 x (5 + 5 + 2)
    assert len(set(EXPECTED)) == len(EXPECTED) == 146
    assert sorted(set(SHIPPED) - set(EXPECTED)) == [] and sorted(set(EXPECTED) - set(SHIPPED)) == []


def test_warehouse_has_no_primitive_presets():
    assert not [p for p in experiment.CONFIG_DIR.glob("warehouse-*/*-primitive.yaml")]
    with pytest.raises(Exception, match="macro-actions only"):
        make("warehouse-a", primitive=True)


# --------------------------------------------------------------------- hand-typed spec cells
CELL_FIELDS = ("actor_lr", "critic_lr", "train_freq", "n_envs", "c_target_update_freq", "n_step_td")
ROW_FIELDS = ("gamma", "eps_end", "eps_stable_at", "total_episodes")
NET_FIELDS = ("actor_mlp", "actor_gru", "actor_head", "critic_mlp", "critic_gru", "critic_head")

AC_CELLS = {
    # Warehouse row E (script label E = paper Warehouse-D), Naive: its (!) horizon 250 is not kept.
    ("warehouse-d", "naive-mac-iacc", False): ((5e-4, 5e-4, 4, 4, 32, 5), (1.0, 0.01, 10_000, 100_000),
                                               (32, 32, 32, 32, 64, 32)),
    # Warehouse row B (= paper Warehouse-E), Naive with its own ε end 0.01.
    ("warehouse-e", "naive-mac-iacc", False): ((3e-4, 3e-3, 4, 4, 32, 3), (1.0, 0.01, 10_000, 40_000),
                                               (32, 32, 32, 32, 64, 32)),
    ("warehouse-e", "mac-cac", False): ((3e-4, 3e-3, 4, 4, 16, 5), (1.0, 0.05, 10_000, 40_000),
                                        (32, 64, 32, 32, 64, 32)),
    # Warehouse row C (= paper Warehouse-B).
    ("warehouse-b", "mac-cac", False): ((5e-4, 1e-3, 8, 8, 64, 5), (1.0, 0.01, 10_000, 80_000),
                                        (32, 64, 32, 32, 64, 32)),
    ("warehouse-b-3robots", "mac-iaicc", False): ((3e-4, 3e-3, 4, 4, 64, 5), (1.0, 0.01, 10_000, 80_000),
                                                  (32, 32, 32, 32, 64, 32)),
    # Warehouse row D (= paper Warehouse-C).
    ("warehouse-c", "mac-iac", False): ((5e-4, 1e-3, 8, 8, 64, 5), (1.0, 0.01, 10_000, 80_000),
                                        (32, 32, 32, 32, 32, 32)),
    ("warehouse-a", "mac-iaicc", False): ((5e-4, 5e-4, 4, 4, 32, 5), (1.0, 0.05, 10_000, 40_000),
                                          (32, 32, 32, 32, 64, 32)),
    ("warehouse-ablation", "mac-iac", False): ((5e-4, 5e-4, 16, 16, 16, 5), (1.0, 0.05, 10_000, 40_000),
                                               (32, 32, 32, 32, 32, 32)),
    # Overcooked: centralized critics 128/128/64/64, actors 32; B trains 120k episodes.
    ("overcooked-b", "mac-cac", False): ((1e-4, 3e-3, 4, 4, 16, 3), (0.99, 0.05, 20_000, 120_000),
                                         (32, 32, 32, 128, 64, 64)),
    ("overcooked-a", "mac-cac", True): ((3e-4, 3e-3, 8, 8, 16, 5), (0.99, 0.05, 20_000, 100_000),
                                        (32, 32, 32, 128, 64, 64)),
    ("overcooked-a", "naive-mac-iacc", False): ((3e-4, 3e-3, 4, 4, 16, 5), (0.99, 0.05, 20_000, 100_000),
                                                (32, 32, 32, 128, 64, 64)),
    ("overcooked-b", "mac-iac", True): ((3e-4, 3e-3, 4, 4, 8, 5), (0.99, 0.05, 20_000, 120_000),
                                        (32, 32, 32, 32, 32, 32)),
    # Box Pushing: 12x12 Mac-IAC is the one cell with two waves; primitive CAC 10x10 decays in 4k.
    ("box-pushing-12x12", "mac-iac", False): ((1e-3, 3e-3, 16, 8, 128, 3), (0.98, 0.01, 6000, 40_000),
                                              (32, 32, 32, 32, 32, 32)),
    ("box-pushing-10x10", "mac-cac", True): ((1e-3, 3e-3, 8, 8, 128, 0), (0.98, 0.01, 4000, 40_000),
                                             (32, 32, 32, 32, 32, 32)),
    ("box-pushing-14x14", "mac-iaicc", False): ((5e-4, 3e-3, 48, 48, 48, 0), (0.98, 0.01, 8000, 40_000),
                                                (32, 32, 32, 32, 32, 32)),
}


@pytest.mark.parametrize("key", list(AC_CELLS), ids=[f"{e}/{a}{'-p' if p else ''}" for e, a, p in AC_CELLS])
def test_actor_critic_cells_match_the_spec_table(key):
    env, algo, primitive = key
    cell, row, nets = AC_CELLS[key]
    cfg = experiment.resolve_config(env, algo, primitive=primitive)
    assert tuple(getattr(cfg, f) for f in CELL_FIELDS) == cell
    assert tuple(getattr(cfg, f) for f in ROW_FIELDS) == row
    assert tuple(getattr(cfg, f) for f in NET_FIELDS) == nets
    assert cfg.critic_input == ("state" if env.startswith("box") and algo in ("mac-iaicc", "naive-mac-iacc")
                                else "history")
    assert (cfg.horizon, cfg.entropy_coef, cfg.eval_episodes, cfg.pg_weight) == (None, 0.0, 10, "end")


def test_warehouse_horizons_are_the_rows_own():
    assert {s: make(f"warehouse-{s}").horizon for s in "abcde"} == {"a": 200, "b": 250, "c": 250, "d": 300, "e": 200}
    assert make("warehouse-b-3robots").num_agents == 4 and make("warehouse-b").num_agents == 3


VB_FIELDS = ("lr", "batch_size", "train_freq", "buffer_size", "start_train", "init_h", "end_h", "total_episodes",
             "gamma", "eps_decay_episodes", "history_explore")
VB_CELLS = {
    # WH C Cen-Q (= paper Warehouse-B) keeps the script's hysteresis 0.2 -> 0.4 (!).
    ("warehouse-b", "mac-cen-q"): (5e-5, 64, 64, 2000, 2000, 0.2, 0.4, 80_000, 1.0, 10_000, False),
    ("warehouse-e", "mac-dec-q"): (5e-5, 64, 128, 2000, 2000, 0.2, 0.4, 40_000, 1.0, 10_000, False),
    ("overcooked-b", "mac-dec-q"): (5e-4, 32, 64, 3000, 3000, 1.0, 1.0, 100_000, 0.99, 20_000, True),
    # No script: the Mac-Cen-Q row's shared fields and learning rate, the Mac-Dec-Q row's hysteresis.
    ("overcooked-b", "parallel-mac-dec-ddrqn"): (1e-4, 64, 64, 500, 500, 1.0, 1.0, 100_000, 0.99, 20_000, True),
    ("warehouse-b", "mac-dec-ddrqn"): (5e-5, 64, 64, 2000, 2000, 0.2, 0.4, 80_000, 1.0, 10_000, False),
    ("box-pushing-30x30", "mac-dec-ddrqn"): (1e-3, 32, 45, 100_000, 500, 0.2, 0.4, 40_000, 0.98, 8000, False),
}


@pytest.mark.parametrize("key", list(VB_CELLS), ids=["/".join(k) for k in VB_CELLS])
def test_value_based_cells_match_the_spec_table(key):
    cfg = experiment.resolve_config(*key)
    assert tuple(getattr(cfg, f) for f in VB_FIELDS) == VB_CELLS[key]


def test_overcooked_ddrqn_nets_are_table_2():
    cfg = experiment.resolve_config("overcooked-a", "mac-dec-ddrqn")
    assert (cfg.cen_mlp, cfg.cen_gru, cfg.cen_head, cfg.dec_mlp, cfg.dec_gru, cfg.dec_head) == (128, 64, 64, 32, 32, 32)
    assert cfg.cen_explore and cfg.lr == 3e-5


def _file(env: str, name: str) -> dict:
    return yaml.safe_load((experiment.CONFIG_DIR / env / f"{name}.yaml").read_text())


@pytest.mark.parametrize("env", sorted({e for e, n in SHIPPED if n == "mac-dec-ddrqn"}))
def test_ddrqn_presets_follow_one_rule(env):
    """docs/decisions.md: every field of the Mac-Cen-Q preset but its hysteresis, which (with
    the decentralized nets) comes from the Mac-Dec-Q preset; Parallel is the same file."""
    cen, dec = _file(env, "mac-cen-q"), _file(env, "mac-dec-q")
    ddrqn, parallel = _file(env, "mac-dec-ddrqn"), _file(env, "parallel-mac-dec-ddrqn")
    assert ddrqn == parallel
    hysteresis = ("dynamic_h", "init_h", "end_h")
    for key, value in cen.items():
        if key not in hysteresis:
            assert ddrqn[key] == value, key
    for key in ("init_h", "end_h", "dec_mlp", "dec_gru", "dec_head"):
        assert ddrqn[key] == dec[key], key
    assert ddrqn["cen_explore"] is True and "horizon" not in ddrqn


@pytest.mark.parametrize("env,name", [(e, n) for e, n in SHIPPED if n in ("mac-dec-q-primitive", "mac-cen-q-primitive")])
def test_primitive_value_based_presets_reuse_the_macro_cell(env, name):
    assert _file(env, name) == {**_file(env, name.removesuffix("-primitive")), "primitive": True}


# ----------------------------------------------------------------------------------- figures
def test_figures_are_seven_in_numeric_order():
    assert figure_names() == [f"fig{i}" for i in range(7, 14)]


@pytest.fixture(scope="module")
def shipped() -> dict[str, Figure]:
    return {f.name: f for f in figures()}


def test_every_figure_job_resolves(shipped):
    for fig in shipped.values():
        jobs = fig.jobs()
        assert len(jobs) == len(fig.panels) * len(fig.methods)
        assert len({j.name for j in jobs}) == len(jobs)
        assert fig.seeds == tuple(range(20)) and fig.title.startswith(f"Fig. {fig.name[3:]}:")
        for job in jobs:
            panel = next(p for p in fig.panels if p.env == job.env)
            assert job.config.total_episodes == panel.episodes and job.seeds == fig.seeds
            assert job.config.env == job.env and job.config.algo == job.algo
            assert job.config.primitive == job.primitive and job.preset.is_file()


def test_panel_budgets_are_the_longest_cell_of_the_panel(shipped):
    for fig in shipped.values():
        for panel in fig.panels:
            cells = [experiment.resolve_config(panel.env, m.algo, primitive=m.primitive).total_episodes
                     for m in fig.methods]
            assert panel.episodes == max(cells), (fig.name, panel.env)


def test_reference_lines_are_the_envs_optimum(shipped):
    for fig in shipped.values():
        for panel in fig.panels:
            assert panel.line == pytest.approx(make(panel.env).optimal_return, abs=1e-4), (fig.name, panel.env)
            assert panel.line_kind == ("best known" if panel.env.startswith("overcooked") else "optimal")


def test_figure_panels_and_methods(shipped):
    fig10 = shipped["fig10"]
    assert [[p.env for p in row] for row in fig10.rows] == [
        ["box-pushing-6x6", "box-pushing-14x14", "overcooked-a", "overcooked-b"],
        [f"warehouse-{s}" for s in "abcde"]]
    assert [m.algo for m in fig10.methods] == ["mac-iac", "mac-cac", "naive-mac-iacc", "mac-iaicc", "mac-ippo",
                                               "mac-mappo"]
    fig13 = shipped["fig13"]
    assert [m.algo for m in fig13.methods] == ["mac-iaicc", "mac-ippo", "mac-mappo", "parallel-mac-dec-ddrqn"]
    assert [m.algo for m in shipped["fig12"].methods] == ["mac-iaicc", "mac-ippo", "mac-mappo", "mac-dec-ddrqn"]
    assert [p.env for p in fig13.panels] == ["overcooked-a", "overcooked-b", "warehouse-a", "warehouse-b"]
    assert {(m.algo, m.primitive) for m in shipped["fig7"].methods} == {
        (a, p) for a in ("mac-dec-q", "mac-cen-q") for p in (False, True)}
    assert {(m.algo, m.primitive) for m in shipped["fig8"].methods} == {
        (a, p) for a in ("mac-iac", "mac-cac") for p in (False, True)}


def test_dec_explore_is_ddrqn_with_decentralized_exploration(shipped):
    fig9 = shipped["fig9"]
    jobs = {(j.env, j.label): j for j in fig9.jobs()}
    explore, default = jobs["warehouse-a", "Dec-Explore"], jobs["warehouse-a", "MacDec-DDRQN"]
    assert explore.algo == default.algo == "mac-dec-ddrqn"
    assert not explore.config.cen_explore and default.config.cen_explore
    assert explore.name == "warehouse-a/dec-explore"


def test_load_figure_by_path_equals_by_name(shipped):
    assert load_figure(experiment.FIGURE_DIR / "fig12.yaml") == shipped["fig12"]


# ---------------------------------------------------------------------------- figure errors
GOOD = {"title": "t", "seeds": 2, "methods": [{"label": "Mac-Dec-Q", "algo": "mac-dec-q"}],
        "rows": [[{"env": "box-pushing-8x8", "episodes": 100, "optimal": 259.69}]]}


def write(tmp_path: Path, data: object, name: str = "figx.yaml") -> Path:
    path = tmp_path / name
    path.write_text(data if isinstance(data, str) else yaml.safe_dump(data))
    return path


def with_method(**changes):
    return {**GOOD, "methods": [{**GOOD["methods"][0], **changes}]}


def with_panel(**changes):
    return {**GOOD, "rows": [[{**GOOD["rows"][0][0], **changes}]]}


def test_a_small_figure_loads(tmp_path):
    fig = load_figure(write(tmp_path, GOOD))
    (job,) = fig.jobs()
    assert fig.name == "figx" and job.config.total_episodes == 100 and job.seeds == (0, 1)
    assert fig.panels[0].title == "box-pushing-8x8" and fig.panels[0].line_kind == "optimal"


@pytest.mark.parametrize("data,match", [
    (with_panel(env="box-pushing-8x9"), r"unknown environment 'box-pushing-8x9'\. Did you mean 'box-pushing-8x8'"),
    (with_method(algo="mac-dec"), r"unknown algorithm 'mac-dec'.*Did you mean"),
    (with_method(algo="mac-dec-q", primitive=True, label="x") | {"rows": [[{"env": "warehouse-a", "episodes": 5}]]},
     r"method 'x' \(mac-dec-q primitive\) has no preset for panel 'warehouse-a'.*add that preset"),
    (with_method(algo="mac-iaicc") | {"rows": [[{"env": "box-pushing-20x20", "episodes": 5}]]},
     r"no preset for panel 'box-pushing-20x20'"),
    ({**GOOD, "seeds": 0}, r"'seeds'.*must be a positive integer, got 0"),
    ({**GOOD, "seeds": "20"}, r"'seeds'.*positive integer"),
    ({**GOOD, "seeds": True}, r"'seeds'.*positive integer"),
    (with_panel(episodes=-5), r"'episodes'.*positive integer, got -5"),
    (with_panel(episodes=1.5), r"'episodes'.*positive integer"),
    ({**GOOD, "seed": 3}, r"unknown key 'seed'\. Did you mean 'seeds'"),
    ({k: v for k, v in GOOD.items() if k != "rows"}, r"has no 'rows'"),
    (with_panel(best_known=1.0), r"'optimal' or 'best_known', not both"),
    (with_panel(optimal="high"), r"'optimal' must be a number"),
    ({**GOOD, "methods": GOOD["methods"] * 2}, r"label 'Mac-Dec-Q' is used twice"),
    (with_method(set={"lrr": 1e-3}), r"method 'Mac-Dec-Q' on 'box-pushing-8x8': unknown config field 'lrr'"),
    (with_method(set={"lr": -1.0}), r"lr must be positive"),
    (with_method(set={"total_episodes": 5}), r"budget is the panel's 'episodes'"),
    ({**GOOD, "rows": [[GOOD["rows"][0][0], GOOD["rows"][0][0]]]}, r"'box-pushing-8x8' has two panels"),
    ({**GOOD, "rows": [[]]}, r"'rows' must be a non-empty list of rows"),
    ({**GOOD, "methods": []}, r"'methods' must be a non-empty list"),
    ("title: [unclosed", r"not valid YAML"),
    ("- a list", r"must hold a mapping"),
])
def test_bad_figure_files_name_the_fix(tmp_path, data, match):
    with pytest.raises(FigureError, match=match):
        load_figure(write(tmp_path, data))


def test_unknown_figure_names(tmp_path):
    with pytest.raises(FigureError, match=r"unknown figure 'fig77'\. Did you mean 'fig7'.*Known: fig7, fig8"):
        load_figure("fig77")
    with pytest.raises(FigureError, match="does not exist"):
        load_figure(tmp_path / "nothing.yaml")


# --------------------------------------------------------------------------------------- CLI
def test_presets_table_lists_envs_and_figures(capsys):
    assert main(["presets"]) == 0
    out = capsys.readouterr().out
    row = next(line for line in out.splitlines() if line.startswith("overcooked-a "))
    assert row.split()[1:] == ["M+P", "M+P", "M", "M", "M+P", "M+P", "M", "M", "M", "M"]
    row = next(line for line in out.splitlines() if line.startswith("warehouse-c "))
    assert row.split()[1:] == ["-"] * 4 + ["M"] * 6
    others = out.split("Other presets (give them with --config):")[1].split("Figures of the paper")[0].split()
    assert others == ["configs/quickstart/mac-cen-q.yaml", "configs/tuned/box-pushing-6x6-mac-cac-batch32.yaml"]
    for i in range(7, 14):
        assert f"\nfig{i} " in out
    assert "Dec-Explore" in out and "warehouse-d (100k)" in out


def test_presets_json(capsys):
    assert main(["presets", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    entries = {(p["env"], p["name"]): p for p in doc["presets"]}
    assert set(EXPECTED) <= set(entries)
    entry = entries["overcooked-a", "mac-cac-primitive"]
    assert entry["algo"] == "mac-cac" and entry["primitive"] and Path(entry["path"]).is_file()
    fig9 = next(f for f in doc["figures"] if f["name"] == "fig9")
    assert {"label": "Dec-Explore", "algo": "mac-dec-ddrqn", "primitive": False,
            "set": {"cen_explore": False}} in fig9["methods"]
    assert fig9["rows"][2][1] == {"env": "warehouse-b", "episodes": 80_000, "title": "warehouse-b",
                                  "line": 803.0, "line_kind": "optimal"}
