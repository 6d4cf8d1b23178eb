"""Layered, validated configuration (ddfg.config)."""

from __future__ import annotations

import copy
import dataclasses

import pytest
import yaml

from ddfg import config as C
from ddfg.config import (
    Config,
    ConfigError,
    config_diff,
    dump,
    from_dict,
    load_config,
    parse_overrides,
)


def write(tmp_path, data: dict, name: str = "cfg.yaml"):
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data))
    return path


# ----------------------------------------------------------------------------- defaults


@pytest.mark.parametrize("cfg", [Config(), None], ids=["dataclass", "default.yaml"])
def test_defaults_are_the_papers_hopp_settings(cfg):
    from_yaml = cfg is None
    cfg = load_config() if from_yaml else cfg
    a, r, e = cfg.algo, cfg.replay, cfg.env
    assert (e.name, e.grid_size, e.n_agents, e.n_prey, e.n_catchers) == ("hopp", 10, 9, 6, 3)
    assert e.penalty == -1.0 and e.time_penalty == 0.0 and e.max_steps == 200
    assert a.name == "ddfg"
    assert a.gamma == 0.98
    assert a.lr_q == 1e-3 and a.lr_graph == 1e-5
    assert a.max_order == 3
    assert cfg.algo.factor_count(9) == 25
    assert (a.epsilon_start, a.epsilon_finish, a.epsilon_anneal_steps) == (1.0, 0.05, 50_000)
    assert a.target_update_episodes == 200
    assert (r.graph_episodes, r.batch_episodes, r.update_every_episodes) == (8, 8, 4)
    if from_yaml:  # algos/ddfg.yaml: DCG's replay of 500 episodes, 2 steps per new episode;
        # evaluation on 84 uniform factors (experiments/log.md §18)
        assert (r.q_episodes, r.updates_per_round) == (500, 8)
        assert cfg.eval.factor_fraction == 1.0
    else:  # the common replay (default.yaml's), the paper's 5000 episodes
        assert (r.q_episodes, r.updates_per_round) == (5000, 4)
        assert cfg.eval.factor_fraction is None
    assert a.qtot_scaling == "mean" and a.graph_policy == "random"  # until learned matches
    # CP rank 2, the paper's plain MSE, the action bias early (experiments/log.md §11-§13)
    assert (a.cp_rank, a.td_over_weight, a.td_over_weight_finish) == (2, 1.0, None)
    bias = (a.explore_bias_std, a.explore_bias_anneal_start, a.explore_bias_anneal_steps)
    assert bias == (3.0, 100_000, 100_000)


def test_default_yaml_agrees_with_dataclasses():
    """default.yaml and algos/ddfg.yaml say what the dataclasses say, but for the common
    section DDFG's layer sets for its family (its replay, as DCG's layer does)."""
    want = Config().to_dict()
    want["replay"].update(C._layer("algos", "ddfg")["replay"])
    want["eval"].update(C._layer("algos", "ddfg")["eval"])
    assert set(C._layer("algos", "ddfg")) == {"algo", "replay", "eval"}
    assert load_config().to_dict() == want


def test_n_factors_explicit_and_derived():
    cfg = load_config(overrides=["algo.n_factors=7"])
    assert cfg.algo.factor_count(9) == 7
    cfg = load_config(overrides=["algo.max_order=2", "algo.factor_fraction=0.5"])
    assert cfg.algo.factor_count(9) == 18  # floor(C(9, 2) * 0.5)
    tiny = load_config(overrides=["algo.factor_fraction=0.01"])
    assert tiny.algo.factor_count(3) == 1  # at least 1


# ----------------------------------------------------------------------------- layering


def test_env_layer_pp():
    cfg = load_config(overrides=["env.name=pp"])
    assert cfg.env.n_catchers == 2
    assert (cfg.env.n_agents, cfg.env.n_prey) == (8, 8)
    assert cfg.env.capture_neighbourhood == 4 and cfg.env.catch_neighbourhood == 4
    assert cfg.algo.gamma == 0.98  # untouched keys keep the defaults


