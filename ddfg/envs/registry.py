"""``env.name`` -> batch env factory. Actors, learner and evaluation build envs here only.

Each entry is ``(factory, settings)``: ``factory(env_cfg, n_envs, seed)`` returns a batch
env (a ``ddfg.envs.base.BatchEnv``, the contract every env implements) and ``settings`` is
the dataclass ``cfg.env`` is for that name (``ddfg.settings.EnvConfig`` or a subclass with
the env's own keys). For the adapter-based
entries ``env.kwargs`` go to the env constructor, except ``env.kwargs.adapter`` (a
mapping), which goes to ``BatchParallelEnv``: ``team_reward`` ("mean" | "sum") and
``episode_metrics`` (info keys kept per episode).
``env.max_steps`` is the episode limit everywhere (SMAC: the map's own).
"""

from __future__ import annotations

import dataclasses
import importlib
from dataclasses import dataclass

from ddfg.envs.batch_hopp import BatchHOPredatorPrey
from ddfg.envs.hopp import HOPPRules
from ddfg.envs.matrix_game import BatchMatrixGame
from ddfg.envs.pettingzoo_adapter import BatchParallelEnv, EnvAdapterError, load_factory
from ddfg.settings import EnvConfig
from ddfg.spec import EnvSpec


@dataclass
class HOPPSettings(HOPPRules, EnvConfig):
    """env.* of hopp and pp: the common keys plus HO-PP's rules."""

    def validate(self) -> None:
        super().validate()
        self.need(self.penalty <= 0, "penalty", "the miscoordination penalty must be <= 0")
        self.need(self.time_penalty <= 0, "time_penalty", "the time penalty must be <= 0")
        self.need(self.n_catchers >= 1, "n_catchers", "must be >= 1")
        self.need(
            self.n_agents + self.n_prey <= self.grid_size**2,
            "n_prey",
            f"more entities ({self.n_agents} agents + {self.n_prey} prey) than cells "
            f"({self.grid_size}x{self.grid_size})",
        )
        try:
            self.check()
        except ValueError as e:
            raise self.error(str(e)) from None

    def error(self, why: str):
        from ddfg.settings import ConfigError

        return ConfigError(f"config key env.{why}")


@dataclass
class PettingZooSettings(EnvConfig):
    factory: str | None = None
    """"package.module:function" returning a ParallelEnv (or a Gymnasium tuple-space env)."""


def _hopp(env_cfg, n_envs: int, seed: int):
    rules = HOPPRules.of(
        None, {f.name: getattr(env_cfg, f.name) for f in dataclasses.fields(HOPPRules)}
    )
    return BatchHOPredatorPrey(
        n_envs, seeds=seed, rules=dataclasses.replace(rules, **env_cfg.kwargs)
    )


def _matrix(env_cfg, n_envs: int, seed: int):
    kwargs = dict(env_cfg.kwargs)
    return BatchMatrixGame(
        n_envs, seeds=seed, n_agents=env_cfg.n_agents, max_steps=env_cfg.max_steps, **kwargs
    )


# --- adapter-based envs ------------------------------------------------------------------------


def _split_kwargs(env_cfg) -> tuple[dict, dict]:
    """(env constructor kwargs, BatchParallelEnv options from env.kwargs.adapter)."""
    kwargs = dict(env_cfg.kwargs)
    adapter = kwargs.pop("adapter", None) or {}
    if not isinstance(adapter, dict):
        raise EnvAdapterError(f"env.kwargs.adapter must be a mapping, got {adapter!r}")
    unknown = set(adapter) - {"team_reward", "episode_metrics"}
    if unknown:
        raise EnvAdapterError(
            f"env.kwargs.adapter: unknown keys {sorted(unknown)} "
            "(known: team_reward, episode_metrics)"
        )
    return kwargs, adapter


def _import(module: str, name: str, extra: str = "envs"):
    try:
        return importlib.import_module(module)
    except ImportError as e:
        missing = getattr(e, "name", None) or str(e)
        raise EnvAdapterError(
            f"env.name={name} needs module {module!r}, which does not import ({missing} is "
            f"not installed; pip install 'ddfg[{extra}]')"
        ) from e


