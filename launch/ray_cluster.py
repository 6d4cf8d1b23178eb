"""``run.mode=ray``: Ray places the processes, Zenoh carries the data.

Design
------
- **Actors are Ray actors** (``DDFGActor``, one CPU each, plus the custom resources of
  ``run.actor_resources`` where set, ``max_restarts=-1``, ``max_task_retries=-1``). Their
  ``run`` method is ``actors.service.run_actor`` with ``incarnation=None``, so every
  (re)start derives a new incarnation from the clock and its pid. A worker process that dies
  (SIGKILL, segfault, OOM, a lost node) is restarted by Ray, which re-runs ``run`` on the
  new process; the actor's liveliness token comes back, and so does the learner's
  ``ddfg_actors_alive``. ``run`` raising (no weights before
  ``transport.connect_deadline_s``, say) is retried by the driver with exponential backoff,
  as ``run.mode=processes`` does; ``run`` returning means the learner told it to stop. The
  actors are owned by the driver (not detached): if the driver dies, Ray ends them.
- **The learner runs in the driver process** (the ``ddfg train`` process), not in a Ray
  actor: the run directory (``config.yaml``, ``metrics.jsonl``, checkpoints, the curve) is
  prepared by the CLI on this machine, so the learner writing there keeps a run's files on
  one filesystem and ``--resume`` works as in the other modes; Ctrl-C / SIGTERM reach it
  directly and stop it cleanly (final checkpoint, "stop" broadcast); every CPU that Ray
  schedules goes to actors. The learner listens on ``transport.listen``; actors connect to
  ``transport.connect`` when set, else to that endpoint, with an unspecified host
  (``0.0.0.0`` / ``[::]``) replaced by this node's IP (``ray.util.get_node_ip_address()``).
  A loopback listener (``tcp/127.0.0.1:PORT``, the default) cannot be reached from another
  node, so then every actor is pinned to the driver's node; otherwise they are spread.
- **Ray**: ``--ray-address ADDR`` connects to that cluster; without it, to the cluster that
  ``ray start`` recorded on this machine (or ``RAY_ADDRESS``), else a small local instance
  is started (``num_cpus=run.num_actors``, no dashboard, a 200 MB object store: nothing
  travels through Ray's object store; workers at niceness 0, as in processes mode). A Ray
  instance we started is shut down at the end; one we connected to is left running, minus
  our actors.
- **Ending**: the step budget (the learner broadcasts "stop" and the actors return) or
  Ctrl-C / SIGTERM (the learner stops, checkpoints, broadcasts "stop"). Then the driver
  waits a few seconds for the actors to return, kills them (``ray.kill``, no restart),
  closes the learner's session (its port) and disconnects from / shuts down Ray.

On one machine
--------------
::

    pip install -e '.[ray]'
    ddfg train run.mode=ray                        # a local Ray instance, learner on loopback
    # or against a Ray started by hand (without --ray-address: the one `ray start` recorded)
    ray start --head --num-cpus 4 --include-dashboard=false
    ddfg train run.mode=ray --ray-address auto

On a cluster
------------
Install the project (same Python, same package versions) on every node, then::

    # head node; Ray >= 2.5x has token auth on by default: make a token once and copy
    # ~/.ray/auth_token to every node (and to where ddfg train runs)
    ray get-auth-token --generate
    RAY_worker_niceness=0 ray start --head --port 6379 --num-cpus $(( $(nproc) - 1 )) \
        --include-dashboard=false          # one core left for the learner (the driver)
    # every other node
    RAY_worker_niceness=0 ray start --address=HEAD:6379
    # on the head node (or any node of the cluster), where the run directory is to be
    ddfg train run.mode=ray --ray-address auto transport.listen=tcp/0.0.0.0:7447 \
        run.num_actors=32

To keep the actors off some nodes (the learner's, say), start the nodes meant for them
with a custom resource and ask for it: ``ray start --address=HEAD:6379 --resources
'{"ddfg_actor_node": 64}'`` there and ``run.actor_resources='{ddfg_actor_node: 1}'`` here
(``deploy/cluster/`` does this with a head and two worker containers). An actor whose node
is lost is restarted by Ray on another node that offers the resource.

The learner listens on port 7447 of the driver's node, which the other nodes must reach
(firewall); ``metrics.port`` is served there too. ``transport.connect=tcp/HOST:7447``
overrides the address actors use (a NAT, a DNS name). ``RAY_worker_niceness=0`` is
optional: Ray runs workers at niceness 15 otherwise, below the learner. The driver must run
on a cluster node (``ray job submit -- ddfg train ...`` does that, given ``ray[default]``
and the dashboard); Ray Client (``ray://``) is refused, since actors could not reach a
learner outside the cluster.
"""

