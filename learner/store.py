"""The Q replay on disk (``replay.persist``): every episode the replay takes is appended
once, so a learner that is killed comes back holding the episodes it had.

``run_dir/replay/seg-<id of its first episode, 12 digits>.rpl``, oldest first by name::

    segment = b"DDFGRPL1" | u32 n | u32 crc32(layout) | layout (n bytes of JSON)
              | record | record | ...
    layout  = [[field, rows beyond T, numpy dtype, row shape], ...]: the replay's storage
              arrays (``EpisodeReplay.slot_fields``) in the order records hold them
    record  = b"EPIS" | u32 n | u32 crc32(payload) | payload (n bytes)
    payload = HEAD (id, T, terminated, weights_version, the replay's running reward
              moments once it took the episode) | each field's T + extra rows, raw

The arrays are the replay's own compact form (uint8 observations where the env's are,
bit-packed adjacency), little-endian as numpy keeps them here. A writer thread appends the
records, one ``writev`` each, so a killed learner leaves whole records and at most one torn
one at the end. A segment holds ``segment_episodes``; when a new one starts, the oldest
are removed while the others still hold ``capacity`` episodes (the ring on disk).

Loading (a restarted or resumed learner) reads the segments oldest first into the replay:
a torn tail is cut to its last whole record, a segment whose header or a record fails its
checksum is set aside (renamed ``*.damaged``) and skipped; each is reported to
``on_damage(what, detail)``.
"""

from __future__ import annotations

import json
import logging
import os
import queue
import struct
import threading
import time
import zlib
from collections.abc import Callable
from pathlib import Path

import numpy as np

log = logging.getLogger("ddfg.learner")

SEGMENT_MAGIC = b"DDFGRPL1"
SEGMENT_HEAD = struct.Struct("<8sII")  # magic, layout length, crc32(layout)
RECORD_HEAD = struct.Struct("<4sII")  # magic, payload length, crc32(payload)
RECORD_MAGIC = b"EPIS"
# id, T, terminated, (pad), weights_version, reward moments (count, mean, m2)
EPISODE_HEAD = struct.Struct("<qiB3xqqdd")
QUEUE_EPISODES = 64  # episodes waiting for the writer; beyond it insert blocks
BLOCK_S = 5.0  # how long an insert waits on a full queue before it drops (and counts)
TORN, CORRUPT = "replay_segment_torn", "replay_segment_corrupt"


