"""Layered, validated configuration.

YAML layers merge as default <- envs/<env.name> <- algos/<algo.name> <- file <- key=value
overrides, then become typed dataclasses. Unknown keys and bad values raise ``ConfigError``
naming the key, so a typo never silently falls back to a default.
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import os
import re
import time
import types
import typing
from dataclasses import dataclass, field
from importlib.resources import files
from pathlib import Path
from typing import Any, Literal

import yaml

from ddfg.settings import (  # noqa: F401  (re-exported: ``C.Config``, ``C.ConfigError``, ...)
    PASSWORD_ENV,
    AlgoConfig,
    CheckpointConfig,
    ConfigError,
    EnvConfig,
    EvalConfig,
    LearnerConfig,
    LoggingConfig,
    MetricsConfig,
    ReplayConfig,
    RunConfig,
    Settings,
    TransportConfig,
)

# The shipped YAML layers: package data, found in an installed package as in a checkout
# (deploy/configs is a link to it, for the paths the docs and compose files name).
CONFIG_DIR = Path(str(files("ddfg") / "configs"))


@dataclass
class Config:
    run: RunConfig = field(default_factory=RunConfig)
    env: EnvConfig = field(default_factory=lambda: default_settings("env"))
    algo: AlgoConfig = field(default_factory=lambda: default_settings("algo"))
    replay: ReplayConfig = field(default_factory=ReplayConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    transport: TransportConfig = field(default_factory=TransportConfig)
    metrics: MetricsConfig = field(default_factory=MetricsConfig)
    logging: LoggingConfig = field(default_factory=LoggingConfig)
    checkpoint: CheckpointConfig = field(default_factory=CheckpointConfig)
    learner: LearnerConfig = field(default_factory=LearnerConfig)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def _registry(section: str):
    """(settings class of a name, the known names) of an owned section."""
    if section == "algo":
        from ddfg import algos  # lazy: the registry imports torch

        return (lambda name: algos.get(name).settings), algos.known
    from ddfg.envs import registry

    return registry.env_settings, registry.known_envs


def settings_class(section: str, name: str) -> type[Settings]:
    """The settings class of ``<section>.name=name`` (``ConfigError`` listing the known)."""
    get, known = _registry(section)
    try:
        return get(name)
    except ValueError:
        what = "algorithm" if section == "algo" else "environment"
        raise ConfigError(
            f"config key {section}.name={name!r} is not a known {what} "
            f"(known: {', '.join(known())})"
        ) from None


def default_settings(section: str) -> Settings:
    """default.yaml's choice for an owned section with its settings' defaults."""
    name = str(_read_yaml(CONFIG_DIR / "default.yaml").get(section, {}).get("name"))
    return settings_class(section, name)(name=name)


def _field_names(cls) -> set[str]:
    return {f.name for f in dataclasses.fields(cls)}


def _owners(section: str, key: str) -> list[str]:
    """The names whose settings in ``section`` have ``key``."""
    _, known = _registry(section)
    return [n for n in known() if key in _field_names(settings_class(section, n))]


def _owner_default(section: str, key: str) -> Any:
    owner = settings_class(section, _owners(section, key)[0])
    f = {f.name: f for f in dataclasses.fields(owner)}[key]
    return f.default_factory() if f.default is dataclasses.MISSING else f.default


# --- loading ---------------------------------------------------------------------------------

OWNED = ("env", "algo")  # sections whose settings class their name picks


def _read_yaml(path: Path) -> dict:
    try:
        with open(path) as f:
            data = yaml.safe_load(f)
    except FileNotFoundError:
        raise ConfigError(f"config file not found: {path}") from None
    except yaml.YAMLError as e:
        raise ConfigError(f"config file {path} is not valid YAML: {e}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"config file {path} must hold a mapping of sections")
    return data


def _merge(base: dict, extra: dict) -> dict:
    out = copy.deepcopy(base)
    for k, v in extra.items():
        # env.kwargs is a free-form dict: deep-merge; sections too.
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def parse_overrides(items: list[str]) -> dict:
    """``["algo.lr_q=1e-3", "env.kwargs={a: 1}"]`` -> nested dict (values parsed as YAML)."""
    out: dict = {}
    for item in items:
        if "=" not in item:
            raise ConfigError(f"override {item!r} is not key=value")
        key, raw = item.split("=", 1)
        parts = key.strip().split(".")
        if len(parts) < 2 or not all(parts):
            raise ConfigError(f"override key {key!r} must be section.key (e.g. run.seed=1)")
        try:
            value = yaml.safe_load(raw) if raw != "" else None
        except yaml.YAMLError as e:
            raise ConfigError(f"override {key}: value {raw!r} is not valid YAML: {e}") from None
        node = out
        for p in parts[:-1]:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise ConfigError(f"override {key!r} conflicts with another override")
        node[parts[-1]] = value
    return out


def _layer(kind: str, name: str) -> dict:
    path = CONFIG_DIR / kind / f"{name}.yaml"
    return _read_yaml(path) if path.exists() else {}


def load_config(
    file: str | Path | None = None, overrides: list[str] | dict | None = None
) -> Config:
    """Merge the layers and validate them into a ``Config``."""
    user = _read_yaml(Path(file)) if file else {}
    over = parse_overrides(overrides) if isinstance(overrides, list) else (overrides or {})
    top = _merge(_merge(_read_yaml(CONFIG_DIR / "default.yaml"), user), over)
    env_name = str(top.get("env", {}).get("name", "hopp"))
    algo_name = str(top.get("algo", {}).get("name", "ddfg"))
    merged = _read_yaml(CONFIG_DIR / "default.yaml")
    for layer in (_layer("envs", env_name), _layer("algos", algo_name)):
        merged = _merge(merged, layer)
    for layer in (user, over):
        merged = _merge(merged, layer)
    return from_dict(merged)


def from_dict(data: dict) -> Config:
    """Typed, validated ``Config`` from a nested dict (as written to config.yaml)."""
    if not isinstance(data, dict):
        raise ConfigError("config must be a mapping of sections")
    refuse_removed(data)
    sections = {}
    fields = {f.name: f for f in dataclasses.fields(Config)}
    for sec, value in data.items():
        if sec not in fields:
            raise ConfigError(_unknown(sec, list(fields), "section"))
        if not isinstance(value, dict):
            raise ConfigError(f"config section {sec!r} must be a mapping, got {value!r}")
        if sec in OWNED:
            value = {"name": default_settings(sec).name, **value}
            cls = settings_class(sec, str(value["name"]))
            value = _own_keys(sec, cls, value)
        else:
            cls = fields[sec].default_factory
        sections[sec] = _build_section(sec, cls, value)
    cfg = Config(**sections)
    if cfg.transport.password is None and os.environ.get(PASSWORD_ENV):
        cfg.transport.password = os.environ[PASSWORD_ENV]  # kept out of files and argv
    validate(cfg)
    return cfg


def _own_keys(section: str, cls: type[Settings], values: dict) -> dict:
    """``values`` without the keys of other algorithms (envs) that stand at their default
    (as a config.yaml from before they owned their settings holds them); ``ConfigError``
    naming the owners for one set to anything else."""
    mine = _field_names(cls)
    out = {}
    for k, v in values.items():
        owners = [] if k in mine else _owners(section, k)
        if not owners:
            out[k] = v  # ours, or unknown: _build_section names it
        elif v != _owner_default(section, k):
            raise ConfigError(
                f"config key {section}.{k} belongs to {', '.join(owners)}; "
                f"{section}.name={values.get('name')} does not use it"
            )
    return out


def _unknown(key: str, known: list[str], what: str = "key") -> str:
    close = difflib.get_close_matches(key.split(".")[-1], known, n=1)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    return f"unknown config {what} {key!r}{hint} (known: {', '.join(sorted(known))})"


def _build_section(sec: str, cls: Any, values: dict) -> Any:
    hints = typing.get_type_hints(cls)
    known = [f.name for f in dataclasses.fields(cls)]
    kwargs = {}
    for k, v in values.items():
        if k not in hints:
            raise ConfigError(_unknown(f"{sec}.{k}", known))
        kwargs[k] = _coerce(f"{sec}.{k}", hints[k], v)
    return cls(**kwargs)


def _coerce(key: str, tp: Any, v: Any) -> Any:
    optional = False
    if isinstance(tp, types.UnionType) or typing.get_origin(tp) is typing.Union:
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        optional = len(args) < len(typing.get_args(tp))
        tp = args[0]
    if v is None:
        if optional:
            return None
        raise ConfigError(f"config key {key} must not be null")
    origin = typing.get_origin(tp) or tp
    if origin is Literal:
        if v in typing.get_args(tp) and type(v) in {type(c) for c in typing.get_args(tp)}:
            return v
        raise ConfigError(f"config key {key}={v!r} is not one of {list(typing.get_args(tp))}")
    if origin in (int, float) and isinstance(v, str):
        # YAML 1.1 reads 1e-3 (no decimal point) as a string
        try:
            v = float(v)
        except ValueError:
            pass
    if origin is bool:
        if isinstance(v, bool):
            return v
    elif origin is int:
        if isinstance(v, int) and not isinstance(v, bool):
            return v
        if isinstance(v, float) and v.is_integer():
            return int(v)
    elif origin is float:
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            return float(v)
    elif origin is str:
        if isinstance(v, str):
            return v
    elif origin is dict:
        if isinstance(v, dict):
            return v
    raise ConfigError(f"config key {key} must be {getattr(origin, '__name__', origin)}, got {v!r}")


def validate(cfg: Config) -> None:
    """Value checks that name the key; called by every loader."""
    for sec in OWNED:
        section, cls = getattr(cfg, sec), settings_class(sec, getattr(cfg, sec).name)
        if type(section) is not cls:
            raise ConfigError(
                f"config section {sec} is a {type(section).__name__}, but {sec}.name="
                f"{section.name!r} reads {cls.__name__}"
            )
    for sec in dataclasses.fields(cfg):
        section = getattr(cfg, sec.name)
        for name, tp in typing.get_type_hints(type(section)).items():
            if typing.get_origin(tp) is Literal:
                _coerce(f"{sec.name}.{name}", tp, getattr(section, name))

    def check(ok: bool, key: str, why: str) -> None:
        if not ok:
            sec, name = key.split(".")
            raise ConfigError(f"config key {key}={getattr(getattr(cfg, sec), name)!r}: {why}")

    r, rp = cfg.run, cfg.replay
    check(r.num_actors >= 1, "run.num_actors", "needs at least 1 actor")
    check(r.envs_per_actor >= 1, "run.envs_per_actor", "must be >= 1")
    check(r.total_env_steps >= 1, "run.total_env_steps", "must be >= 1")
    check(r.torch_threads >= 1, "run.torch_threads", "must be >= 1")
    check(r.learner_restarts >= 0, "run.learner_restarts", "must be >= 0")
    for name, amount in r.actor_resources.items():
        check(
            isinstance(name, str)
            and name not in ("CPU", "GPU", "memory", "object_store_memory")
            and isinstance(amount, (int, float))
            and not isinstance(amount, bool)
            and amount > 0,
            "run.actor_resources",
            f"must map custom resource names to amounts > 0 (CPU comes with each actor), "
            f"got {name!r}: {amount!r}",
        )
    check(cfg.replay.warmup_episodes >= 0, "replay.warmup_episodes", "must be >= 0")
    cfg.env.validate()
    cfg.algo.validate()
    check(rp.q_episodes >= rp.batch_episodes, "replay.q_episodes", "must be >= batch_episodes")
    check(rp.graph_episodes >= 1, "replay.graph_episodes", "must be >= 1")
    check(rp.batch_episodes >= 1, "replay.batch_episodes", "must be >= 1")
    check(rp.update_every_episodes >= 1, "replay.update_every_episodes", "must be >= 1")
    check(rp.updates_per_round >= 1, "replay.updates_per_round", "must be >= 1")
    check(cfg.eval.episodes >= 1, "eval.episodes", "must be >= 1")
    check(cfg.eval.every_env_steps >= 1, "eval.every_env_steps", "must be >= 1")
    dev = cfg.learner.device
    ok = re.fullmatch(r"cpu|cuda(:\d+)?", dev) is not None
    check(ok, "learner.device", "must be cpu | cuda | cuda:N")
    if dev != "cpu":
        from ddfg import algos  # lazy: the registry imports torch

        devices = algos.get(cfg.algo.name).devices
        ok = dev.split(":")[0] in devices
        check(ok, "learner.device", f"algo.name={cfg.algo.name} trains on {' | '.join(devices)}")
    if cfg.algo.explore_bias_std > 0:
        from ddfg import algos  # lazy: the registry imports torch

        ok = algos.get(cfg.algo.name).supports_action_bias
        check(ok, "algo.explore_bias_std", f"algo.name={cfg.algo.name} does not support it")
    # most_probable / mode pick sets of the with-replacement law, which distinct draws lack
    draws = getattr(cfg.algo, "graph_draws", "replacement")
    check(
        draws == "replacement" or cfg.eval.graph not in ("most_probable", "mode"),
        "eval.graph",
        f"scores the with-replacement draws; with algo.graph_draws='{draws}' use sample or topk",
    )
    ff = cfg.eval.factor_fraction
    if ff is not None:
        check(ff > 0, "eval.factor_fraction", "must be > 0 or null")
        # a family without DDFG's sampled graph never reads it: a key set for nothing
        check(hasattr(cfg.algo, "factor_count"), "eval.factor_fraction", "only ddfg reads it")
        scaling = cfg.algo.qtot_scaling
        check(
            cfg.algo.graph_policy != "random" or scaling == "mean",
            "eval.factor_fraction",
            "needs algo.qtot_scaling=mean (a sum over more factors outweighs the identity "
            "factors); null keeps training's M",
        )


def finalize(cfg: Config) -> Config:
    """Fill the derived run fields (id, dir) once, before anything is written."""
    cfg = copy.deepcopy(cfg)
    if cfg.run.id is None:
        stamp = time.strftime("%Y%m%d-%H%M%S")
        cfg.run.id = f"{cfg.algo.name}-{cfg.env.name}-s{cfg.run.seed}-{stamp}"
    if cfg.run.dir is None:
        cfg.run.dir = str(Path("runs") / cfg.run.id)
    return cfg


def stored_dict(cfg: Config) -> dict:
    """The config as run directories keep it (config.yaml, checkpoints): without the
    Zenoh password, which ``transport.password`` or ``DDFG_TRANSPORT_PASSWORD`` gives each
    start anew (a resumed run takes it from there too)."""
    d = cfg.to_dict()
    d["transport"]["password"] = None
    return d


def dump(cfg: Config) -> str:
    return yaml.safe_dump(stored_dict(cfg), sort_keys=False)


# Keys a resumed run may change without being "another config".
RESUMABLE_KEYS = {
    "run.total_env_steps",
    "run.progress",
    "run.mode",
    "run.num_actors",
    "run.envs_per_actor",
    "run.torch_threads",
    "run.stagger_episodes",
    "run.learner_restarts",
    "run.actor_resources",
    "checkpoint.every_s",
    "eval.every_env_steps",
    "eval.episodes",
    "eval.graph",
    "eval.background",
    "metrics.port",
    "transport.listen",
    "transport.connect",
    "transport.user",
    "transport.password",
    "transport.dictionary_file",
    "transport.tls",
    "transport.connect_deadline_s",
    "checkpoint.keep_q_buffer",
    "logging.tensorboard",
    "replay.persist",
}


# Settings whose default is not the behaviour from before they existed: a stored config
# that lacks one predates it, and ran with the value here.
PREDATING: dict[str, dict[str, Any]] = {
    "algo": {
        "td_over_weight": 1.0,  # before the optimistic loss: the plain MSE
        "td_over_weight_finish": None,  # before the anneal: a constant weight
        "td_over_anneal_start": 0,
        "td_over_anneal_steps": 0,
        "cp_rank": 1,  # before the rank setting: rank 1
        "explore_bias_std": 0.0,  # before the action bias: off
        "explore_bias_anneal_start": 0,
        "explore_bias_anneal_steps": 0,
    },
}


# Settings and values that left the library (experiment variants no shipped config used):
# a config or checkpoint that names one gets one ConfigError naming it and the commit that
# last had it. REMOVED_KEYS holds each key's default then, the behaviour that remains: a
# stored config (config.yaml, a checkpoint's, which hold every key) that has it at that
# value ran as runs do now, and ``with_defaults`` drops it.
REMOVED_AFTER = "8ef0dda"
REMOVED_KEYS: dict[str, Any] = {
    "algo.graph_team_draws": 4,
    "algo.graph_team_prior": "policy",
    "algo.graph_baseline": "batch",
    "algo.graph_entropy_target": None,
    "algo.graph_entropy_lr": 0.05,
    "algo.lr_graph_pair": None,
    "algo.hyper_condition": "state",
}
REMOVED_VALUES: dict[str, tuple] = {
    "algo.graph_advantage": ("interaction", "team"),
    "algo.graph_draws": ("chained",),
    "algo.maxplus_variant": ("paper_code_acting",),
}


def refuse_removed(data: dict, *, stored: bool = False) -> None:
    """``ConfigError`` naming every removed key (``REMOVED_KEYS``) and value
    (``REMOVED_VALUES``) in a config dict; ``stored``: a removed key at its old default is
    no error (``with_defaults`` drops it)."""
    found = []
    for dotted in (*REMOVED_KEYS, *REMOVED_VALUES):
        sec, key = dotted.split(".")
        section = data.get(sec)
        if not isinstance(section, dict) or key not in section:
            continue
        v = section[key]
        if dotted in REMOVED_VALUES:
            if isinstance(v, str) and v in REMOVED_VALUES[dotted]:
                found.append(f"value {dotted}={v!r}")
        elif not stored or v != REMOVED_KEYS[dotted]:
            found.append(f"key {dotted}")
    if found:
        raise ConfigError(
            f"config {', '.join(found)} {'was' if len(found) == 1 else 'were'} removed after "
            f"{REMOVED_AFTER} (an experiment variant; see experiments/log.md, Removed variants)"
        )


def with_defaults(stored: dict) -> dict:
    """A stored config (config.yaml, a checkpoint's) as its run ran: the keys it predates
    filled in with the behaviour from before the key (``PREDATING``), else the default (a
    setting added at its default is the old behaviour), and the settings of other
    algorithms and envs that configs from before they owned their settings carry dropped.
    A removed setting (``REMOVED_KEYS``, ``REMOVED_VALUES``) other than at the behaviour
    that remains is a ``ConfigError``."""
    refuse_removed(stored, stored=True)
    filled = copy.deepcopy(stored)
    classes = {}
    for sec in OWNED:
        name = str((filled.get(sec) or {}).get("name", default_settings(sec).name))
        classes[sec] = settings_class(sec, name)(name=name)
    for sec, keys in PREDATING.items():
        section = filled.setdefault(sec, {})
        if not isinstance(section, dict):
            continue
        for k, v in keys.items():
            if sec not in OWNED or k in _field_names(classes[sec]):  # only where it is read
                section.setdefault(k, v)
    for sec, obj in classes.items():
        if isinstance(filled.get(sec), dict):
            filled[sec] = {k: v for k, v in filled[sec].items() if k in _field_names(obj)}
    return _merge(Config(**classes).to_dict(), filled)


def config_diff(a: dict, b: dict, prefix: str = "") -> list[str]:
    """Dotted keys whose values differ between two config dicts."""
    out = []
    for k in sorted(set(a) | set(b)):
        key = f"{prefix}{k}"
        va, vb = a.get(k), b.get(k)
        if isinstance(va, dict) and isinstance(vb, dict) and prefix == "":
            out += config_diff(va, vb, f"{key}.")
        elif va != vb:
            out.append(key)
    return out
