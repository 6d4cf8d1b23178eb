"""Transports: how bytes move between processes. The only module that imports Zenoh.

``Transport`` is the interface the service uses (bytes in, bytes out; message encoding is
``protocol.codec``'s job). Two implementations:

- ``InProcessTransport``: a thread-safe in-process hub (local mode, tests). Key expressions
  with ``*`` (one chunk) and ``**`` (any number of chunks) intersect as in Zenoh.
- ``ZenohTransport``: a Zenoh 1.x session, opened lazily on first use, in the process that
  uses it (a session does not survive ``fork``: start workers with ``spawn``).

Callbacks run on transport threads (Zenoh's, or the putter's for the in-process hub): they
must only enqueue and return. An exception in a callback is logged, never propagated.
"""

from __future__ import annotations

import json
import logging
import os
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from typing import Any, Protocol, runtime_checkable

logger = logging.getLogger(__name__)

DataCallback = Callable[[str, bytes], Any]
LivelinessCallback = Callable[[str, bool], Any]
QueryHandler = Callable[[], "bytes | None"]


class TransportError(ConnectionError):
    """The transport cannot do what was asked (endpoint unreachable, closed, forked)."""


class Handle:
    """A declared subscriber / queryable / token; ``close()`` (idempotent) undeclares it.

    The declaration lives until ``close()`` or its transport's ``close()``: dropping the
    handle does not undeclare anything (the transport keeps it)."""

    def __init__(self, undeclare: Callable[[], Any], what: str = ""):
        self._undeclare: Callable[[], Any] | None = undeclare
        self._lock = threading.Lock()
        self.what = what

    @property
    def closed(self) -> bool:
        return self._undeclare is None

    def close(self) -> None:
        with self._lock:
            fn, self._undeclare = self._undeclare, None
        if fn is not None:
            try:
                fn()
            except Exception:  # undeclaring on a closed/failed session is harmless
                logger.debug("undeclare %s failed", self.what, exc_info=True)

    def _forget(self) -> None:
        """Mark closed without undeclaring (its session is closing and does it)."""
        with self._lock:
            self._undeclare = None

    def __enter__(self) -> Handle:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"Handle({self.what!r}, closed={self.closed})"


@runtime_checkable
class Transport(Protocol):
    """What actors and the learner need from the network. All methods are thread-safe."""

    def put(self, key: str, data: bytes, *, block: bool = True, express: bool = False) -> None:
        """Publish ``data`` on ``key``. ``block=True``: wait for queue room rather than drop
        (Zenoh congestion BLOCK); ``express``: send at once, unbatched (small urgent msgs)."""

    def subscribe(self, key_expr: str, callback: DataCallback) -> Handle:
        """``callback(key, data)`` for every put on a key intersecting ``key_expr``."""

    def declare_queryable(self, key: str, handler: QueryHandler) -> Handle:
        """Answer ``get``s on ``key`` with ``handler()`` (None: no reply)."""

    def get(self, key: str, timeout_s: float) -> bytes | None:
        """The first reply of a queryable on ``key``, or None (none, or timed out)."""

    def liveliness_token(self, key: str) -> Handle:
        """Declare this process alive at ``key`` until the handle (or transport) closes."""

    def watch_liveliness(self, key_expr: str, on_change: LivelinessCallback) -> Handle:
        """``on_change(key, alive)`` as tokens appear/disappear, starting with those alive."""

    def close(self) -> None: ...

    def __enter__(self) -> Transport: ...

    def __exit__(self, *exc: object) -> None: ...


def _as_bytes(data: Any) -> bytes:
    if isinstance(data, bytes):
        return data
    if isinstance(data, bytearray | memoryview):
        return bytes(data)
    raise TypeError(f"payload must be bytes, not {type(data).__name__}")


def _safe_call(fn: Callable[..., Any], *args: Any, what: str) -> Any:
    try:
        return fn(*args)
    except Exception:
        logger.exception("%s callback raised", what)
        return None