def default_segment_episodes(capacity: int) -> int:
    """About 16 segments per ring, at most 256 episodes each."""
    return max(1, min(256, -(-capacity // 16)))


def _report(what: str, detail: str) -> None:
    log.warning("damaged state (%s): %s", what, detail)


class ReplayStore:
    """The on-disk ring of an ``EpisodeReplay``: ``load()`` it back, then ``attach()``
    to append each episode the replay takes; ``error`` holds the writer's OSError (a
    full disk), for the caller's thread to raise; ``close()`` writes what is queued."""

    def __init__(
        self,
        root: str | Path,
        replay,
        *,
        segment_episodes: int | None = None,
        queue_episodes: int = QUEUE_EPISODES,
        block_s: float = BLOCK_S,
        on_damage: Callable[[str, str], None] = _report,
        metrics=None,
    ):
        self.root, self.replay = Path(root), replay
        self.segment_episodes = segment_episodes or default_segment_episodes(replay.capacity)
        self.block_s, self.on_damage, self.metrics = block_s, on_damage, metrics
        self.fields = replay.slot_fields()
        self.layout = json.dumps(
            [[k, extra, dt.str, list(shape)] for k, extra, dt, shape in self.fields]
        ).encode()
        self.queue: queue.Queue = queue.Queue(maxsize=queue_episodes)
        self.segments: list[list] = []  # [first id, episodes, path], oldest first
        self.error: OSError | None = None  # the writer's (a full disk): the caller raises it
        self.written = self.dropped = self.unwritten = 0
        self.bytes_written = 0
        self.load_s = 0.0  # how long load() took
        self._fd: int | None = None
        self._abandon = False
        self._thread: threading.Thread | None = None
        self._last_drop_log = -1e9

    # --- loading ---

    def load(self) -> int:
        """Read the segments into the replay (emptied first when there are any); returns
        the episodes read. The replay then holds the newest ``capacity`` of them, in
        order, with the reward moments it had when it took the newest."""
        t = time.perf_counter()
        self.root.mkdir(parents=True, exist_ok=True)
        paths = sorted(self.root.glob("seg-*.rpl"))
        rp, n, moments = self.replay, 0, None
        if paths:
            rp.size = rp.pos = 0
        for path in paths:
            got = self._load_segment(path)
            if got is None:
                continue
            count, last_moments = got
            if count:
                n, moments = n + count, last_moments
            self.segments.append([_first_id(path), count, path])
        if moments is not None:
            rp.r_count, rp.r_mean, rp.r_m2 = moments
        self.load_s = time.perf_counter() - t
        return n

    def _load_segment(self, path: Path):
        """(episodes read, the last one's reward moments) or None if set aside."""
        data = path.read_bytes()
        view = memoryview(data)
        bad = self._check_header(data)
        if bad:
            self._set_aside(path, bad)
            return None
        off = SEGMENT_HEAD.size + len(self.layout)
        payloads = []
        while off < len(data):
            if len(data) - off < RECORD_HEAD.size:
                break  # torn within a record's head
            magic, n, crc = RECORD_HEAD.unpack_from(data, off)
            if magic != RECORD_MAGIC:
                self._set_aside(path, f"no record at byte {off}")
                return None
            end = off + RECORD_HEAD.size + n
            if end > len(data):
                break  # torn: the record runs past the end
            payload = view[off + RECORD_HEAD.size : end]
            if zlib.crc32(payload) != crc:
                self._set_aside(path, f"the record at byte {off} fails its checksum")
                return None
            payloads.append(payload)
            off = end
        if off < len(data):
            os.truncate(path, off)
            self.on_damage(
                TORN,
                f"{path} ends in a torn record: cut to its last whole episode "
                f"({len(payloads)} kept, {len(data) - off} bytes dropped)",
            )
        arrays = []
        for payload in payloads:
            ep = self._parse(payload)
            if ep is None:
                self._set_aside(path, "a record does not match the replay's layout")
                return None
            arrays.append(ep)
        moments = None
        for ep_id, T, term, version, mom, parts in arrays:
            self.replay.put_stored(parts, T, term, version, ep_id)
            moments = mom
        return len(arrays), moments

    def _check_header(self, data: bytes) -> str:
        if len(data) < SEGMENT_HEAD.size:
            return "too short for a segment header"
        magic, n, crc = SEGMENT_HEAD.unpack_from(data)
        layout = data[SEGMENT_HEAD.size : SEGMENT_HEAD.size + n]
        if magic != SEGMENT_MAGIC or len(layout) != n or zlib.crc32(layout) != crc:
            return "its header fails its checksum"
        if layout != self.layout:
            return f"its layout is not this replay's ({layout[:200]!r})"
        return ""

    def _parse(self, payload: memoryview):
        ep_id, T, term, version, r_count, r_mean, r_m2 = EPISODE_HEAD.unpack_from(payload)
        if not 1 <= T <= self.replay.spec.episode_limit:
            return None
        off, parts = EPISODE_HEAD.size, []
        for _, extra, dt, shape in self.fields:
            count = (T + extra) * int(np.prod(shape, dtype=np.int64))
            if off + count * dt.itemsize > len(payload):
                return None
            parts.append(np.frombuffer(payload, dt, count, off).reshape(T + extra, *shape))
            off += count * dt.itemsize
        if off != len(payload):
            return None
        return ep_id, T, bool(term), version, (r_count, r_mean, r_m2), parts

    def _set_aside(self, path: Path, why: str) -> None:
        aside = path.with_name(path.name + ".damaged")
        os.replace(path, aside)
        self.on_damage(CORRUPT, f"{path}: {why}; skipped (kept as {aside.name})")

    # --- appending ---

    def attach(self) -> None:
        """Start the writer and append every episode the replay takes from now on. A
        replay that holds episodes the store lacks (a checkpoint's, from before the store)
        is written first."""
        if not self.segments and len(self.replay):
            rp = self.replay
            for k in range(len(rp)):
                self._on_insert((rp.pos - len(rp) + k) % rp.capacity)
        self.replay.on_insert = self._on_insert
        self._thread = threading.Thread(target=self._run, name="replay-store", daemon=True)
        self._thread.start()

    def _on_insert(self, slot: int) -> None:
        """On the update path: copy the slot (its bytes in one buffer) and queue it."""
        if self.error is not None or self._abandon:
            self.unwritten += 1
            return
        rp = self.replay
        arrays = rp.slot_arrays(slot)
        head = EPISODE_HEAD.pack(
            int(rp.ids[slot]),
            int(rp.lengths[slot]),
            int(rp.terminated[slot]),
            int(rp.weights_version[slot]),
            int(rp.r_count),
            float(rp.r_mean),
            float(rp.r_m2),
        )
        payload = bytearray(len(head) + sum(a.nbytes for a in arrays))
        payload[: len(head)] = head
        mv, off = memoryview(payload), len(head)
        for a in arrays:
            if a.nbytes:  # (a zero-size array, e.g. no factors, has no bytes to cast)
                mv[off : off + a.nbytes] = memoryview(np.ascontiguousarray(a)).cast("B")
            off += a.nbytes
        try:
            self.queue.put((int(rp.ids[slot]), payload), timeout=self.block_s)
        except queue.Full:
            self._drop()

    def _drop(self) -> None:
        self.dropped += 1
        if self.metrics is not None:
            self.metrics.store_dropped.inc()
        now = time.monotonic()
        if now - self._last_drop_log >= 60.0:
            self._last_drop_log = now
            log.warning(
                "replay store: the writer is %.0f s behind (queue of %d full); an episode "
                "is not on disk [%d so far]",
                self.block_s,
                self.queue.maxsize,
                self.dropped,
            )

    def _run(self) -> None:
        while True:
            item = self.queue.get()
            if item is None:
                break
            if self.error is not None or self._abandon:
                self.unwritten += 1
                continue
            try:
                self._write(*item)
            except OSError as e:
                self.error = e
                self.unwritten += 1
                self._close_fd(sync=False)
        self._close_fd(sync=not self._abandon and self.error is None)

    def _write(self, ep_id: int, payload: bytearray) -> None:
        if self._fd is None or self.segments[-1][1] >= self.segment_episodes:
            self._rotate(ep_id)
        head = RECORD_HEAD.pack(RECORD_MAGIC, len(payload), zlib.crc32(payload))
        _write_all(self._fd, head, payload)
        self.segments[-1][1] += 1
        self.written += 1
        self.bytes_written += len(head) + len(payload)

    def _rotate(self, first_id: int) -> None:
        """Close the segment being written and start one at ``first_id``; drop the oldest
        while the others hold ``capacity`` episodes."""
        self._close_fd(sync=True)
        path = self.root / f"seg-{first_id:012d}.rpl"
        self.segments.append([first_id, 0, path])
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_APPEND, 0o644)
        self._fd = fd
        head = SEGMENT_HEAD.pack(SEGMENT_MAGIC, len(self.layout), zlib.crc32(self.layout))
        _write_all(fd, head, self.layout)
        cap = self.replay.capacity
        while len(self.segments) > 2 and sum(s[1] for s in self.segments[1:-1]) >= cap:
            _, _, old = self.segments.pop(0)
            old.unlink(missing_ok=True)
            for aside in self.root.glob("seg-*.rpl.damaged"):  # older than what is kept
                if _first_id(aside) < self.segments[0][0]:
                    aside.unlink(missing_ok=True)

    def _close_fd(self, *, sync: bool) -> None:
        if self._fd is None:
            return
        fd, self._fd = self._fd, None
        try:
            if sync:
                os.fsync(fd)
        finally:
            os.close(fd)

    # --- the caller's side ---

    def writing(self) -> Path:
        """The segment being written (the store's folder before the first)."""
        return self.segments[-1][2] if self.segments else self.root

    def queued(self) -> int:
        return self.queue.qsize()

    def episodes_on_disk(self) -> int:
        return sum(s[1] for s in self.segments)

    def close(self, timeout_s: float = 60.0, *, abandon: bool = False) -> None:
        """Write what is queued (``abandon``: drop it: the run stops on a write error),
        then close the segment."""
        if self._thread is None:
            return
        self._abandon = abandon
        try:
            self.queue.put(None, timeout=timeout_s)
        except queue.Full:
            self._abandon = True
        self._thread.join(timeout=timeout_s)
        self._thread = None
        self.replay.on_insert = None


def _write_all(fd: int, *parts) -> None:
    total = sum(len(p) for p in parts)
    n = os.writev(fd, parts)
    if n < total:  # a short write (the disk is filling up): the rest, or the error
        rest = memoryview(b"".join(bytes(p) for p in parts))[n:]
        while len(rest):
            rest = rest[os.write(fd, rest) :]


def _first_id(path: Path) -> int:
    try:
        return int(path.name.split(".", 1)[0].split("-", 1)[1])
    except (IndexError, ValueError):
        return -1
