"""launch.lifecycle's reaper: when its parent dies, it ends what the parent started, including
processes those started after its last snapshot (a raylet spawning workers as its driver
dies)."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# The child: ignores SIGTERM and, once its parent is gone (after the reaper's last
# snapshot), starts a grandchild and writes its pid to the file argv[2].
CHILD = """
import os, signal, subprocess, sys, time
signal.signal(signal.SIGTERM, signal.SIG_IGN)
parent = int(sys.argv[1])
while os.getppid() == parent:
    time.sleep(0.01)
g = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)"])
open(sys.argv[2] + ".tmp", "w").write(str(g.pid))
os.rename(sys.argv[2] + ".tmp", sys.argv[2])
time.sleep(120)
"""

# The parent: starts a reaper and the child, prints both pids and dies.
PARENT = """
import os, subprocess, sys, time
quiet = dict(stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
code = "from launch.lifecycle import _reaper_main; "
code += f"_reaper_main({os.getpid()}, 'test', every_s=0.5, grace_s=1.0)"
reaper = subprocess.Popen([sys.executable, "-c", code], start_new_session=True, **quiet)
child = subprocess.Popen([sys.executable, "-c", sys.argv[1], str(os.getpid()), sys.argv[2]],
                         **quiet)
time.sleep(1.5)  # the reaper has seen the child in a snapshot
print(reaper.pid, child.pid, flush=True)
os._exit(0)
"""


def alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] not in ("Z", "X")
    except OSError:
        return False


def reap(parent: str, child: str, pidfile: Path, *extra: str) -> tuple[bool, bool | None]:
    """Run ``parent`` (it starts a reaper and ``child`` and dies), wait up to 15 s for the
    pid the child's late process writes to ``pidfile`` and for both to end; returns
    (child alive, late process alive or None if it never started). Kills what is left."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    out = subprocess.run(
        [sys.executable, "-c", parent, child, str(pidfile), *extra],
        capture_output=True, text=True, timeout=60, env=env,
    )  # fmt: skip
    reaper, kid = (int(x) for x in out.stdout.split())
    late = None
    try:
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline and late is None:
            late = int(pidfile.read_text()) if pidfile.exists() else None
            time.sleep(0.02)
        if late is None:
            return alive(kid), None
        while time.monotonic() < deadline and (alive(kid) or alive(late)):
            time.sleep(0.1)
        return alive(kid), alive(late)
    finally:
        for p in (kid, late, reaper):
            if p is not None and alive(p):
                os.kill(p, 9)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the reaper is Linux-only")
def test_the_reaper_ends_a_grandchild_born_after_its_last_snapshot(tmp_path):
    child, grand = reap(PARENT, CHILD, tmp_path / "grandchild.pid")
    assert grand is not None, "the child never started its grandchild"
    assert not child, "the reaper left the child it saw"
    assert not grand, "the reaper left the grandchild born after its snapshot"


# The child, for the session-dir sweep: once its parent is gone and the reaper's SIGTERM
# has come (it survives that one), it double-forks an orphan that holds a file under the
# directory argv[3] and writes its pid to argv[2] once re-parented: no process the reaper
# ever saw is its ancestor any more (a Ray agent spawned as raylet dies).
ORPHANING_CHILD = """
import os, signal, sys, time
termed = []
signal.signal(signal.SIGTERM, lambda *a: termed.append(1))
parent = int(sys.argv[1])
while os.getppid() == parent or not termed:
    time.sleep(0.01)
mid = os.fork()
if mid == 0:
    if os.fork() == 0:
        held = open(os.path.join(sys.argv[3], "session.log"), "w")
        while os.getppid() == mid:
            time.sleep(0.01)
        open(sys.argv[2] + ".tmp", "w").write(str(os.getpid()))
        os.rename(sys.argv[2] + ".tmp", sys.argv[2])
        time.sleep(120)
    os._exit(0)
os.waitpid(mid, 0)
time.sleep(120)
"""

# The parent as above, its reaper also watching the directory argv[3].
SWEEPING_PARENT = PARENT.replace(
    'grace_s=1.0)"', 'grace_s=1.5, also_under={sys.argv[3]!r})"'
).replace("str(os.getpid()), sys.argv[2]]", "str(os.getpid()), sys.argv[2], sys.argv[3]]")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the reaper is Linux-only")
def test_the_reaper_ends_an_orphan_holding_a_file_in_the_dir_it_watches(tmp_path):
    """An orphan no snapshot saw as a descendant is still ended when it holds a file in
    the directory the reaper was given (a local Ray instance's session dir)."""
    session = tmp_path / "session"
    session.mkdir()
    assert "also_under=" in SWEEPING_PARENT and "sys.argv[3]]" in SWEEPING_PARENT
    child, orphan = reap(SWEEPING_PARENT, ORPHANING_CHILD, tmp_path / "orphan.pid", str(session))
    assert orphan is not None, "the child never started its orphan"
    assert not child, "the reaper left the child it saw"
    assert not orphan, "the reaper left the orphan holding a file in its dir"
