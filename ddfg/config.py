"""Layered, validated configuration.

YAML layers merge as default <- envs/<env.name> <- algos/<algo.name> <- file <- key=value
overrides, then become typed dataclasses. Unknown keys and bad values raise ``ConfigError``
naming the key, so a typo never silently falls back to a default.
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import math
import os
import time
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

CONFIG_DIR = Path(__file__).resolve().parent.parent / "deploy" / "configs"
PASSWORD_ENV = "DDFG_TRANSPORT_PASSWORD"


class ConfigError(ValueError):
    """A configuration key or value is wrong; the message names it."""


@dataclass
class RunConfig:
    mode: str = "processes"
    """local (one process) | processes (learner + actors over Zenoh) | ray."""
    dir: str | None = None
    """Run directory; default runs/<run.id>."""
    id: str | None = None
    """Run id, also the Zenoh key prefix; generated when null."""
    seed: int = 0
    total_env_steps: int = 2_000_000
    num_actors: int = 2
    envs_per_actor: int = 16
    torch_threads: int = 1
    progress: bool = True
    learner_restarts: int = 3
    """processes mode: how often a learner killed by a signal is restarted from its
    checkpoint (with backoff) before the run gives up; 0: never."""
    stagger_episodes: bool = True
    """Cut each actor env's first episode at a different length (a bootstrapped time-limit
    truncation), so episodes end spread over time instead of envs_per_actor at once."""


@dataclass
class EnvConfig:
    name: str = "hopp"
    grid_size: int = 10
    n_agents: int = 9
    n_prey: int = 6
    n_catchers: int = 3
    penalty: float = -1.0
    time_penalty: float = 0.0
    max_steps: int = 200
    obs_radius: int = 2
    capture_neighbourhood: int = 8
    catch_neighbourhood: int = 8
    mask_occupied: bool = True
    """HO-PP/PP: a move into an occupied cell is masked; false: only moves into walls are
    (an occupied target makes the move fail, as in the paper's code)."""
    factory: str | None = None
    """For env.name=pettingzoo: "package.module:function" returning a ParallelEnv."""
    kwargs: dict = field(default_factory=dict)


@dataclass
class AlgoConfig:
    name: str = "ddfg"
    graph_policy: str = "random"
    """learned | random | full (every pair, DCG) | none (identity factors only, VDN)."""
    max_order: int = 3
    n_factors: int | None = None
    """Sampled factors M; null means floor(C(N, Dmax) * factor_fraction)."""
    factor_fraction: float = 0.3
    cp_rank: int = 1
    hidden_dim: int = 64
    qtot_scaling: str = "mean"
    maxplus_iterations: int = 4
    maxplus_damping: float = 0.0
    maxplus_variant: str = "exact"
    """exact: our max-plus (variable messages first, masked, anytime from the utilities) |
    paper_code: the released code's (factor messages first over all partner actions, anytime
    from iteration 1; ddfg only, torch: the learner is ~6x slower) | paper_code_acting: that
    variant where actors and evaluation choose actions, ours in the learner's targets."""
    hyper_condition: str = "state"
    hyper_hidden: int = 64
    graph_embed: int = 32
    agent_id: bool = True
    last_action: bool = True
    rnn_encoder: str = "fc"
    """The agent network before the GRU: fc (Linear + ReLU) | fc2_ln (twice Linear + ReLU +
    LayerNorm, the paper's code)."""
    orthogonal_init: bool = False
    """Orthogonal init of the agent network's weights (the paper's code)."""
    act_on_raw_hidden: bool = False
    """Actors act on the raw GRU state while training uses the LayerNorm'd one (a mismatch
    in the paper's code, a setting to reproduce it)."""
    gamma: float = 0.98
    lr_q: float = 1e-3
    lr_v: float = 5e-4
    lr_graph: float = 1e-5
    graph_init_gain: float = 0.0
    """Learned graph policy: its logit layer's default init times this; 0 = exactly uniform
    at the start (the paper's code: 0.01, near-uniform and state-dependent)."""
    graph_train_start: int = 0
    """Env steps before the graph policy's first update (the paper's code never trains it
    on HO-PP: a start beyond the budget does the same)."""
    adam_eps: float = 1e-5
    grad_clip_q: float = 10.0
    grad_clip_graph: float = 0.5
    gae_lambda: float = 0.97
    ppo_clip: float = 0.2
    ppo_epochs: int = 10
    entropy_coef: float = 0.01
    epsilon_start: float = 1.0
    epsilon_finish: float = 0.05
    epsilon_anneal_steps: int = 50_000
    target_update_episodes: int = 200
    reward_normalisation: bool = True
    reward_norm_mode: str = "running_scale"
    """With reward_normalisation: running_scale divides by the std of every reward seen
    since the start (a scale keeps the optimum); replay_standardise uses (r - mean) / std
    over the steps now in the Q replay, recomputed at every sample (the paper's code)."""
    time_limit_terminal: bool = False
    """Count an episode cut by the env's step limit as terminal in the TD targets (the
    paper's code); false: bootstrap through the truncation."""
    cp_root: bool = True
    """Signed k-th root on each CP slot of an order-k head (payoffs on the utilities'
    scale from the start); false: raw rank-1 products (the code behind the paper's curves)."""
    v_shared_rnn: bool = False
    """V heads read the agent RNN states undetached, and Q + V losses step one optimiser
    under one clip (grad_clip_q): V's TD gradients shape the shared features (the code
    behind the paper's curves). false: V trains on detached states, its own optimiser."""
    td_over_weight: float = 0.1
    """Weight of the squared TD error where Q_tot lies above its target (1: plain MSE, the
    paper's loss). Below 1 the Q loss is optimistic, as in hysteretic Q-learning: the
    failures of a miscoordinated joint action pull its value down slower than its successes
    lift it, so Q_tot fits an upper expectile of the returns (tau = 1 / (1 + w); 0.1: about
    the 0.91-expectile). What takes DDFG off HO-PP's p = -1 plateau (docs/fidelity.md)."""
    td_over_weight_finish: float | None = 1.0
    """Anneal td_over_weight linearly to this value (null: keep it constant) over
    td_over_anneal_steps env steps from td_over_anneal_start: optimism to find the joint
    catches, then (at 1) the paper's unbiased loss, which stops paying for failed attempts
    (docs/fidelity.md §4.1)."""
    td_over_anneal_start: int = 300_000
    td_over_anneal_steps: int = 700_000
    overlap_graph_update: bool = True
    """Run each round's graph-policy update in a second thread beside its Q steps, on a
    copy of the Q network taken at the round's start (false: after the Q steps, on the
    updated network)."""
    # --- family-specific settings (owners in ALGO_KEYS; defaults from reference-notes) ---
    mixing_embed: int = 32
    """QMIX-style mixer width (qmix, cw_qmix, ow_qmix, qplex, qtran's joint net)."""
    hypernet_embed: int = 64
    """Hidden width of the mixer's hypernetworks."""
    central_embed: int = 256
    """CW/OW-QMIX: width of the unrestricted central Q*."""
    wqmix_alpha: float = 0.1
    """CW/OW-QMIX: weight of the QMIX loss outside the "good" set."""
    qtran_opt_weight: float = 1.0
    qtran_nopt_weight: float = 0.1
    qplex_heads: int = 4
    """QPLEX: attention heads of the lambda network."""
    sopcg_graph: str = "tree"
    """SOPCG's graph class: tree (greedy maximum spanning tree, exact DP) | matching."""
    casec_edge_fraction: float = 0.3
    """CASEC: fraction of the N(N-1)/2 edges kept (largest payoff variance)."""
    casec_sparsity_coef: float = 1e-4
    """CASEC: weight of the payoff-variance sparsity loss."""
    lr_actor: float = 5e-4
    """MADDPG: actor learning rate (the critic uses lr_q)."""
    maddpg_tau: float = 0.01
    """MADDPG: soft target update rate per gradient step."""
    gumbel_temperature: float = 1.0
    maddpg_action_reg: float = 1e-3
    """MADDPG: weight of the actor-logit regulariser."""


# Settings only some families read. Setting one (to a non-default value) for another
# algo.name is an error naming the key and its owners: a silently ignored key would make
# two runs look different while they are the same. Keys not listed are common to all.
_DDFG = {"ddfg"}
_CG = {"ddfg", "dcg", "sopcg", "casec"}
_MIXERS = {"qmix", "cw_qmix", "ow_qmix", "qplex", "qtran"}
ALGO_KEYS: dict[str, set[str]] = {
    **{
        k: _DDFG
        for k in (
            "graph_policy",
            "max_order",
            "n_factors",
            "factor_fraction",
            "qtot_scaling",
            "hyper_condition",
            "hyper_hidden",
            "graph_embed",
            "lr_v",
            "lr_graph",
            "grad_clip_graph",
            "gae_lambda",
            "ppo_clip",
            "ppo_epochs",
            "entropy_coef",
            "overlap_graph_update",
            "cp_root",
            "v_shared_rnn",
            "graph_init_gain",
            "graph_train_start",
            "maxplus_variant",
            "td_over_weight",
            "td_over_weight_finish",
            "td_over_anneal_start",
            "td_over_anneal_steps",
        )
    },
    "cp_rank": _CG,
    "maxplus_iterations": {"ddfg", "dcg", "casec"},
    "maxplus_damping": {"ddfg", "dcg", "casec"},
    "mixing_embed": _MIXERS,
    "hypernet_embed": _MIXERS,
    "central_embed": {"cw_qmix", "ow_qmix"},
    "wqmix_alpha": {"cw_qmix", "ow_qmix"},
    "qtran_opt_weight": {"qtran"},
    "qtran_nopt_weight": {"qtran"},
    "qplex_heads": {"qplex"},
    "sopcg_graph": {"sopcg"},
    "casec_edge_fraction": {"casec"},
    "casec_sparsity_coef": {"casec"},
    **{
        k: {"maddpg"} for k in ("lr_actor", "maddpg_tau", "gumbel_temperature", "maddpg_action_reg")
    },
}


@dataclass
class ReplayConfig:
    q_episodes: int = 5000
    graph_episodes: int = 8
    batch_episodes: int = 8
    update_every_episodes: int = 4
    updates_per_round: int = 4
    warmup_episodes: int = 0
    """Episodes owed no update: the first round comes update_every_episodes after them (the
    paper's code: 32, acted by epsilon ~1 at the start anyway); 0: from batch_episodes on."""


@dataclass
class EvalConfig:
    every_env_steps: int = 2000
    episodes: int = 10
    graph: str = "sample"
    """Evaluation graph: sample (draw as in training) | most_probable (each factor's most
    probable set) | mode (support of its most probable count vector) | topk (each factor's
    Dmax most probable agents, ties at random: the paper's code). See README."""
    background: bool = True
    """Evaluate in a thread beside training, on the weights of the moment it was due."""


@dataclass
class TransportConfig:
    listen: str | None = "tcp/127.0.0.1:7447"
    """Where the learner listens (processes/ray modes); null under a router (compose)."""
    connect: str | None = None
    """Where actors (and, under compose, the learner) connect; null = transport.listen."""
    user: str | None = None
    password: str | None = None
    """Zenoh password (connecting side); or the DDFG_TRANSPORT_PASSWORD environment variable.
    Never written to config.yaml or checkpoints."""
    dictionary_file: str | None = None
    """Listener side of Zenoh user/password auth: a file of user:password lines."""
    tls: dict = field(default_factory=dict)
    """Passed to Zenoh's transport/link/tls (certificates) for tls/HOST:PORT endpoints."""
    connect_deadline_s: float = 60.0
    """How long a process retries an unreachable endpoint before giving up."""


@dataclass
class MetricsConfig:
    port: int = 9100


@dataclass
class CheckpointConfig:
    every_s: float = 300.0
    keep_q_buffer: bool = False


@dataclass
class Config:
    run: RunConfig = field(default_factory=RunConfig)
    env: EnvConfig = field(default_factory=EnvConfig)
    algo: AlgoConfig = field(default_factory=AlgoConfig)
    replay: ReplayConfig = field(default_factory=ReplayConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    transport: TransportConfig = field(default_factory=TransportConfig)
    metrics: MetricsConfig = field(default_factory=MetricsConfig)
    checkpoint: CheckpointConfig = field(default_factory=CheckpointConfig)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def n_factors(self, n_agents: int) -> int:
        """M: the configured count, or floor(C(N, Dmax) * fraction) (25 for N=9, Dmax=3)."""
        if self.algo.n_factors is not None:
            return self.algo.n_factors
        return max(1, int(math.comb(n_agents, self.algo.max_order) * self.algo.factor_fraction))


# --- loading ---------------------------------------------------------------------------------

_CHOICES = {
    "run.mode": ("local", "processes", "ray"),
    "algo.graph_policy": ("learned", "random", "full", "none"),
    "algo.qtot_scaling": ("mean", "sum"),
    "algo.hyper_condition": ("state", "obs_embed"),
    "algo.reward_norm_mode": ("running_scale", "replay_standardise"),
    "algo.rnn_encoder": ("fc", "fc2_ln"),
    "algo.maxplus_variant": ("exact", "paper_code", "paper_code_acting"),
    "algo.sopcg_graph": ("tree", "matching"),
    "eval.graph": ("most_probable", "mode", "sample", "topk"),
    "env.capture_neighbourhood": (4, 8),
    "env.catch_neighbourhood": (4, 8),
}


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
    base_algo = dict(merged.get("algo", {}))
    for layer in (user, over):
        merged = _merge(merged, layer)
    cfg = from_dict(merged)
    # the user's layers may only change settings the chosen family reads
    for layer in (user, over):
        for k, v in (layer.get("algo") or {}).items():
            owners = ALGO_KEYS.get(k)
            if owners and cfg.algo.name not in owners and v != base_algo.get(k):
                raise ConfigError(
                    f"config key algo.{k} belongs to {', '.join(sorted(owners))}; "
                    f"algo.name={cfg.algo.name} does not use it"
                )
    return cfg


def from_dict(data: dict) -> Config:
    """Typed, validated ``Config`` from a nested dict (as written to config.yaml)."""
    if not isinstance(data, dict):
        raise ConfigError("config must be a mapping of sections")
    sections = {}
    fields = {f.name: f for f in dataclasses.fields(Config)}
    for sec, value in data.items():
        if sec not in fields:
            raise ConfigError(_unknown(sec, list(fields), "section"))
        if not isinstance(value, dict):
            raise ConfigError(f"config section {sec!r} must be a mapping, got {value!r}")
        sections[sec] = _build_section(sec, fields[sec].default_factory, value)
    cfg = Config(**sections)
    if cfg.transport.password is None and os.environ.get(PASSWORD_ENV):
        cfg.transport.password = os.environ[PASSWORD_ENV]  # kept out of files and argv
    validate(cfg)
    return cfg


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
    from ddfg.algos import known  # lazy: the registry imports torch

    if cfg.algo.name not in known():
        raise ConfigError(
            f"config key algo.name={cfg.algo.name!r} is not a known algorithm "
            f"(known: {', '.join(known())})"
        )
    for key, choices in _CHOICES.items():
        sec, name = key.split(".")
        v = getattr(getattr(cfg, sec), name)
        if v not in choices:
            raise ConfigError(f"config key {key}={v!r} is not one of {list(choices)}")

    def check(ok: bool, key: str, why: str) -> None:
        if not ok:
            sec, name = key.split(".")
            raise ConfigError(f"config key {key}={getattr(getattr(cfg, sec), name)!r}: {why}")

    r, e, a, rp = cfg.run, cfg.env, cfg.algo, cfg.replay
    check(r.num_actors >= 1, "run.num_actors", "needs at least 1 actor")
    check(r.envs_per_actor >= 1, "run.envs_per_actor", "must be >= 1")
    check(r.total_env_steps >= 1, "run.total_env_steps", "must be >= 1")
    check(r.torch_threads >= 1, "run.torch_threads", "must be >= 1")
    check(r.learner_restarts >= 0, "run.learner_restarts", "must be >= 0")
    check(cfg.replay.warmup_episodes >= 0, "replay.warmup_episodes", "must be >= 0")
    check(a.graph_init_gain >= 0, "algo.graph_init_gain", "must be >= 0")
    check(0 < a.td_over_weight <= 1, "algo.td_over_weight", "must be in (0, 1]")
    check(
        a.td_over_weight_finish is None or 0 < a.td_over_weight_finish <= 1,
        "algo.td_over_weight_finish",
        "must be null or in (0, 1]",
    )
    check(a.td_over_anneal_start >= 0, "algo.td_over_anneal_start", "must be >= 0")
    check(a.td_over_anneal_steps >= 0, "algo.td_over_anneal_steps", "must be >= 0")
    check(a.graph_train_start >= 0, "algo.graph_train_start", "must be >= 0")
    check(e.penalty <= 0, "env.penalty", "the miscoordination penalty must be <= 0")
    check(e.time_penalty <= 0, "env.time_penalty", "the time penalty must be <= 0")
    check(e.n_agents >= 1, "env.n_agents", "must be >= 1")
    check(e.max_steps >= 1, "env.max_steps", "must be >= 1")
    if e.name in ("hopp", "pp"):
        check(
            e.n_agents + e.n_prey <= e.grid_size**2,
            "env.n_prey",
            f"more entities ({e.n_agents} agents + {e.n_prey} prey) than cells "
            f"({e.grid_size}x{e.grid_size})",
        )
        check(e.n_catchers >= 1, "env.n_catchers", "must be >= 1")
    check(1 <= a.max_order <= 4, "algo.max_order", "Dmax must be in 1..4")
    check(a.n_factors is None or a.n_factors >= 1, "algo.n_factors", "must be >= 1 or null")
    check(a.factor_fraction > 0, "algo.factor_fraction", "must be > 0")
    check(a.cp_rank >= 1, "algo.cp_rank", "must be >= 1")
    check(a.maxplus_iterations >= 0, "algo.maxplus_iterations", "must be >= 0")
    check(0 <= a.maxplus_damping < 1, "algo.maxplus_damping", "must be in [0, 1)")
    check(0 < a.gamma <= 1, "algo.gamma", "must be in (0, 1]")
    check(0 <= a.gae_lambda <= 1, "algo.gae_lambda", "must be in [0, 1]")
    for k in ("lr_q", "lr_v", "lr_graph"):
        check(getattr(a, k) > 0, f"algo.{k}", "learning rates must be > 0")
    check(
        0 <= a.epsilon_finish <= a.epsilon_start <= 1,
        "algo.epsilon_start",
        "need 0 <= epsilon_finish <= epsilon_start <= 1",
    )
    check(0 < a.casec_edge_fraction <= 1, "algo.casec_edge_fraction", "must be in (0, 1]")
    check(a.wqmix_alpha >= 0, "algo.wqmix_alpha", "must be >= 0")
    check(a.qplex_heads >= 1, "algo.qplex_heads", "must be >= 1")
    check(0 < a.maddpg_tau <= 1, "algo.maddpg_tau", "must be in (0, 1]")
    check(a.gumbel_temperature > 0, "algo.gumbel_temperature", "must be > 0")
    for k in ("mixing_embed", "hypernet_embed", "central_embed"):
        check(getattr(a, k) >= 1, f"algo.{k}", "must be >= 1")
    check(rp.q_episodes >= rp.batch_episodes, "replay.q_episodes", "must be >= batch_episodes")
    check(rp.graph_episodes >= 1, "replay.graph_episodes", "must be >= 1")
    check(rp.batch_episodes >= 1, "replay.batch_episodes", "must be >= 1")
    check(rp.update_every_episodes >= 1, "replay.update_every_episodes", "must be >= 1")
    check(rp.updates_per_round >= 1, "replay.updates_per_round", "must be >= 1")
    check(cfg.eval.episodes >= 1, "eval.episodes", "must be >= 1")
    check(cfg.eval.every_env_steps >= 1, "eval.every_env_steps", "must be >= 1")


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
}


# Settings whose default is not the behaviour from before they existed: a stored config
# that lacks one predates it, and ran with the value here.
PREDATING: dict[str, dict[str, Any]] = {
    "algo": {
        "td_over_weight": 1.0,  # before the optimistic loss: the plain MSE
        "td_over_weight_finish": None,  # before the anneal: a constant weight
        "td_over_anneal_start": 0,
        "td_over_anneal_steps": 0,
    },
}


def with_defaults(stored: dict) -> dict:
    """A stored config (config.yaml, a checkpoint's) with the keys it predates filled in:
    with the behaviour from before the key (``PREDATING``), else the default (a setting
    added at its default is the old behaviour), so an old run resumes as it ran."""
    filled = copy.deepcopy(stored)
    algo = (filled.get("algo") or {}).get("name", AlgoConfig.name)
    for sec, keys in PREDATING.items():
        section = filled.setdefault(sec, {})
        if not isinstance(section, dict):
            continue
        for k, v in keys.items():
            owners = ALGO_KEYS.get(k) if sec == "algo" else None
            if owners is None or algo in owners:  # only where the family reads it
                section.setdefault(k, v)
    return _merge(Config().to_dict(), filled)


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
