"""The typed settings every section of a config becomes (``run``, ``env``, ``algo``,
``replay``, ...), and ``ConfigError``. The algorithm families and envs subclass
``AlgoConfig`` / ``EnvConfig`` beside their code; ``ddfg.config`` loads and validates YAML
into these (it imports the registries, which import this module: not the other way).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar, Literal

PASSWORD_ENV = "DDFG_TRANSPORT_PASSWORD"


class ConfigError(ValueError):
    """A configuration key or value is wrong; the message names it."""


@dataclass
class RunConfig:
    mode: Literal["local", "processes", "ray"] = "processes"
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
    actor_resources: dict[str, float] = field(default_factory=dict)
    """ray mode: Ray custom resources each actor asks for besides its CPU, e.g.
    ``{ddfg_actor_node: 1}``: actors are placed only on nodes started with that resource
    (``ray start --resources``; deploy/cluster/). Empty (default): any node with a CPU."""


class Settings:
    """A section whose settings class its ``name`` picks (algo: the family, env: the
    environment); the owner of the class registers it beside its code."""

    section: ClassVar[str]

    def need(self, ok: bool, key: str, why: str) -> None:
        """``ConfigError`` naming ``<section>.<key>`` and its value unless ``ok``."""
        if not ok:
            raise ConfigError(f"config key {self.section}.{key}={getattr(self, key)!r}: {why}")


@dataclass
class EnvConfig(Settings):
    """The settings every environment reads. An env's own settings subclass this and are
    registered with it (``ddfg.envs.registry``); ``cfg.env`` is an instance of the one
    ``env.name`` picks (HO-PP's: ``ddfg.envs.hopp.HOPPRules`` plus these)."""

    section: ClassVar[str] = "env"
    name: str = ""
    """The environment (``ddfg.envs.registry.ENVS``); its default is default.yaml's."""
    n_agents: int = 9
    max_steps: int = 200
    """The episode limit (a truncation, bootstrapped unless algo.time_limit_terminal)."""
    kwargs: dict = field(default_factory=dict)
    """More arguments of the env's constructor (see the env's YAML)."""

    def validate(self) -> None:
        self.need(self.n_agents >= 1, "n_agents", "must be >= 1")
        self.need(self.max_steps >= 1, "max_steps", "must be >= 1")


@dataclass
class AlgoConfig(Settings):
    """The settings every family reads. A family's own settings subclass this and come
    with its ``@register(name, settings=...)`` (``ddfg.algos``); ``cfg.algo`` is an
    instance of the one ``algo.name`` picks, so a key no such class has is an error."""

    section: ClassVar[str] = "algo"
    name: str = ""
    """The family (``ddfg.algos.known()``); its default is default.yaml's."""
    hidden_dim: int = 64
    agent_id: bool = True
    last_action: bool = True
    rnn_encoder: Literal["fc", "fc2_ln"] = "fc"
    """The agent network before the GRU: fc (Linear + ReLU) | fc2_ln (twice Linear + ReLU +
    LayerNorm, the paper's code)."""
    orthogonal_init: bool = False
    """Orthogonal init of the agent network's weights (the paper's code)."""
    act_on_raw_hidden: bool = False
    """Actors act on the raw GRU state while training uses the LayerNorm'd one (a mismatch
    in the paper's code, a setting to reproduce it)."""
    gamma: float = 0.98
    lr_q: float = 1e-3
    adam_eps: float = 1e-5
    grad_clip_q: float = 10.0
    epsilon_start: float = 1.0
    epsilon_finish: float = 0.05
    epsilon_anneal_steps: int = 50_000
    explore_bias_std: float = 0.0
    """Per-episode action-bias exploration in the training actors (0: off): at each episode
    start every env draws z ~ N(0, 1) per action, shared by its agents and held for the
    whole episode; acting adds explore_bias_std * z * (the spread of the agents' utilities
    over their available actions, this step) to each agent's utility before the joint
    maximisation. An episode thus leans consistently towards some actions (say, catching
    whenever it can), which per-step epsilon never does. Evaluation never uses it."""
    explore_bias_prob: float = 1.0
    """The share of training episodes that get a bias (the others draw z = 0)."""
    explore_bias_anneal_start: int = 0
    explore_bias_anneal_steps: int = 0
    """> 0: explore_bias_std falls linearly to 0 over this many env steps from
    explore_bias_anneal_start (the learner's count), then stays off; 0: constant. The bias
    finds the first joint catches; held on, it keeps feeding the replay reckless ones."""
    late_switch_return: float | None = None
    """null: the late phase (explore_bias's anneal from explore_bias_anneal_start; DDFG's
    td_over_late_weight from td_over_late_start) starts at those fixed env steps. A number:
    from explore_bias_anneal_start on it waits for the first evaluation at which the mean
    greedy test return of the last late_switch_evals evaluations is at least this, and
    both move by as many env steps: a seed that finds its captures late is not switched
    before its greedy policy makes them (experiments/log.md §4.9). The learner decides and
    publishes the step with its weights (``late_start`` in metrics.jsonl once it fires)."""
    late_switch_evals: int = 10
    target_update_episodes: int = 200
    reward_normalisation: bool = True
    reward_norm_mode: Literal["running_scale", "replay_standardise"] = "running_scale"
    """With reward_normalisation: running_scale divides by the std of every reward seen
    since the start (a scale keeps the optimum); replay_standardise uses (r - mean) / std
    over the steps now in the Q replay, recomputed at every sample (the paper's code)."""
    time_limit_terminal: bool = False
    """Count an episode cut by the env's step limit as terminal in the TD targets (the
    paper's code); false: bootstrap through the truncation."""

    def validate(self) -> None:
        """Value checks; a family's settings extend them (call ``super().validate()``)."""
        self.need(0 < self.gamma <= 1, "gamma", "must be in (0, 1]")
        self.need(self.lr_q > 0, "lr_q", "learning rates must be > 0")
        self.need(
            0 <= self.epsilon_finish <= self.epsilon_start <= 1,
            "epsilon_start",
            "need 0 <= epsilon_finish <= epsilon_start <= 1",
        )
        self.need(self.explore_bias_std >= 0, "explore_bias_std", "must be >= 0 (0: off)")
        self.need(0 <= self.explore_bias_prob <= 1, "explore_bias_prob", "must be in [0, 1]")
        for key in ("explore_bias_anneal_start", "explore_bias_anneal_steps"):
            self.need(getattr(self, key) >= 0, key, "must be >= 0")
        self.need(self.late_switch_evals >= 1, "late_switch_evals", "must be >= 1")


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
    persist: Literal["auto", True, False] = "auto"
    """Keep the Q replay on disk (run_dir/replay/: each episode appended once, by a writer
    thread, a ring of q_episodes), so a restarted or resumed learner has the episodes it had;
    checkpoints then hold no Q replay (checkpoint.keep_q_buffer is for persist off).
    auto: on in every mode but local."""


@dataclass
class EvalConfig:
    every_env_steps: int = 2000
    episodes: int = 10
    graph: Literal["sample", "most_probable", "mode", "topk", "uniform"] = "sample"
    """Evaluation graph: sample (draw as in training) | most_probable (each factor's most
    probable set) | mode (support of its most probable count vector) | topk (each factor's
    Dmax most probable agents, ties at random: the paper's code) | uniform (draw as in
    training from a uniform policy instead: the same Q without the learned graph). See README."""
    factor_fraction: float | None = None
    """The uniform graph policy's (``algo.graph_policy=random``) evaluation draws take
    floor(C(N, Dmax) x this) factors instead of training's M (null: M): a denser sampled
    graph averages the draw's noise out of the greedy choice (needs
    ``algo.qtot_scaling=mean``). A learned policy (``eval.graph=uniform`` too), the full and
    the empty graph keep their M."""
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
    """The learner's Prometheus endpoint (0: none)."""


@dataclass
class LoggingConfig:
    tensorboard: bool = True
    """TensorBoard event files in <run.dir>/tensorboard: every scalar of metrics.jsonl
    under train/, eval/, graph/ and service/, by env steps, and the run's config as text;
    a resumed run appends to them without repeating a step."""
    wandb: bool = False
    """A Weights & Biases run (the wandb package): the config, every scalar by env steps,
    at the end the learning curve and the final checkpoint as an artifact; a resumed run
    resumes the same W&B run (its id is kept in <run.dir>/wandb/ddfg-run.json)."""
    wandb_project: str = "ddfg"
    """The W&B project."""
    wandb_entity: str | None = None
    """The W&B entity (user or team); null: the key's default."""
    wandb_mode: Literal["auto", "online", "offline"] = "auto"
    """auto: online where an API key is set (WANDB_API_KEY or a netrc entry), else
    offline (files in <run.dir>/wandb; `wandb sync` uploads them later)."""


@dataclass
class LearnerConfig:
    device: str = "cpu"
    """Where the learner trains: cpu | cuda | cuda:N. Its networks, optimisers and update
    batches live there; the replay, the weights it publishes and its checkpoints stay on
    the CPU, and actors always act on the CPU. cuda: families that declare it (ddfg)."""


@dataclass
class CheckpointConfig:
    every_s: float = 300.0
    keep_q_buffer: bool = False