# ---------------------------------------------------------------- key expressions


def check_key_expr(ke: str) -> list[str]:
    """The chunks of a canonical key expression (the subset both transports accept)."""
    if not isinstance(ke, str):
        raise TypeError(f"key expression must be str, not {type(ke).__name__}")
    chunks = ke.split("/")
    for i, c in enumerate(chunks):
        if not c:
            raise ValueError(f"key expression {ke!r}: empty chunk")
        if c in ("*", "**"):
            if c == "**" and i + 1 < len(chunks) and chunks[i + 1] in ("*", "**"):
                raise ValueError(
                    f"key expression {ke!r} is not canonical ('**/**' -> '**', '**/*' -> '*/**')"
                )
            continue
        if set(c) & set("*$?#"):
            raise ValueError(
                f"key expression {ke!r}: bad chunk {c!r} (sub-chunk wildcards are not supported)"
            )
    return chunks


def _chunk_match(a: str, b: str) -> bool:
    if a == b:
        return True
    # as in Zenoh, '*' never matches a verbatim chunk ('@...')
    return (a == "*" and not b.startswith("@")) or (b == "*" and not a.startswith("@"))


def intersects(a: str | list[str], b: str | list[str]) -> bool:
    """Whether two key expressions share at least one key (Zenoh's ``intersects``)."""
    x = check_key_expr(a) if isinstance(a, str) else a
    y = check_key_expr(b) if isinstance(b, str) else b
    memo: dict[tuple[int, int], bool] = {}

    def go(i: int, j: int) -> bool:
        if (i, j) in memo:
            return memo[i, j]
        if i == len(x) or j == len(y):
            r = all(c == "**" for c in x[i:]) and all(c == "**" for c in y[j:])
        elif x[i] == "**":
            # '**' matches nothing more, or swallows y's next chunk (not a verbatim one)
            r = go(i + 1, j) or (not y[j].startswith("@") and go(i, j + 1))
        elif y[j] == "**":
            r = go(i, j + 1) or (not x[i].startswith("@") and go(i + 1, j))
        else:
            r = _chunk_match(x[i], y[j]) and go(i + 1, j + 1)
        memo[i, j] = r
        return r

    return go(0, 0)


# ---------------------------------------------------------------- in-process


