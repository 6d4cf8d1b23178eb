"""Metrics: ``metrics.jsonl`` lines and the Prometheus metrics of DESIGN.md, named once here."""

from __future__ import annotations

from typing import TYPE_CHECKING

from prometheus_client import CollectorRegistry, Counter, Gauge, Histogram, start_http_server
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily

if TYPE_CHECKING:
    from ddfg import config as C


class LearnerMetrics:
    """The learner's Prometheus metrics, on a private registry (tests run many learners)."""

    def __init__(self):
        r = self.registry = CollectorRegistry()
        self.env_steps = Counter("ddfg_env_steps", "Env steps received", registry=r)
        self.episodes = Counter("ddfg_episodes_received", "Episodes accepted", registry=r)
        self.rejected = Counter(
            "ddfg_messages_rejected", "Messages dropped", ["reason"], registry=r
        )
        self.updates = Counter("ddfg_learner_updates", "Gradient steps", registry=r)
        self.weights_version = Gauge(
            "ddfg_weights_version", "Published weights version", registry=r
        )
        self.policy_lag = Histogram(
            "ddfg_policy_lag",
            "Versions between acting and learning",
            buckets=(0, 1, 2, 3, 4, 6, 8, 12, 16, 32, 64),
            registry=r,
        )
        self.actors_alive = Gauge("ddfg_actors_alive", "Actors with a live token", registry=r)
        self.replay = Gauge("ddfg_replay_episodes", "Episodes in a buffer", ["buffer"], registry=r)
        self.test_return = Gauge("ddfg_test_return", "Mean greedy test return", registry=r)
        self.damaged = Counter(
            "ddfg_state_damaged",
            "Damaged state found on loading (torn/corrupt replay segment, corrupt checkpoint)",
            ["what"],
            registry=r,
        )
        self.store_dropped = Counter(
            "ddfg_replay_store_dropped",
            "Episodes not written to the on-disk replay (its writer fell behind)",
            registry=r,
        )

    def register_actors(self, ingest) -> None:
        """Export the per-actor families of ``ingest`` (an ``Ingest``), read at each scrape."""
        self.registry.register(ActorCollector(ingest))

    def register_replay(self, loop) -> None:
        """Export the Q replay's ids and its on-disk store (a ``LearnerLoop``'s), read at
        each scrape."""
        self.registry.register(ReplayCollector(loop))

    def serve(self, port: int, addr: str = "127.0.0.1"):
        """Expose /metrics; a port in use raises OSError naming it."""
        try:
            return start_http_server(port, addr=addr, registry=self.registry)
        except OSError as e:
            raise OSError(f"metrics.port {port} on {addr} is not available: {e}") from None


class ActorCollector:
    """Per-actor families read from an ``Ingest`` at scrape time (actors come and go):
    ``ddfg_actor_episodes_total{actor}`` (episodes accepted), ``ddfg_actor_weights_version``
    (the weights version of its last episode) and ``ddfg_actor_weights_versions`` (how many
    versions its episodes went through: 1 means it never applied an update)."""

    def __init__(self, ingest):
        self.ingest = ingest

    def collect(self):
        eps = CounterMetricFamily(
            "ddfg_actor_episodes", "Episodes accepted per actor", labels=["actor"]
        )
        for actor, n in sorted(list(self.ingest.by_actor.items())):
            eps.add_metric([str(actor)], n)
        last = GaugeMetricFamily(
            "ddfg_actor_weights_version",
            "Weights version of the actor's last episode",
            labels=["actor"],
        )
        count = GaugeMetricFamily(
            "ddfg_actor_weights_versions",
            "Weight versions the actor's episodes went through",
            labels=["actor"],
        )
        for actor, (v, n) in sorted(list(self.ingest.versions_by_actor.items())):
            last.add_metric([str(actor)], v)
            count.add_metric([str(actor)], n)
        yield eps
        yield last
        yield count


class ReplayCollector:
    """Read at scrape time: ``ddfg_replay_first_id`` / ``ddfg_replay_last_id`` (ids of the
    oldest and newest episode in the Q replay, -1 when empty) and, with ``replay.persist``,
    ``ddfg_replay_store_queue`` (episodes waiting for the writer),
    ``ddfg_replay_store_episodes`` (on disk) and ``ddfg_replay_store_written_total``."""

    def __init__(self, loop):
        self.loop = loop

    def collect(self):
        ids = self.loop.learner.q_replay.id_range() or (-1, -1)
        for name, what, v in (("first", "oldest", ids[0]), ("last", "newest", ids[1])):
            g = GaugeMetricFamily(f"ddfg_replay_{name}_id", f"Id of the {what} Q replay episode")
            g.add_metric([], v)
            yield g
        store = self.loop.store
        if store is None:
            return
        yield GaugeMetricFamily(
            "ddfg_replay_store_queue", "Episodes waiting for the replay writer", store.queued()
        )
        yield GaugeMetricFamily(
            "ddfg_replay_store_episodes", "Episodes in the on-disk replay", store.episodes_on_disk()
        )
        yield CounterMetricFamily(
            "ddfg_replay_store_written", "Episodes written to the on-disk replay", store.written
        )


def metrics_addr(cfg: C.Config) -> str:
    """Where the learner's /metrics listens: loopback unless the learner listens beyond it
    (local mode listens nowhere)."""
    if cfg.run.mode == "local":
        return "127.0.0.1"
    listen = cfg.transport.listen or ""
    return "127.0.0.1" if ("127.0.0.1" in listen or "localhost" in listen) else "0.0.0.0"