from __future__ import annotations

import logging
import signal
import threading
import time

from ddfg import config as C
from launch.lifecycle import check_port_free
from launch.processes import actor_config

log = logging.getLogger("launch.ray_cluster")

ACTOR_NUM_CPUS = 1  # the Ray CPU resource each actor holds (it runs one torch thread)
LOCAL_OBJECT_STORE_BYTES = 200 * 1024 * 1024  # a local instance: Zenoh carries all data
STOP_GRACE_S = 10.0  # how long actors get to return after the learner's "stop"
_UNSPECIFIED_HOSTS = ("0.0.0.0", "::", "[::]", "")


def _import_ray():
    try:
        import ray
    except ImportError:
        raise C.ConfigError(
            "run.mode=ray needs Ray: pip install 'ddfg[ray]' (or pip install ray)"
        ) from None
    return ray


# ---------------------------------------------------------------- addresses


def _split_endpoint(endpoint: str) -> tuple[str, str, str]:
    """``tcp/HOST:PORT`` -> (``tcp``, ``HOST``, ``PORT``)."""
    proto, sep, rest = endpoint.partition("/")
    host, colon, port = rest.rpartition(":")
    if not sep or not colon or not port.isdigit():
        raise C.ConfigError(
            f"transport endpoint {endpoint!r} is not PROTO/HOST:PORT (e.g. tcp/0.0.0.0:7447)"
        )
    return proto, host, port


def actor_endpoint(cfg: C.Config, node_ip: str) -> str:
    """Where actors connect: ``transport.connect``, else ``transport.listen`` with an
    unspecified host (``0.0.0.0``, ``[::]``) replaced by the learner node's IP."""
    t = cfg.transport
    if t.connect:
        return t.connect
    if not t.listen:
        raise C.ConfigError(
            "run.mode=ray: the learner listens on transport.listen "
            "(e.g. tcp/0.0.0.0:7447); it is empty"
        )
    host_ip = f"[{node_ip}]" if ":" in node_ip else node_ip
    out = []
    for ep in (e.strip() for e in t.listen.split(",") if e.strip()):
        proto, host, port = _split_endpoint(ep)
        out.append(f"{proto}/{host_ip if host in _UNSPECIFIED_HOSTS else host}:{port}")
    return ",".join(out)


def _is_loopback(endpoint: str) -> bool:
    hosts = [_split_endpoint(e.strip())[1] for e in endpoint.split(",") if e.strip()]
    return all(h in ("localhost", "[::1]", "::1") or h.startswith("127.") for h in hosts)


# ---------------------------------------------------------------- Ray


def _recorded_cluster() -> str | None:
    """The cluster ``ray.init()`` would join: ``RAY_ADDRESS``, or the one ``ray start``
    recorded on this machine; None when there is none (then we start a local one)."""
    import os

    env = os.environ.get("RAY_ADDRESS")
    if env:
        return env
    try:
        from ray._private.services import canonicalize_bootstrap_address

        return canonicalize_bootstrap_address(None)
    except Exception:  # a private API: without it, start a local instance
        log.debug("could not look for a running Ray cluster", exc_info=True)
        return None


def _local_instance_dir() -> str | None:
    """The session dir (sockets, logs; unique to the instance) of the Ray instance that
    ray.init started in this process, or None when it connected to one."""
    try:
        import ray

        node = ray._private.worker._global_node  # (no public API says who started it)
        if node is None or not node.all_processes:  # empty when connected
            return None
        return node.get_session_dir_path()
    except Exception:
        return None