class InProcessHub:
    """The shared state of in-process transports: subscribers, queryables, tokens.

    Data callbacks run in the putter's thread, outside the hub lock (so a callback that
    blocks on a full queue cannot deadlock other putters). Liveliness callbacks run under
    the hub's re-entrant lock, which keeps appear/disappear events in order.
    """

    _named: dict[str, InProcessHub] = {}
    _named_lock = threading.Lock()

    def __init__(self) -> None:
        self._lock = threading.RLock()
        self._next = 0
        self._subs: dict[int, tuple[list[str], DataCallback]] = {}
        self._queryables: dict[int, tuple[list[str], QueryHandler]] = {}
        self._watchers: dict[int, tuple[list[str], LivelinessCallback]] = {}
        self._tokens: dict[str, int] = {}

    @classmethod
    def named(cls, name: str) -> InProcessHub:
        """The process-wide hub called ``name`` (created on first use)."""
        with cls._named_lock:
            hub = cls._named.get(name)
            if hub is None:
                hub = cls._named[name] = cls()
            return hub

    def _add(self, table: dict, ke: str, fn: Callable) -> int:
        chunks = check_key_expr(ke)
        with self._lock:
            self._next += 1
            table[self._next] = (chunks, fn)
            return self._next

    def subscribe(self, ke: str, cb: DataCallback) -> Callable[[], None]:
        i = self._add(self._subs, ke, cb)
        return lambda: self._remove(self._subs, i)

    def declare_queryable(self, ke: str, handler: QueryHandler) -> Callable[[], None]:
        i = self._add(self._queryables, ke, handler)
        return lambda: self._remove(self._queryables, i)

    def _remove(self, table: dict, i: int) -> None:
        with self._lock:
            table.pop(i, None)

    def put(self, key: str, data: bytes) -> None:
        chunks = check_key_expr(key)
        with self._lock:
            targets = [cb for ke, cb in self._subs.values() if intersects(ke, chunks)]
        for cb in targets:
            _safe_call(cb, key, data, what=f"subscriber on {key}")

    def get(self, key: str) -> bytes | None:
        chunks = check_key_expr(key)
        with self._lock:
            handlers = [h for ke, h in self._queryables.values() if intersects(ke, chunks)]
        for h in handlers:
            data = _safe_call(h, what=f"queryable for {key}")
            if data is not None:
                return _as_bytes(data)
        return None

    def declare_token(self, key: str) -> Callable[[], None]:
        chunks = check_key_expr(key)
        with self._lock:
            n = self._tokens.get(key, 0)
            self._tokens[key] = n + 1
            if n == 0:
                self._notify(key, chunks, True)
        return lambda: self._undeclare_token(key, chunks)

    def _undeclare_token(self, key: str, chunks: list[str]) -> None:
        with self._lock:
            n = self._tokens.get(key, 0) - 1
            if n > 0:
                self._tokens[key] = n
                return
            self._tokens.pop(key, None)
            self._notify(key, chunks, False)

    def _notify(self, key: str, chunks: list[str], alive: bool) -> None:
        for ke, cb in list(self._watchers.values()):
            if intersects(ke, chunks):
                _safe_call(cb, key, alive, what=f"liveliness watcher on {key}")

    def watch_liveliness(self, ke: str, cb: LivelinessCallback) -> Callable[[], None]:
        with self._lock:
            i = self._add(self._watchers, ke, cb)
            pattern = self._watchers[i][0]
            for key in sorted(self._tokens):
                if intersects(pattern, key):
                    _safe_call(cb, key, True, what=f"liveliness watcher on {key}")
        return lambda: self._remove(self._watchers, i)


class InProcessTransport:
    """A transport over an in-process hub. Transports sharing a hub see each other.

    ``hub``: an ``InProcessHub``, or a name for ``InProcessHub.named`` (default "default").
    ``get``'s timeout is unused: queryable handlers run synchronously in the caller.
    Liveliness is per key: alive while at least one token on that key is declared.
    """

    def __init__(self, hub: InProcessHub | str = "default"):
        self.hub = hub if isinstance(hub, InProcessHub) else InProcessHub.named(hub)
        self._handles: list[Handle] = []
        self._lock = threading.Lock()
        self._closed = False

    def _track(self, undeclare: Callable[[], None], what: str) -> Handle:
        h = Handle(undeclare, what)
        with self._lock:
            if self._closed:
                h.close()
                raise TransportError("transport is closed")
            self._handles = [x for x in self._handles if not x.closed]
            self._handles.append(h)
        return h

    def _check_open(self) -> None:
        if self._closed:
            raise TransportError("transport is closed")

    def put(self, key: str, data: bytes, *, block: bool = True, express: bool = False) -> None:
        self._check_open()
        self.hub.put(key, _as_bytes(data))

    def subscribe(self, key_expr: str, callback: DataCallback) -> Handle:
        self._check_open()
        return self._track(self.hub.subscribe(key_expr, callback), f"subscriber {key_expr}")

    def declare_queryable(self, key: str, handler: QueryHandler) -> Handle:
        self._check_open()
        return self._track(self.hub.declare_queryable(key, handler), f"queryable {key}")

    def get(self, key: str, timeout_s: float) -> bytes | None:
        self._check_open()
        return self.hub.get(key)

    def liveliness_token(self, key: str) -> Handle:
        self._check_open()
        return self._track(self.hub.declare_token(key), f"token {key}")

    def watch_liveliness(self, key_expr: str, on_change: LivelinessCallback) -> Handle:
        self._check_open()
        return self._track(
            self.hub.watch_liveliness(key_expr, on_change), f"liveliness watcher {key_expr}"
        )

    def close(self) -> None:
        with self._lock:
            self._closed = True
            handles, self._handles = self._handles, []
        for h in handles:
            h.close()

    def __enter__(self) -> InProcessTransport:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ---------------------------------------------------------------- Zenoh