def test_env_named_in_file_selects_its_layer_and_file_wins(tmp_path):
    path = write(tmp_path, {"env": {"name": "pp", "n_catchers": 3}, "run": {"seed": 5}})
    cfg = load_config(path)
    assert cfg.env.name == "pp" and cfg.env.n_agents == 8  # pp layer applied
    assert cfg.env.n_catchers == 3  # file over env layer
    assert cfg.run.seed == 5


def test_overrides_win_over_file(tmp_path):
    path = write(tmp_path, {"env": {"name": "pp", "n_catchers": 3}, "run": {"seed": 5}})
    cfg = load_config(path, ["env.n_catchers=1", "run.seed=9"])
    assert cfg.env.n_catchers == 1 and cfg.run.seed == 9
    assert cfg.env.n_agents == 8
    cfg = load_config(path, {"run": {"seed": 2}})  # overrides as a nested dict
    assert cfg.run.seed == 2


def test_dump_round_trips():
    cfg = load_config(overrides=["env.name=pp", "run.seed=3", "env.kwargs={a: 1}"])
    assert from_dict(yaml.safe_load(dump(cfg))) == cfg


def test_missing_or_bad_file(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        load_config(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("run: [1, 2\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_config(bad)


# ----------------------------------------------------------------------------- errors


def test_unknown_key_names_it_and_suggests_close_one():
    with pytest.raises(ConfigError) as ei:
        load_config(overrides=["algo.lr_qq=0.001"])
    msg = str(ei.value)
    assert "algo.lr_qq" in msg
    assert "did you mean 'lr_q'" in msg


def test_unknown_key_in_file(tmp_path):
    with pytest.raises(ConfigError, match="replay.batch_episode"):
        load_config(write(tmp_path, {"replay": {"batch_episode": 4}}))


def test_unknown_section():
    with pytest.raises(ConfigError) as ei:
        load_config(overrides=["algoo.lr_q=0.001"])
    msg = str(ei.value)
    assert "section" in msg and "'algoo'" in msg and "did you mean 'algo'" in msg


def test_section_must_be_mapping():
    with pytest.raises(ConfigError, match="'run' must be a mapping"):
        from_dict({"run": 3})


@pytest.mark.parametrize(
    "item,key",
    [
        ("run.seed=abc", "run.seed"),
        ("run.seed=1.5", "run.seed"),
        ("run.seed=true", "run.seed"),
        ("run.progress=3", "run.progress"),
        ("algo.gamma=high", "algo.gamma"),
        ("env.name=null", "env.name"),
        ("env.kwargs=[1, 2]", "env.kwargs"),
    ],
)
def test_wrong_types_name_the_key(item, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        load_config(overrides=[item])


def test_integral_float_for_int_is_accepted():
    assert load_config(overrides=["run.seed=3.0"]).run.seed == 3


def test_scientific_notation_overrides():
    cfg = load_config(overrides=["algo.lr_q=1e-3", "algo.lr_graph=1e-5"])
    assert cfg.algo.lr_q == 1e-3 and cfg.algo.lr_graph == 1e-5


def test_scientific_notation_in_file(tmp_path):
    path = tmp_path / "cfg.yaml"
    path.write_text("algo:\n  lr_q: 1e-3\nrun:\n  total_env_steps: 2e6\n")
    cfg = load_config(path)
    assert cfg.algo.lr_q == 1e-3 and cfg.run.total_env_steps == 2_000_000


@pytest.mark.parametrize(
    "item,key",
    [
        ("env.penalty=1", "env.penalty"),
        ("env.time_penalty=0.5", "env.time_penalty"),
        ("algo.max_order=5", "algo.max_order"),
        ("algo.max_order=0", "algo.max_order"),
        ("env.n_prey=200", "env.n_prey"),
        ("run.num_actors=0", "run.num_actors"),
        ("eval.graph=foo", "eval.graph"),
        ("run.mode=cluster", "run.mode"),
        ("algo.qtot_scaling=max", "algo.qtot_scaling"),
        ("algo.gamma=0", "algo.gamma"),
        ("algo.lr_q=0", "algo.lr_q"),
        ("algo.maxplus_damping=1.0", "algo.maxplus_damping"),
        ("replay.q_episodes=4", "replay.q_episodes"),
        ("env.capture_neighbourhood=6", "env.capture_neighbourhood"),
    ],
)
def test_invalid_values_name_the_key(item, key):
    with pytest.raises(ConfigError) as ei:
        load_config(overrides=[item])
    assert key in str(ei.value)


def test_more_entities_than_cells_message():
    with pytest.raises(ConfigError, match=r"more entities \(9 agents \+ 200 prey\)"):
        load_config(overrides=["env.n_prey=200"])
    # on a bigger grid the same count is fine
    assert load_config(overrides=["env.n_prey=200", "env.grid_size=20"]).env.n_prey == 200


# ----------------------------------------------------------------------------- overrides


def test_parse_overrides_nested_yaml_values():
    out = parse_overrides(
        [
            "env.kwargs={a: 1, b: [x, 2]}",
            "run.seed=4",
            "run.id=",
            "transport.connect=null",
            "algo.name=ddfg",
            "run.progress=false",
            "run.dir=a=b",
        ]
    )
    assert out == {
        "env": {"kwargs": {"a": 1, "b": ["x", 2]}},
        "run": {"seed": 4, "id": None, "progress": False, "dir": "a=b"},
        "transport": {"connect": None},
        "algo": {"name": "ddfg"},
    }


def test_kwargs_override_deep_merges_over_env_layer():
    cfg = load_config(overrides=["env.name=matrix", "env.kwargs={cost: 3.0}"])
    assert cfg.env.kwargs == {"n_actions": 2, "optimum": 5.0, "cost": 3.0, "safe": 0.0}


@pytest.mark.parametrize("bad", ["run.seed", "seed=1", ".seed=1", "run.=1", "run.seed={a: 1"])
def test_parse_overrides_rejects_malformed(bad):
    with pytest.raises(ConfigError):
        parse_overrides([bad])


def test_parse_overrides_conflict():
    with pytest.raises(ConfigError, match="conflicts"):
        parse_overrides(["env.kwargs=1", "env.kwargs.a=2"])


# ----------------------------------------------------------------------------- config_diff


def test_config_diff():
    a = load_config().to_dict()
    b = load_config(overrides=["run.seed=1", "algo.lr_q=0.002", "env.kwargs={a: 1}"]).to_dict()
    assert config_diff(a, b) == ["algo.lr_q", "env.kwargs", "run.seed"]
    assert config_diff(a, a) == []
    c = dict(a)
    c["extra"] = {"k": 1}
    assert config_diff(a, c) == ["extra"]  # a whole new section
    assert config_diff({"run": {"seed": 1}}, {"run": {}}) == ["run.seed"]


def test_config_is_a_dataclass_tree():
    cfg = load_config()
    assert dataclasses.is_dataclass(cfg.run) and dataclasses.is_dataclass(cfg.algo)


def test_a_setting_of_another_family_is_named():
    with pytest.raises(ConfigError, match=r"algo\.mixing_embed belongs to .*qmix.*algo\.name=ddfg"):
        load_config(None, ["algo.mixing_embed=16"])
    with pytest.raises(ConfigError, match=r"algo\.lr_actor belongs to maddpg"):
        load_config(None, ["algo.lr_actor=1e-3"])
    # the default value, as a config.yaml from before families owned their settings holds
    # it, is not "setting" it: it is dropped, and the family's settings have no such field
    cfg = load_config(None, ["algo.mixing_embed=32"])
    assert "mixing_embed" not in C.stored_dict(cfg)["algo"]
    assert not hasattr(cfg.algo, "mixing_embed")
    # a typo is not another family's key
    with pytest.raises(ConfigError, match=r"unknown config key 'algo\.mixing_embd'.*mixing_embed"):
        load_config(None, ["algo.name=qmix", "algo.mixing_embd=16"])


def test_an_unknown_algorithm_lists_the_known_ones():
    # every registered family is named
    with pytest.raises(ConfigError, match=r"algo\.name='nope'.*known: ") as e:
        load_config(None, ["algo.name=nope"])
    for name in (
        "ddfg",
        "vdn",
        "qmix",
        "cw_qmix",
        "ow_qmix",
        "qtran",
        "qplex",
        "dcg",
        "sopcg",
        "casec",
        "maddpg",
    ):
        assert name in str(e.value)


def test_every_registered_algorithm_has_its_yaml_and_builds():
    from ddfg.algos import build, known
    from ddfg.config import CONFIG_DIR
    from ddfg.envs.registry import env_spec

    names = known()
    assert {
        "ddfg",
        "vdn",
        "qmix",
        "cw_qmix",
        "ow_qmix",
        "qtran",
        "qplex",
        "dcg",
        "sopcg",
        "casec",
        "maddpg",
    } <= set(names)
    small = ["env.grid_size=5", "env.n_agents=3", "env.n_prey=2"]
    for name in names:
        assert (CONFIG_DIR / "algos" / f"{name}.yaml").exists(), name
        cfg = load_config(None, [f"algo.name={name}", *small])
        assert cfg.algo.name == name
        assert build(cfg, env_spec(cfg)).make_policy() is not None


def test_the_password_never_reaches_run_files_and_may_come_from_the_environment(monkeypatch):
    from ddfg.config import PASSWORD_ENV, dump, stored_dict

    cfg = load_config(None, ["transport.user=ddfg", "transport.password=s3cret"])
    assert cfg.transport.password == "s3cret"
    assert "s3cret" not in dump(cfg) and stored_dict(cfg)["transport"]["password"] is None
    monkeypatch.setenv(PASSWORD_ENV, "from-env")
    assert load_config(None, []).transport.password == "from-env"
    assert load_config(None, ["transport.password=given"]).transport.password == "given"


def test_a_stored_config_that_predates_a_setting_resumes_as_it_ran(tmp_path):
    """A run made before the CP rank and the action bias were settings (no algo.cp_rank,
    algo.explore_bias_* in its config.yaml) resumes at rank 1 without a bias, as it ran, not
    at today's defaults (rank 2, the bias early); one made before the optimistic loss keeps
    the plain MSE, one made before the anneal its constant weight; a family that does not
    read the key is left alone."""
    from launch.local import prepare_run

    stored = C.Config().to_dict()
    for k in ("td_over_weight", "td_over_weight_finish", "td_over_anneal_start", "cp_rank"):
        del stored["algo"][k]
    del stored["algo"]["td_over_anneal_steps"]
    for k in ("explore_bias_std", "explore_bias_anneal_start", "explore_bias_anneal_steps"):
        del stored["algo"][k]
    del stored["eval"]["factor_fraction"]
    run = tmp_path / "old"
    run.mkdir()
    stored["run"]["dir"] = str(run)
    (run / "config.yaml").write_text(yaml.safe_dump(stored))
    base = C.Config()
    base.run.dir = str(run)
    cfg = prepare_run(base, resume=True)
    assert cfg.algo.td_over_weight == 1.0 and cfg.algo.td_over_weight_finish is None
    assert cfg.algo.cp_rank == 1 and cfg.algo.explore_bias_std == 0.0
    assert cfg.eval.factor_fraction is None  # evaluated as it was: on training's M
    assert C.Config().algo.cp_rank == 2 and C.Config().algo.explore_bias_std == 3.0
    constant = C.with_defaults({"algo": {"td_over_weight": 0.1}})["algo"]
    assert constant["td_over_weight"] == 0.1 and constant["td_over_weight_finish"] is None
    assert "td_over_weight" not in C.with_defaults({"algo": {"name": "vdn"}})["algo"]
    # a new run takes today's defaults
    assert C.with_defaults(C.Config().to_dict()) == C.Config().to_dict()


def test_an_env_owns_its_settings():
    from ddfg.envs.hopp import HOPPRules

    cfg = load_config()
    assert type(cfg.env).__name__ == "HOPPSettings"
    # HO-PP's rules are spelled once: the config's env keys are their fields + the common ones
    common = {f.name for f in dataclasses.fields(C.EnvConfig)}
    rules = {f.name for f in dataclasses.fields(HOPPRules)}
    assert set(C.stored_dict(cfg)["env"]) == common | rules
    assert "grid_size" not in C.stored_dict(load_config(None, ["env.name=matrix"]))["env"]
    with pytest.raises(ConfigError, match=r"env\.grid_size belongs to hopp, pp; env\.name=matrix"):
        load_config(None, ["env.name=matrix", "env.grid_size=5"])
    with pytest.raises(ConfigError, match=r"env\.name='nope' is not a known environment"):
        load_config(None, ["env.name=nope"])
    with pytest.raises(ConfigError, match=r"env\.obs_radius must be >= 0, got -1"):
        load_config(None, ["env.obs_radius=-1"])
    with pytest.raises(ConfigError, match=r"env\.invalid_action='skip' is not one of"):
        load_config(None, ["env.invalid_action=skip"])
    # a config.yaml from before envs owned their settings (every env's keys) resumes as is
    old = cfg.to_dict()
    old["env"]["factory"] = None
    assert C.with_defaults(old) == cfg.to_dict()


# ----------------------------------------------------------------------------- removed settings


def test_every_shipped_recipe_loads_and_the_learned_graph_is_its_documented_arm():
    recipes = sorted((C.CONFIG_DIR / "recipes").glob("*.yaml"))
    assert {p.stem for p in recipes} >= {"codes-rules", "paper-code", "learned-graph"}
    for path in recipes:
        load_config(path)
    a = load_config(C.CONFIG_DIR / "recipes" / "learned-graph.yaml")
    assert (a.algo.n_factors, a.algo.graph_draws, a.algo.graph_policy) == (6, "distinct", "learned")
    assert (a.algo.lr_graph, a.algo.graph_advantage) == (0.0001, "marginal")
    assert a.env.state_positions is True


REMOVED = (
    r"removed after 8ef0dda \(an experiment variant; see experiments/log.md, Removed variants\)"
)


@pytest.mark.parametrize(
    "algo, named",
    [
        ({"graph_team_draws": 4}, "key algo.graph_team_draws"),
        ({"graph_baseline": "order"}, "key algo.graph_baseline"),
        ({"graph_entropy_target": 1.5}, "key algo.graph_entropy_target"),
        ({"lr_graph_pair": None}, "key algo.lr_graph_pair"),
        ({"graph_advantage": "team"}, "value algo.graph_advantage='team'"),
        ({"graph_advantage": "interaction"}, "value algo.graph_advantage='interaction'"),
        ({"graph_draws": "chained"}, "value algo.graph_draws='chained'"),
        ({"maxplus_variant": "paper_code_acting"}, "value algo.maxplus_variant='paper_code_"),
    ],
)
def test_a_yaml_file_naming_a_removed_setting_gets_one_error_naming_it(tmp_path, algo, named):
    path = write(tmp_path, {"algo": algo})
    with pytest.raises(ConfigError, match=f"^config {named}.* was {REMOVED}$"):
        load_config(path)
    key, value = next(iter(algo.items()))
    with pytest.raises(ConfigError, match=REMOVED):
        load_config(None, [f"algo.{key}={'null' if value is None else value}"])


def test_a_stored_checkpoint_config_naming_a_removed_setting_gets_one_error(tmp_path):
    """A stored config holds every key of its day: at the old default (the behaviour that
    remains) a removed key is dropped, so old runs resume and load; at another value, or
    with a removed value of a kept key, the checkpoint is refused, naming them."""
    from learner import checkpoint as ckpt

    old = C.Config().to_dict()
    old["algo"].update(
        graph_team_draws=4, graph_team_prior="policy", graph_baseline="batch", lr_graph_pair=None
    )
    old["algo"].update(graph_entropy_target=None, graph_entropy_lr=0.05)
    assert C.with_defaults(old) == C.Config().to_dict()
    assert from_dict(C.with_defaults(old)) == C.Config()
    bad = copy.deepcopy(old)
    bad["algo"].update(graph_team_draws=8, graph_draws="chained")
    with pytest.raises(ConfigError) as e:
        C.with_defaults(bad)
    assert str(e.value) == (
        "config key algo.graph_team_draws, value algo.graph_draws='chained' were removed "
        "after 8ef0dda (an experiment variant; see experiments/log.md, Removed variants)"
    )
    path = tmp_path / "latest.pt"
    ckpt.save_atomic({"format": "ddfg-checkpoint-1", "config": bad}, path)
    with pytest.raises(ConfigError, match=REMOVED):
        ckpt.load_algo(path)