def init_ray(cfg: C.Config, address: str | None) -> None:
    """Connect to ``address`` (or the recorded cluster) or start a small local instance."""
    ray = _import_ray()
    addr = address if address else _recorded_cluster()
    if addr and addr.startswith("ray://"):
        raise C.ConfigError(
            f"--ray-address {addr}: Ray Client is not supported (the learner "
            f"runs in the driver and actors must reach it): run ddfg train "
            f"on a cluster node, e.g. with `ray job submit -- ddfg train ...`"
        )
    if addr:
        try:
            ray.init(address=addr, log_to_driver=True)
        except ConnectionError as e:
            raise C.ConfigError(f"cannot connect to the Ray cluster at {addr}: {e}") from None
    else:
        # worker_niceness 0: actors run at the learner's priority, as in run.mode=processes
        # (Ray's default renices workers to 15, below everything else on the machine)
        ray.init(
            num_cpus=max(1, cfg.run.num_actors * ACTOR_NUM_CPUS),
            # run.actor_resources: this one node offers what every actor asks for
            resources={k: v * cfg.run.num_actors for k, v in cfg.run.actor_resources.items()},
            include_dashboard=False,
            object_store_memory=LOCAL_OBJECT_STORE_BYTES,
            log_to_driver=True,
            _system_config={"worker_niceness": 0},
        )


def _actor_entry(cfg_dict: dict, actor_id: int) -> None:
    from actors.service import run_actor

    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(name)s %(message)s")
    cfg = C.from_dict(cfg_dict)
    cfg.run.progress = False
    from launch.lifecycle import set_title, stop_on_signals

    set_title("actor", cfg.run.id, actor_id)  # (Ray's own title names only the class)
    run_actor(cfg, actor_id, None, stop=stop_on_signals())  # None: incarnation from clock, pid


class DDFGActor:
    """One actor worker; made a Ray actor class by ``_ray_actor_class``."""

    def __init__(self, cfg_dict: dict, actor_id: int):
        self.cfg_dict, self.actor_id = cfg_dict, actor_id

    def run(self) -> None:
        # a sync Ray actor runs its methods on the worker's main thread: run_actor's
        # SIGTERM/SIGINT handlers install as in a process of its own
        _actor_entry(self.cfg_dict, self.actor_id)


_ACTOR_CLASS = None


def _ray_actor_class():
    global _ACTOR_CLASS
    if _ACTOR_CLASS is None:
        ray = _import_ray()
        _ACTOR_CLASS = ray.remote(num_cpus=ACTOR_NUM_CPUS, max_restarts=-1, max_task_retries=-1)(
            DDFGActor
        )
    return _ACTOR_CLASS