# Sessions still open at interpreter exit. zenoh-python runs each Python callback on a
# non-daemon thread, which threading._shutdown joins forever unless the session is closed
# first; threading's own atexit hook runs before that join (the atexit module runs after).
_LIVE_SESSIONS: set[Any] = set()
_LIVE_LOCK = threading.Lock()
_EXIT_HOOK = False


def _close_live_sessions() -> None:
    with _LIVE_LOCK:
        sessions = list(_LIVE_SESSIONS)
        _LIVE_SESSIONS.clear()
    for s in sessions:
        try:
            s.close()
        except Exception:
            pass


def _register_exit_hook() -> None:
    global _EXIT_HOOK
    if _EXIT_HOOK:
        return
    _EXIT_HOOK = True
    register = getattr(threading, "_register_atexit", None)
    try:
        if register is None:
            raise RuntimeError("no threading._register_atexit")
        register(_close_live_sessions)
    except RuntimeError:  # missing, or already shutting down: the atexit module is the next best
        import atexit

        atexit.register(_close_live_sessions)


def _endpoints(v: str | Iterable[str] | None) -> list[str]:
    if v is None:
        return []
    if isinstance(v, str):
        return [e.strip() for e in v.split(",") if e.strip()]
    return [str(e) for e in v]


class ZenohTransport:
    """A Zenoh session as a ``Transport``.

    ``mode``: "peer" (the learner: listens; peers connect to each other) or "client" (actors:
    connect to a peer or router) or "router". ``listen`` / ``connect``: endpoint lists such as
    ``["tcp/127.0.0.1:7447"]`` (a comma-separated string works too). Multicast scouting is
    always off and nothing listens unless ``listen`` says so.

    The session opens on first use (or ``open()``), in the calling process; using it from a
    forked child raises ``TransportError``. An unopened transport pickles (its config only),
    so it can be handed to a ``spawn``-started process. If the session cannot be opened
    (nothing listens at ``connect``, or the listener rejected our credentials: Zenoh reports
    both the same way), ``open`` logs "cannot reach ENDPOINT, retrying in Xs", retries with
    exponential backoff (``retry_initial_s`` doubling to ``retry_max_s``) for up to
    ``connect_deadline_s`` and then raises ``TransportError`` naming the endpoints. Once
    connected, Zenoh itself reconnects (about 1-2 s after a listener restarts).

    Authentication (Zenoh usrpwd): the listening side gives ``dictionary_file``, a text file
    of ``user:password`` lines; the connecting side gives ``user`` and ``password``. A peer
    without credentials, or with wrong ones, cannot open a link to it.

    TLS: ``tls`` is passed through to Zenoh's ``transport/link/tls`` section, e.g.
    ``{"root_ca_certificate": "ca.pem", "listen_certificate": "cert.pem",
    "listen_private_key": "key.pem", "enable_mtls": False, "connect_certificate": ...,
    "connect_private_key": ..., "verify_name_on_connect": True}``, with ``tls/HOST:PORT``
    endpoints. ``config_overrides``: further Zenoh config entries, path -> JSON value
    (e.g. ``{"transport/link/tx/queue/congestion_control/block/wait_before_close":
    10_000_000}``: with BLOCK, Zenoh 1.10 closes a link whose queue stays full for 5 s).

    ``put`` uses a publisher per (key, block, express), declared on first use and cached:
    congestion control BLOCK when ``block`` else DROP.
    """

    MAX_PUBLISHERS = 1024  # cached publishers; beyond that puts go through session.put

    def __init__(
        self,
        mode: str = "peer",
        listen: str | Iterable[str] | None = (),
        connect: str | Iterable[str] | None = (),
        *,
        user: str | None = None,
        password: str | None = None,
        dictionary_file: str | os.PathLike | None = None,
        tls: Mapping[str, Any] | None = None,
        connect_deadline_s: float = 30.0,
        retry_initial_s: float = 0.5,
        retry_max_s: float = 5.0,
        config_overrides: Mapping[str, Any] | None = None,
    ):
        if mode not in ("peer", "client", "router"):
            raise ValueError(f"mode must be peer, client or router, not {mode!r}")
        if (user is None) != (password is None):
            raise ValueError("user and password go together")
        self.mode = mode
        self.listen = _endpoints(listen)
        self.connect = _endpoints(connect)
        if mode == "client" and not self.connect:
            raise ValueError("a client needs at least one connect endpoint")
        self.user, self.password = user, password
        self.dictionary_file = None if dictionary_file is None else os.fspath(dictionary_file)
        self.tls = dict(tls or {})
        self.connect_deadline_s = float(connect_deadline_s)
        self.retry_initial_s = float(retry_initial_s)
        self.retry_max_s = float(retry_max_s)
        self.config_overrides = dict(config_overrides or {})
        self._init_runtime()

    def _init_runtime(self) -> None:
        self._session: Any = None
        self._pid: int | None = None
        self._lock = threading.RLock()
        self._publishers: dict[tuple[str, bool, bool], Any] = {}
        self._handles: list[Handle] = []
        self._closed = False

    def _track(self, obj: Any, what: str) -> Handle:
        # Zenoh undeclares a token when its Python object is dropped: the transport keeps
        # every declared object until its handle or the transport is closed
        h = Handle(obj.undeclare, what)
        with self._lock:
            self._handles = [x for x in self._handles if not x.closed]
            self._handles.append(h)
        return h

    # pickling: config only, and only before the session exists
    def __getstate__(self) -> dict[str, Any]:
        if self._session is not None:
            raise TypeError("an open ZenohTransport cannot be pickled; pass it unopened")
        return {
            k: v
            for k, v in self.__dict__.items()
            if k not in ("_session", "_pid", "_lock", "_publishers", "_handles", "_closed")
        }

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._init_runtime()

    def __repr__(self) -> str:
        return (
            f"ZenohTransport(mode={self.mode!r}, listen={self.listen}, "
            f"connect={self.connect}, user={self.user!r})"
        )

    def zenoh_config(self) -> Any:
        """The ``zenoh.Config`` this transport opens with."""
        import zenoh

        entries: dict[str, Any] = {
            "mode": self.mode,
            "scouting/multicast/enabled": False,
            "listen/endpoints": self.listen,
            "connect/endpoints": self.connect,
        }
        if self.connect:
            # fail fast at open (default: a peer waits forever); we retry with backoff
            entries["connect/exit_on_failure"] = True
            entries["connect/timeout_ms"] = 0
        if self.user is not None:
            entries["transport/auth/usrpwd/user"] = self.user
            entries["transport/auth/usrpwd/password"] = self.password
        if self.dictionary_file is not None:
            entries["transport/auth/usrpwd/dictionary_file"] = self.dictionary_file
        for k, v in self.tls.items():
            entries[f"transport/link/tls/{k}"] = v
        entries.update(self.config_overrides)
        cfg = zenoh.Config()
        for path, value in entries.items():
            try:
                cfg.insert_json5(path, json.dumps(value))
            except zenoh.ZError as e:
                raise ValueError(f"bad Zenoh config entry {path} = {value!r}: {e}") from None
        return cfg

    def _where(self) -> str:
        if self.connect:
            return ", ".join(self.connect)
        return ", ".join(self.listen) or "(no endpoints)"

    def open(self) -> ZenohTransport:
        """Open the session now (idempotent); see the class docstring for the retries."""
        self._session_or_open()
        return self

    def _session_or_open(self) -> Any:
        with self._lock:
            if self._closed:
                raise TransportError("transport is closed")
            if self._session is not None:
                if os.getpid() != self._pid:
                    raise TransportError(
                        f"Zenoh session opened in pid {self._pid} used in pid {os.getpid()}: "
                        "a session does not survive fork(); create the transport in the "
                        "process that uses it (multiprocessing start method 'spawn')"
                    )
                return self._session
            self._session = self._open_with_retry()
            self._pid = os.getpid()
            with _LIVE_LOCK:
                _LIVE_SESSIONS.add(self._session)
            _register_exit_hook()
            return self._session

    def _open_with_retry(self) -> Any:
        import zenoh

        what = "reach" if self.connect else "listen on"
        deadline = time.monotonic() + self.connect_deadline_s
        delay = self.retry_initial_s
        attempts = 0
        while True:
            attempts += 1
            try:
                return zenoh.open(self.zenoh_config())
            except zenoh.ZError as e:
                left = deadline - time.monotonic()
                if left <= 0:
                    hint = (
                        " (nothing listening there, or it rejected our credentials)"
                        if self.connect
                        else " (address in use or not local?)"
                    )
                    raise TransportError(
                        f"cannot {what} {self._where()} after {attempts} attempts in "
                        f"{self.connect_deadline_s:g}s{hint}: {e}"
                    ) from None
                wait = min(delay, left)
                logger.warning("cannot %s %s, retrying in %.1fs", what, self._where(), wait)
                time.sleep(wait)
                delay = min(delay * 2, self.retry_max_s)

    def _zcall(self, what: str, fn: Callable[[Any], Any]) -> Any:
        """``fn(session)``, with Zenoh's errors as TransportError (callers never see Zenoh)."""
        import zenoh

        s = self._session_or_open()
        try:
            return fn(s)
        except zenoh.ZError as e:
            raise TransportError(f"cannot {what}: {e}") from None

    def peers(self) -> list[str]:
        """Zenoh ids of the routers and peers this session is connected to right now."""
        s = self._session_or_open()
        info = s.info
        return [str(z) for z in list(info.routers_zid()) + list(info.peers_zid())]

    def put(self, key: str, data: bytes, *, block: bool = True, express: bool = False) -> None:
        import zenoh

        payload = _as_bytes(data)
        s = self._session_or_open()
        cc = zenoh.CongestionControl.BLOCK if block else zenoh.CongestionControl.DROP
        k = (key, bool(block), bool(express))
        with self._lock:
            pub = self._publishers.get(k)
            if pub is None:
                check_key_expr(key)
                if len(self._publishers) < self.MAX_PUBLISHERS:
                    try:
                        pub = self._publishers[k] = s.declare_publisher(
                            key, congestion_control=cc, express=bool(express)
                        )
                    except zenoh.ZError as e:
                        raise TransportError(f"cannot publish on {key}: {e}") from None
        try:
            if pub is not None:
                pub.put(payload)
            else:
                s.put(key, payload, congestion_control=cc, express=bool(express))
        except zenoh.ZError as e:
            raise TransportError(f"put on {key} failed: {e}") from None

    def subscribe(self, key_expr: str, callback: DataCallback) -> Handle:
        import zenoh

        put_kind = zenoh.SampleKind.PUT

        def on_sample(sample: Any) -> None:
            if sample.kind == put_kind:
                _safe_call(
                    callback,
                    str(sample.key_expr),
                    sample.payload.to_bytes(),
                    what=f"subscriber on {key_expr}",
                )

        check_key_expr(key_expr)
        sub = self._zcall(
            f"subscribe to {key_expr}", lambda s: s.declare_subscriber(key_expr, on_sample)
        )
        return self._track(sub, f"subscriber {key_expr}")

    def declare_queryable(self, key: str, handler: QueryHandler) -> Handle:
        # reply on our own key when it is concrete (it intersects the query by construction)
        concrete = "*" not in key

        def on_query(query: Any) -> None:
            try:
                data = _safe_call(handler, what=f"queryable {key}")
                if data is not None:
                    # (1.10 ignores congestion_control on replies: don't pass it)
                    query.reply(key if concrete else query.key_expr, _as_bytes(data))
            except Exception:
                logger.exception("reply to a query on %s failed", key)
            finally:
                query.drop()  # finalise now, or the querier waits for its timeout

        check_key_expr(key)
        q = self._zcall(
            f"declare a queryable on {key}", lambda s: s.declare_queryable(key, on_query)
        )
        return self._track(q, f"queryable {key}")

    def get(self, key: str, timeout_s: float) -> bytes | None:
        check_key_expr(key)

        def first_ok(s: Any) -> bytes | None:
            # iterating blocks until a reply, the end of replies, or the timeout
            for reply in s.get(key, timeout=float(timeout_s)):
                ok = reply.ok
                if ok is not None:
                    return ok.payload.to_bytes()
            return None

        return self._zcall(f"get {key}", first_ok)

    def liveliness_token(self, key: str) -> Handle:
        check_key_expr(key)
        tok = self._zcall(f"declare a token on {key}", lambda s: s.liveliness().declare_token(key))
        return self._track(tok, f"token {key}")

    def watch_liveliness(self, key_expr: str, on_change: LivelinessCallback) -> Handle:
        import zenoh

        put_kind = zenoh.SampleKind.PUT

        def on_sample(sample: Any) -> None:
            _safe_call(
                on_change,
                str(sample.key_expr),
                sample.kind == put_kind,
                what=f"liveliness watcher {key_expr}",
            )

        check_key_expr(key_expr)
        sub = self._zcall(
            f"watch liveliness on {key_expr}",
            lambda s: s.liveliness().declare_subscriber(key_expr, on_sample, history=True),
        )
        return self._track(sub, f"liveliness watcher {key_expr}")

    def close(self) -> None:
        """Close the session (undeclares everything; peers see our tokens disappear)."""
        with self._lock:
            self._closed = True
            s, self._session = self._session, None
            self._publishers.clear()
            handles, self._handles = self._handles, []
        for h in handles:
            h._forget()  # the session's close undeclares them all
        if s is None:
            return
        with _LIVE_LOCK:
            _LIVE_SESSIONS.discard(s)
        if self._pid == os.getpid():  # a forked child must not touch the parent's session
            try:
                s.close()
            except Exception:
                logger.debug("closing the Zenoh session failed", exc_info=True)

    def __enter__(self) -> ZenohTransport:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ---------------------------------------------------------------- factory

