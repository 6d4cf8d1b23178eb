"""What cluster-test.sh reads inside the containers (`docker exec <c> python /cluster/probe.py
...`), one JSON line each; nothing leaves the container's own loopback.

  probe.py metrics        the head's learner: /metrics on 127.0.0.1:9100 (null when it does
                          not answer) and the pid in /tmp/ddfg-train.pid (head.sh's learner)
  probe.py actors         the actor processes on this node: Ray's worker processes of the
                          DDFGActor class (titled "ray::DDFGActor.run" by Ray while it runs
                          the actor, "ddfg actor K run=ID" where our title stays)
  probe.py resumed DIR    the last "resumed" line of DIR/metrics.jsonl (null when none)
"""

from __future__ import annotations

import json
import os
import re
import sys
import urllib.request

WANT = (
    "ddfg_learner_updates_total",
    "ddfg_actors_alive",
    "ddfg_episodes_received_total",
    "ddfg_weights_version",
    'ddfg_replay_episodes{buffer="q"}',
    "ddfg_replay_first_id",
    "ddfg_replay_last_id",
    "ddfg_replay_store_queue",
)


def metrics() -> dict:
    out: dict = {"pid": None, "metrics": None}
    try:
        with open("/tmp/ddfg-train.pid") as f:
            out["pid"] = int(f.read().strip())
    except (OSError, ValueError):
        pass
    try:
        with urllib.request.urlopen("http://127.0.0.1:9100/metrics", timeout=5) as r:
            text = r.read().decode()
    except OSError:
        return out
    values = {}
    for line in text.splitlines():
        m = re.fullmatch(r"(\S+?(?:\{[^}]*\})?) (\S+)", line)
        if m and m.group(1) in WANT:
            values[m.group(1)] = float(m.group(2))
    out["metrics"] = values
    return out


def actors() -> dict:
    titles = []
    for p in os.listdir("/proc"):
        if not p.isdigit():
            continue
        try:
            with open(f"/proc/{p}/cmdline", "rb") as f:
                cmd = f.read().replace(b"\0", b" ").decode(errors="replace").strip()
        except OSError:
            continue
        if cmd.startswith(("ddfg actor ", "ray::DDFGActor")):
            titles.append(cmd)
    return {"n": len(titles), "titles": sorted(titles)}


def resumed(run_dir: str) -> dict:
    last = None
    try:
        with open(os.path.join(run_dir, "metrics.jsonl")) as f:
            for line in f:
                if '"resumed"' in line:
                    last = json.loads(line)
    except OSError:
        pass
    return {"resumed": last}


if __name__ == "__main__":
    what = sys.argv[1]
    res = {"metrics": metrics, "actors": actors}.get(what)
    print(json.dumps(res() if res else resumed(sys.argv[2])))