class RayActors:
    """``run.num_actors`` Ray actors running ``run_actor``, and the driver-side watch on them:
    a ``run`` that raised is called again after a backoff (doubling to ``max_backoff_s``);
    an actor that Ray gave up on is made anew; one whose ``run`` returned stays stopped."""

    def __init__(
        self,
        cfg: C.Config,
        endpoint: str,
        *,
        pin_node: str | None = None,
        backoff_s: float = 1.0,
        max_backoff_s: float = 30.0,
    ):
        self.ray = _import_ray()
        self.cfg, self.endpoint, self.pin_node = cfg, endpoint, pin_node
        self.backoff_s, self.max_backoff_s = backoff_s, max_backoff_s
        d = actor_config(cfg)
        d["transport"]["connect"] = endpoint
        d["run"]["progress"] = False
        self.cfg_dict = d
        self.handles: dict = {}
        self.refs: dict = {}  # actor id -> the ObjectRef of its running `run` (None: not running)
        self.retries: dict[int, int] = {}
        self.next_start: dict[int, tuple[float, bool]] = {}  # id -> (when, new actor?)
        self.finished: set[int] = set()
        self.generations: dict[int, int] = {}  # actors made anew by us (not Ray's restarts)
        self._stopping = threading.Event()
        self._thread: threading.Thread | None = None

    def _options(self, i: int, generation: int) -> dict:
        # a name per run and actor (`ray list actors`; two drivers of one run.id collide)
        name = f"ddfg-{self.cfg.run.id}-actor-{i}" + (f"-{generation}" if generation else "")
        opts: dict = {"name": name}
        if self.cfg.run.actor_resources:  # e.g. {ddfg_actor_node: 1}: only such nodes
            opts["resources"] = dict(self.cfg.run.actor_resources)
        if self.pin_node is not None:
            from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

            opts["scheduling_strategy"] = NodeAffinitySchedulingStrategy(self.pin_node, soft=False)
        else:
            opts["scheduling_strategy"] = "SPREAD"
        return opts

    def _new_actor(self, i: int) -> None:
        old = self.handles.get(i)
        if old is not None:
            try:
                self.ray.kill(old, no_restart=True)
            except Exception:
                pass
        gen = self.generations[i] = self.generations.get(i, -1) + 1
        cls = _ray_actor_class()
        self.handles[i] = cls.options(**self._options(i, gen)).remote(self.cfg_dict, i)

    def start(self) -> None:
        n = self.cfg.run.num_actors
        offered = self.ray.cluster_resources()
        for name, each in {"CPU": ACTOR_NUM_CPUS, **self.cfg.run.actor_resources}.items():
            have = offered.get(name, 0)
            if have < n * each:
                log.warning(
                    "the Ray cluster offers %g %s and %d actors need %g: some will wait "
                    "for a node that offers it%s",
                    have,
                    name,
                    n,
                    n * each,
                    "" if name == "CPU" else " (run.actor_resources; ray start --resources)",
                )
        for i in range(self.cfg.run.num_actors):
            try:
                self._new_actor(i)
            except ValueError as e:  # the name is taken
                raise C.ConfigError(
                    f"run.id {self.cfg.run.id}: another driver runs this run "
                    f"on the Ray cluster ({e})"
                ) from None
            self.refs[i] = self.handles[i].run.remote()
        self._thread = threading.Thread(target=self._watch, name="ddfg-ray-actors", daemon=True)
        self._thread.start()

    def _watch(self) -> None:
        while not self._stopping.is_set():
            try:
                self._watch_once()
            except Exception:  # keep watching: a failed restart is tried again
                log.exception("supervising the Ray actors failed")
                self._stopping.wait(1.0)

    def _watch_once(self) -> None:
        ray = self.ray
        now = time.monotonic()
        for i, (when, fresh) in list(self.next_start.items()):
            if now >= when:
                if fresh:
                    self._new_actor(i)
                self.refs[i] = self.handles[i].run.remote()
                del self.next_start[i]
        pending = {ref: i for i, ref in self.refs.items() if ref is not None}
        if not pending:
            self._stopping.wait(0.2)
            return
        ready, _ = ray.wait(list(pending), num_returns=1, timeout=0.2)
        for ref in ready:
            i = pending[ref]
            self.refs[i] = None
            try:
                ray.get(ref)
            except ray.exceptions.RayActorError as e:
                # restarts exhausted, or its node is gone for good: make it anew
                self._schedule(i, fresh=True, why=f"actor died ({type(e).__name__})")
            except Exception as e:
                self._schedule(i, fresh=False, why=f"run raised {_one_line(e)}")
            else:
                self.finished.add(i)  # told to stop (the run is ending): not a crash

    def _schedule(self, i: int, *, fresh: bool, why: str) -> None:
        if self._stopping.is_set():
            return
        n = self.retries.get(i, 0)
        self.retries[i] = n + 1
        delay = min(self.backoff_s * 2**n, self.max_backoff_s)
        self.next_start[i] = (time.monotonic() + delay, fresh)
        log.warning("actor %d: %s; restarting it in %.1fs", i, why, delay)

    def stop(self, grace_s: float = STOP_GRACE_S) -> None:
        """Give the actors ``grace_s`` to return (the learner has said "stop"), then kill
        them all (no restart)."""
        self._stopping.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        live = [r for r in self.refs.values() if r is not None]
        if live and grace_s > 0:
            try:
                self.ray.wait(live, num_returns=len(live), timeout=grace_s)
            except Exception:
                log.debug("waiting for the actors failed", exc_info=True)
        for h in self.handles.values():
            try:
                self.ray.kill(h, no_restart=True)
            except Exception:
                log.debug("ray.kill failed", exc_info=True)


def _one_line(e: BaseException) -> str:
    e = getattr(e, "cause", None) or e  # a RayTaskError wraps what run_actor raised
    lines = [x for x in str(e).strip().splitlines() if x.strip()]
    return f"{type(e).__name__}: {lines[-1] if lines else ''}"[:300]