_ZENOH_KEYS = (
    "mode",
    "listen",
    "connect",
    "user",
    "password",
    "dictionary_file",
    "tls",
    "connect_deadline_s",
    "retry_initial_s",
    "retry_max_s",
    "config_overrides",
)
_INPROC_KEYS = ("hub",)


def make_transport(cfg: Mapping[str, Any] | None = None) -> InProcessTransport | ZenohTransport:
    """A transport from a plain dict: ``{"kind": "inproc", "hub": NAME}`` or ``{"kind":
    "zenoh", "mode", "listen", "connect", "user", "password", "dictionary_file", "tls", ...}``
    (keyword arguments of ``ZenohTransport``). None values mean "default"; keys of the other
    kind are ignored; unknown keys are a ValueError naming them. Nothing is opened here."""
    cfg = dict(cfg or {})
    kind = cfg.pop("kind", None) or "zenoh"
    unknown = sorted(set(cfg) - set(_ZENOH_KEYS) - set(_INPROC_KEYS))
    if unknown:
        raise ValueError(f"unknown transport config key(s): {', '.join(unknown)}")
    if kind == "inproc":
        hub = cfg.get("hub")
        return InProcessTransport(hub if hub is not None else "default")
    if kind == "zenoh":
        kw = {k: cfg[k] for k in _ZENOH_KEYS if cfg.get(k) is not None}
        return ZenohTransport(**kw)
    raise ValueError(f"transport kind must be 'inproc' or 'zenoh', not {kind!r}")