def _batch(make, env_cfg, n_envs, seed, name, adapter, **defaults):
    opts = {**defaults, **adapter}
    return BatchParallelEnv(make, n_envs, seed, episode_limit=env_cfg.max_steps, name=name, **opts)


def _pettingzoo(env_cfg, n_envs: int, seed: int):
    """Any ParallelEnv from ``env.factory``; a Gymnasium tuple-space env (lbforaging-like)
    goes through ``gym_tuple`` (its time limit taken as env.max_steps, rewards summed)."""
    if not env_cfg.factory:
        raise EnvAdapterError('env.name=pettingzoo needs env.factory="package.module:function"')
    from ddfg.envs.gym_tuple import batch_gym_tuple, is_tuple_env

    fn = load_factory(env_cfg.factory)
    kwargs, adapter = _split_kwargs(env_cfg)
    made = [fn(**kwargs)]  # the first copy, also to see what kind of env it is

    def make():
        return made.pop() if made else fn(**kwargs)

    if is_tuple_env(made[0]):
        return batch_gym_tuple(
            make, n_envs, seed, episode_limit=env_cfg.max_steps, name=env_cfg.factory, **adapter
        )
    return _batch(make, env_cfg, n_envs, seed, env_cfg.factory, adapter)


def _zoo(module: str, name: str, env_cfg, n_envs: int, seed: int, defaults: dict, **forced):
    """A PettingZoo ``parallel_env`` of ``module``: ``defaults`` <- env.kwargs <- ``forced``."""
    mod = _import(module, name)
    kwargs, adapter = _split_kwargs(env_cfg)
    kwargs = {**defaults, **kwargs, **forced}
    return _batch(lambda: mod.parallel_env(**kwargs), env_cfg, n_envs, seed, name, adapter)


def _pursuit(env_cfg, n_envs: int, seed: int):
    """PettingZoo SISL pursuit_v5; every pursuer gets the shared (mean) reward."""
    defaults = {"n_pursuers": env_cfg.n_agents, "max_cycles": env_cfg.max_steps}
    # the module itself (pursuit_v5 without its deprecation shim)
    return _zoo("pettingzoo.sisl.pursuit.pursuit", "pursuit", env_cfg, n_envs, seed, defaults)


def _mpe_spread(env_cfg, n_envs: int, seed: int):
    """MPE simple_spread (package mpe2), discrete actions, N agents and N landmarks."""
    defaults = {"N": env_cfg.n_agents, "max_cycles": env_cfg.max_steps}
    return _zoo(
        "mpe2.simple_spread_v3",
        "mpe_spread",
        env_cfg,
        n_envs,
        seed,
        defaults,
        continuous_actions=False,
    )


_LBF_DEFAULTS = {
    "min_player_level": 1,
    "max_player_level": 2,
    "min_food_level": 1,
    "max_food_level": None,
    "field_size": (8, 8),
    "max_num_food": 2,
    "sight": 8,
    "force_coop": True,
}


def _lbf(env_cfg, n_envs: int, seed: int):
    """Level-based foraging (lbforaging), forced cooperation by default; rewards summed."""
    mod = _import("lbforaging.foraging", "lbf")
    from ddfg.envs.gym_tuple import batch_gym_tuple, lbf_action_masks

    kwargs, adapter = _split_kwargs(env_cfg)
    kwargs = {
        **_LBF_DEFAULTS,
        "players": env_cfg.n_agents,
        "max_episode_steps": env_cfg.max_steps,
        **kwargs,
    }
    if isinstance(kwargs.get("field_size"), list):
        kwargs["field_size"] = tuple(kwargs["field_size"])
    return batch_gym_tuple(
        lambda: mod.ForagingEnv(**kwargs),
        n_envs,
        seed,
        episode_limit=env_cfg.max_steps,
        action_masks=lbf_action_masks,
        name="lbf",
        **adapter,
    )


_RWARE_SIZES = {"tiny": (1, 3), "small": (2, 3), "medium": (2, 5), "large": (3, 5)}
_RWARE_DIFFICULTY = {"easy": 2.0, "medium": 1.0, "hard": 0.5}