# ---------------------------------------------------------------- the run


def train_ray(cfg: C.Config, *, resume: bool, address: str | None = None) -> int:
    """Train with the learner in this process and ``run.num_actors`` Ray actors.
    Returns 0 when the step budget was reached, 130 when stopped by SIGINT/SIGTERM."""
    import torch

    from launch.lifecycle import set_title, start_reaper
    from launch.processes import close_line, initial_env_steps, progress_line
    from learner.service import LearnerService, learner_transport

    ray = _import_ray()
    if not cfg.transport.listen:
        raise C.ConfigError(
            "run.mode=ray: the learner listens on transport.listen "
            "(e.g. tcp/0.0.0.0:7447); it is empty"
        )
    for ep in cfg.transport.listen.split(","):
        check_port_free(ep.strip())
    stop = threading.Event()
    state = {"phase": "starting", "signal": None}

    def on_signal(signum, frame):
        state["signal"] = state["signal"] or signum
        stop.set()  # while serving, the learner ends its loop cleanly
        if state["phase"] == "starting":
            raise KeyboardInterrupt
        # "cleanup": already stopping; let it finish

    main = threading.current_thread() is threading.main_thread()
    old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)} if main else {}
    owned = not ray.is_initialized()  # else a caller's Ray session: leave it as it is
    actors: RayActors | None = None
    bar = None
    set_title("train", cfg.run.id)
    reaper = None
    try:
        if owned:
            init_ray(cfg, address)
            session = _local_instance_dir()
            if session is not None:
                # our local Ray's processes must not outlive a SIGKILLed driver (its agents
                # would for about a minute): a reaper outside our session ends them, and
                # what holds files in the instance's session dir (an agent spawned as
                # raylet died, orphaned before any snapshot saw it)
                reaper = start_reaper(f"ray-local run={cfg.run.id}", also_under=session)
        for s in old:  # after ray.init, which sets a SIGTERM handler of its own
            signal.signal(s, on_signal)
        node_ip = ray.util.get_node_ip_address()
        endpoint = actor_endpoint(cfg, node_ip)
        pin = ray.get_runtime_context().get_node_id() if _is_loopback(endpoint) else None
        n_nodes = sum(1 for n in ray.nodes() if n.get("Alive"))
        if pin is not None and cfg.run.actor_resources:
            log.warning(
                "the learner listens on %s (loopback), so the actors are pinned to this "
                "node: it must offer run.actor_resources=%s too",
                cfg.transport.listen,
                cfg.run.actor_resources,
            )
        if pin is not None and n_nodes > 1:
            log.warning(
                "the learner listens on %s (loopback): all %d actors run on this "
                "node; use transport.listen=tcp/0.0.0.0:PORT to use the cluster",
                cfg.transport.listen,
                cfg.run.num_actors,
            )
        torch.set_num_threads(cfg.run.torch_threads)
        with learner_transport(cfg) as transport:
            transport.open()  # listen before the actors try to connect
            bar = progress_line(cfg, initial_env_steps(cfg, resume))
            svc = LearnerService(
                cfg,
                resume=resume,
                transport=transport,
                stop=stop,
                progress=bar.update if bar is not None else None,
            )
            actors = RayActors(cfg, endpoint, pin_node=pin)
            actors.start()
            log.info(
                "ray: %d actors connect to %s (node %s)", cfg.run.num_actors, endpoint, node_ip
            )
            state["phase"] = "serving"
            try:
                if not stop.is_set():
                    svc.serve()
            finally:
                state["phase"] = "cleanup"
                # the learner has broadcast "stop": let the actors return, then kill them
                actors.stop()
    except KeyboardInterrupt:
        state["signal"] = state["signal"] or signal.SIGINT
    finally:
        state["phase"] = "cleanup"
        if actors is not None:
            actors.stop(grace_s=0)  # idempotent; kills what a failed start left
        close_line(bar, cfg)
        if owned:
            try:
                ray.shutdown()  # disconnects; stops the instance if we started it
            except Exception:
                log.debug("ray.shutdown failed", exc_info=True)
        if reaper is not None:
            reaper.kill()
            reaper.wait(timeout=5)
        for s, h in old.items():
            signal.signal(s, h)
    return 130 if state["signal"] is not None else 0