def _rware(env_cfg, n_envs: int, seed: int):
    """Multi-robot warehouse (rware): ``size`` and ``difficulty`` as in its env ids."""
    mod = _import("rware.warehouse", "rware")
    from ddfg.envs.gym_tuple import batch_gym_tuple

    kwargs, adapter = _split_kwargs(env_cfg)
    size = kwargs.pop("size", "tiny")
    difficulty = kwargs.pop("difficulty", "medium")
    if size not in _RWARE_SIZES:
        raise EnvAdapterError(f"env.kwargs.size={size!r}: one of {list(_RWARE_SIZES)}")
    if difficulty not in _RWARE_DIFFICULTY:
        raise EnvAdapterError(
            f"env.kwargs.difficulty={difficulty!r}: one of {list(_RWARE_DIFFICULTY)}"
        )
    reward_type = kwargs.pop("reward_type", "individual")
    try:
        reward_type = mod.RewardType[str(reward_type).upper()]
    except KeyError:
        raise EnvAdapterError(
            f"env.kwargs.reward_type={reward_type!r}: one of "
            f"{[r.name.lower() for r in mod.RewardType]}"
        ) from None
    n = env_cfg.n_agents
    rows, cols = _RWARE_SIZES[size]
    kwargs = {
        "column_height": 8,
        "shelf_rows": rows,
        "shelf_columns": cols,
        "n_agents": n,
        "msg_bits": 0,
        "sensor_range": 1,
        "request_queue_size": max(1, int(n * _RWARE_DIFFICULTY[difficulty])),
        "max_inactivity_steps": None,
        "max_steps": env_cfg.max_steps,
        "reward_type": reward_type,
        **kwargs,
    }
    return batch_gym_tuple(
        lambda: mod.Warehouse(**kwargs),
        n_envs,
        seed,
        episode_limit=env_cfg.max_steps,
        name="rware",
        **adapter,
    )


def _smax(env_cfg, n_envs: int, seed: int):
    """SMAX (jaxmarl), heuristic enemy; env.kwargs.map_name (default 3s5z)."""
    from ddfg.envs.smax import BatchSMAX, require_jaxmarl

    try:
        require_jaxmarl()
    except ImportError as e:
        raise EnvAdapterError(str(e)) from e
    kwargs = dict(env_cfg.kwargs)
    return BatchSMAX(n_envs, seeds=seed, max_steps=env_cfg.max_steps, **kwargs)


def _smac(env_cfg, n_envs: int, seed: int):
    """SMAC on StarCraft II (oxwhirl's smac); env.kwargs.map_name (default 3s5z)."""
    from ddfg.envs.smac import batch_smac

    try:
        return batch_smac(n_envs, seed, **env_cfg.kwargs)
    except ImportError as e:
        raise EnvAdapterError(str(e)) from e


ENVS = {
    "hopp": (_hopp, HOPPSettings),
    "pp": (_hopp, HOPPSettings),
    "matrix": (_matrix, EnvConfig),
    "pettingzoo": (_pettingzoo, PettingZooSettings),
    "pursuit": (_pursuit, EnvConfig),
    "mpe_spread": (_mpe_spread, EnvConfig),
    "lbf": (_lbf, EnvConfig),
    "rware": (_rware, EnvConfig),
    "smax": (_smax, EnvConfig),
    "smac": (_smac, EnvConfig),
}


def known_envs() -> list[str]:
    return sorted(ENVS)


def env_settings(name: str) -> type[EnvConfig]:
    """The settings dataclass of ``env.name=name`` (ValueError naming the known ones)."""
    if name not in ENVS:
        raise ValueError(f"unknown env.name {name!r}; known: {', '.join(known_envs())}")
    return ENVS[name][1]


def make_batch_env(env_cfg, n_envs: int, seed: int):
    """A batch env of ``n_envs`` copies; env i is seeded ``seed + i``."""
    if env_cfg.name not in ENVS:
        raise ValueError(f"unknown env.name {env_cfg.name!r}; known: {', '.join(known_envs())}")
    try:
        return ENVS[env_cfg.name][0](env_cfg, n_envs, seed)
    except TypeError as e:  # an unexpected env.kwargs entry
        raise ValueError(f"env {env_cfg.name!r}: bad env.kwargs: {e}") from None


def env_spec(cfg) -> EnvSpec:
    """The spec of ``cfg.env`` (``cfg``: a ``ddfg.config.Config``), from a one-copy batch env."""
    return EnvSpec.of(make_batch_env(cfg.env, 1, cfg.run.seed))
