"""The ``ddfg`` command line: train, eval, plot (and the service roles as they land)."""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

import yaml

from ddfg import config as C


def _config_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", help="YAML file merged over the defaults")
    p.add_argument("overrides", nargs="*", metavar="key=value", help="e.g. env.penalty=-1.5")


def _run_config(args, check=None) -> C.Config:
    """The run's config: new (refusing an existing run dir) or resumed from run.dir.
    ``check(cfg)`` runs before a new run directory is made (a refused start leaves none)."""
    from launch.local import prepare_run

    cfg = C.load_config(args.config, args.overrides)
    resume = bool(getattr(args, "resume", False))
    if getattr(args, "auto_resume", False) and cfg.run.dir is not None:
        resume = (Path(cfg.run.dir) / "config.yaml").exists()
    if resume:
        if cfg.run.dir is None:
            raise C.ConfigError("--resume needs run.dir=DIR (the run to continue)")
        base = C.Config()
        base.run.dir = cfg.run.dir
        # the stored config is the base; only what is given now goes over it
        cfg = prepare_run(base, resume=True, config_file=args.config, overrides=args.overrides)
        if check is not None:
            check(cfg)
    else:
        if check is not None:
            check(cfg)
        from ddfg.envs.registry import env_spec

        env_spec(cfg)  # an env that cannot be built fails here, before run.dir is written
        cfg = prepare_run(cfg, resume=False)
    args.resume = resume
    return cfg


def _fail(e: Exception) -> int:
    """A service that cannot run (endpoint unreachable, port taken, no learner): one line."""
    print(f"ddfg: error: {e}", file=sys.stderr)
    return 1


def _check_learner_ports(cfg: C.Config) -> None:
    from launch.lifecycle import check_metrics_port, check_ports

    # local mode serves /metrics too, but listens on no transport endpoint
    (check_metrics_port if cfg.run.mode == "local" else check_ports)(cfg)
    if cfg.learner.device != "cpu" and cfg.run.mode != "ray":  # (a Ray learner: its node's)
        from learner.learner import learner_device

        learner_device(cfg.learner.device)  # no GPU here: say so before any run dir exists


def cmd_train(args) -> int:
    cfg = _run_config(args, check=_check_learner_ports)
    code = None
    try:
        code = _train(cfg, args)
        return code
    finally:
        from launch.processes import initial_env_steps
        from launch.progress import run_summary

        print(run_summary(cfg.run.dir), file=sys.stderr, flush=True)
        done = initial_env_steps(cfg)
        if code != 0 and done < cfg.run.total_env_steps:  # a failure must not read as a finish
            print(
                f"ddfg: the run stopped at {done:,} of {cfg.run.total_env_steps:,} env steps"
                + (f" (exit code {code})" if code is not None else "")
                + f"; continue it with: ddfg train --resume run.dir={cfg.run.dir}",
                file=sys.stderr,
                flush=True,
            )


def _train(cfg: C.Config, args) -> int:
    mode = cfg.run.mode
    if mode == "local":
        import signal

        from launch.local import train_local

        def on_term(signum, frame):  # SIGTERM like Ctrl-C: the checkpoint is written
            raise KeyboardInterrupt

        signal.signal(signal.SIGTERM, on_term)

        try:
            res = train_local(cfg, resume=args.resume, prepared=True)
        except OSError as e:  # a full disk (StateWriteError): one line
            return _fail(e)
        print(json.dumps(res, sort_keys=True))
        return 0
    if mode == "processes":
        from launch.processes import train_processes

        try:
            return train_processes(cfg, resume=args.resume)
        except OSError as e:
            return _fail(e)
    from launch.ray_cluster import train_ray

    return train_ray(cfg, resume=args.resume, address=args.ray_address)


def cmd_learner(args) -> int:
    from launch.lifecycle import check_ports, set_title, stop_on_signals
    from learner.service import run_learner

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    cfg = _run_config(args, check=check_ports)
    set_title("learner", cfg.run.id)
    stop = stop_on_signals()
    try:
        res = run_learner(cfg, resume=args.resume, stop=stop)
    except OSError as e:  # TransportError (cannot listen), metrics port taken meanwhile
        return _fail(e)
    print(json.dumps(res, sort_keys=True))
    return 0


def cmd_actor(args) -> int:
    from actors.service import run_actor

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    overrides = list(args.overrides)
    actor_id = None
    for item in list(overrides):
        if item.startswith("actor.id="):
            actor_id = int(item.split("=", 1)[1])
            overrides.remove(item)
    cfg = C.load_config(args.config, overrides)
    if cfg.run.id is None:
        raise C.ConfigError("an actor needs run.id=ID (the learner's run id)")
    if actor_id is None:
        actor_id = _actor_id_from_host()
    cfg.run.progress = False
    from launch.lifecycle import set_title, stop_on_signals

    set_title("actor", cfg.run.id, actor_id)
    try:
        run_actor(cfg, actor_id, stop=stop_on_signals())
    except OSError as e:  # TransportError (unreachable), TimeoutError (no learner's weights)
        return _fail(e)
    return 0


def _actor_id_from_host() -> int:
    """Under compose replicas share a config: derive a stable id from the container name."""
    import socket
    import zlib

    return zlib.crc32(socket.gethostname().encode()) % 100_000


def cmd_router(args) -> int:
    import signal
    import threading

    from launch.lifecycle import check_port_free
    from protocol.transport import TransportError, ZenohTransport

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    check_port_free(args.listen)
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    tls = {}
    for item in args.tls or []:
        key, sep, value = item.partition("=")
        if not sep or not key:
            return _fail(
                ValueError(f"--tls {item!r}: expected KEY=VALUE, e.g. listen_certificate=cert.pem")
            )
        tls[key] = yaml.safe_load(value) if value in ("true", "false") else value
    with ZenohTransport(
        mode="router",
        listen=args.listen,
        dictionary_file=args.dictionary_file,
        tls=tls or None,
        connect_deadline_s=2.0,
    ) as router:
        try:
            router.open()
        except TransportError as e:
            return _fail(e)
        print(f"ddfg router listening on {args.listen}", flush=True)
        while not stop.wait(1.0):
            pass
    return 0


def cmd_eval(args) -> int:
    from ddfg.envs.registry import make_batch_env
    from ddfg.rollout import evaluate_policy
    from launch.local import EVAL_SEED_OFFSET
    from learner import checkpoint as ckpt

    overrides = C.parse_overrides(args.overrides) if args.overrides else None
    _, cfg, algo = ckpt.load_algo(args.checkpoint, overrides)
    n = args.episodes or cfg.eval.episodes
    env = make_batch_env(cfg.env, n, cfg.run.seed + EVAL_SEED_OFFSET)
    res = evaluate_policy(env, algo.make_policy(), n, seed=cfg.run.seed)
    res["episodes"] = n
    print(json.dumps(res, sort_keys=True))
    return 0


def cmd_export(args) -> int:
    from launch.models import export

    out = export(args.checkpoint, args.out, episodes=args.episodes, command=args.command)
    print(f"model {out}\ncard  {out.with_suffix('.md')}")
    return 0


def cmd_render(args) -> int:
    from ddfg.analysis.render import draw, record_episode
    from ddfg.envs.registry import make_batch_env
    from learner import checkpoint as ckpt

    _, cfg, algo = ckpt.load_algo(args.checkpoint)
    if cfg.env.name not in ("hopp", "pp"):
        raise C.ConfigError(f"render draws HO-PP grids; this checkpoint's env is {cfg.env.name}")
    frames = record_episode(
        make_batch_env(cfg.env, 1, args.seed), algo.make_policy(), seed=args.seed
    )
    shown = frames[: args.frames] if args.frames else frames
    out = draw(
        shown, args.out, grid_size=cfg.env.grid_size, fps=args.fps, episode_steps=len(frames)
    )
    caps = sum(f.captures for f in frames)
    fails = sum(f.fails for f in frames)
    ret = sum(f.reward for f in frames)
    print(f"{out}: {len(frames)} steps, return {ret:.1f}, {caps} captures, {fails} failed catches")
    return 0


def cmd_plot(args) -> int:
    from ddfg.analysis.plot import plot_runs

    out = args.out or f"{args.run_dirs[0]}/learning_curve.png"
    print(plot_runs(args.run_dirs, out))
    return 0


def cmd_sweep(args) -> int:
    import signal

    from launch.sweep import load_sweep, run_sweep

    def on_term(signum, frame):  # SIGTERM like Ctrl-C: every running run stops, checkpointed
        raise KeyboardInterrupt  # (a sweep in the background has SIGINT ignored: this is how)

    signal.signal(signal.SIGTERM, on_term)
    sweep = load_sweep(args.config, args.out)
    print(f"sweep {sweep.name}: {len(sweep.runs)} runs in {sweep.out}", flush=True)
    result = run_sweep(
        sweep,
        max_parallel=args.max_parallel,
        ray_address=args.ray_address,
        listen_host=args.listen_host,
        port_base=args.port_base,
    )
    failed = [n for n, r in result.items() if r.startswith("failed")]
    print(
        f"sweep {sweep.name}: {len(result) - len(failed)} of {len(result)} runs done"
        + (
            f"; failed: {', '.join(failed)} (see their .log; run the sweep again to resume)"
            if failed
            else ""
        ),
        flush=True,
    )
    return 1 if failed else 0


def cmd_report(args) -> int:
    from ddfg.analysis.compare import PAPER_CURVES
    from ddfg.analysis.report import report

    dirs, labels = [], {}
    for arg in args.run_dirs:  # LABEL=RUN_DIR names an arm; a dir whose name has "=" stays one
        label, sep, d = arg.partition("=")
        if not (sep and label) or Path(arg).exists():
            label, d = None, arg
        dirs.append(d)
        if label:
            labels[d] = label
    md = report(
        dirs, args.out, max_steps=args.max_steps, path=args.curves or PAPER_CURVES, labels=labels
    )
    print(md, end="")
    print(f"wrote {args.out}/report.md and its figures")
    return 0


def cmd_compare(args) -> int:
    from ddfg.analysis.compare import PAPER_CURVES, compare

    groups = {"ours": list(args.run_dirs)} if args.run_dirs else {}
    for item in args.group or []:
        # the last '=' splits: labels often name a setting ("p=-1, seed 2"), paths rarely do
        label, sep, dirs = item.rpartition("=")
        if not sep or not label or not dirs:
            raise ValueError(f"--group {item!r}: expected LABEL=DIR[,DIR...]")
        groups[label] = dirs.split(",")
    if not groups:
        raise ValueError("compare: give run directories or --group LABEL=DIR[,DIR...]")
    print(
        compare(
            groups,
            args.paper,
            out=args.out,
            algo=args.algo,
            max_steps=args.max_steps,
            path=args.curves or PAPER_CURVES,
        )
    )
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="ddfg", description="DDFG training service")
    sub = p.add_subparsers(dest="cmd", required=True)
    t = sub.add_parser("train", help="train (run.mode=local|processes|ray)")
    _config_args(t)
    t.add_argument("--resume", action="store_true", help="continue the run in run.dir")
    t.add_argument("--ray-address", default=None, help="ray.init address (default: auto)")
    t.set_defaults(func=cmd_train)
    ln = sub.add_parser("learner", help="one learner process")
    _config_args(ln)
    ln.add_argument("--resume", action="store_true", help="continue the run in run.dir")
    ln.add_argument(
        "--auto-resume",
        action="store_true",
        help="resume when run.dir holds a run, else start it (compose restarts)",
    )
    ln.set_defaults(func=cmd_learner)
    ac = sub.add_parser("actor", help="one actor process (actor.id=K)")
    _config_args(ac)
    ac.set_defaults(func=cmd_actor)
    ro = sub.add_parser("router", help="a Zenoh router")
    ro.add_argument(
        "--listen",
        default="tcp/0.0.0.0:7447",
        help="tcp/HOST:PORT, or tls/HOST:PORT with --tls certificates",
    )
    ro.add_argument(
        "--tls",
        action="append",
        metavar="KEY=VALUE",
        help="Zenoh transport/link/tls setting, repeatable: listen_certificate=, "
        "listen_private_key=, root_ca_certificate=, enable_mtls=",
    )
    ro.add_argument("--dictionary-file", default=None, help="user:password lines (auth)")
    ro.set_defaults(func=cmd_router)
    e = sub.add_parser("eval", help="greedy evaluation of a checkpoint")
    e.add_argument("--checkpoint", required=True)
    e.add_argument("--episodes", type=int, default=None)
    e.add_argument("overrides", nargs="*", metavar="key=value")
    e.set_defaults(func=cmd_eval)
    ex = sub.add_parser("export", help="a checkpoint as a model with its model card")
    ex.add_argument("--checkpoint", required=True)
    ex.add_argument("--out", required=True, help="models/NAME.pt (the card: models/NAME.md)")
    ex.add_argument("--episodes", type=int, default=100, help="greedy episodes per rule")
    ex.add_argument("--command", default=None, help="what trained it (default: from its config)")
    ex.set_defaults(func=cmd_export)
    rd = sub.add_parser("render", help="one greedy HO-PP episode with its factor graphs")
    rd.add_argument("--checkpoint", required=True)
    rd.add_argument("--out", required=True, help="FILE.gif (pillow) or FILE.mp4 (ffmpeg)")
    rd.add_argument("--seed", type=int, default=0, help="the env's seed")
    rd.add_argument("--fps", type=int, default=4)
    rd.add_argument("--frames", type=int, default=None, help="draw only the first N steps")
    rd.set_defaults(func=cmd_render)
    pl = sub.add_parser("plot", help="learning curves of run directories")
    pl.add_argument("run_dirs", nargs="+")
    pl.add_argument("--out", default=None)
    pl.set_defaults(func=cmd_plot)
    cp = sub.add_parser("compare", help="runs against the paper's curves: table and figure")
    cp.add_argument("run_dirs", nargs="*", help="one group of runs (seeds), labelled 'ours'")
    cp.add_argument("--paper", required=True, metavar="SETTING", help="e.g. p=-1_r=0")
    cp.add_argument(
        "--group",
        action="append",
        metavar="LABEL=DIR[,DIR...]",
        help="another labelled group of runs (repeatable)",
    )
    cp.add_argument("--algo", default="ddfg", help="the paper's algorithm (default ddfg)")
    cp.add_argument(
        "--max-steps",
        type=int,
        default=None,
        help="clip every curve here: the statistic at the same budget",
    )
    cp.add_argument("--out", default=None, help="PNG of the curves")
    cp.add_argument("--curves", default=None, help="the paper's curves (csv.gz)")
    cp.set_defaults(func=cmd_compare)
    sw = sub.add_parser("sweep", help="a grid of runs (resumable), K at once")
    sw.add_argument("--config", required=True, help="the sweep file (deploy/configs/sweeps/)")
    sw.add_argument("--out", default=None, help="folder of its runs (runs/sweeps/<name>)")
    sw.add_argument("--max-parallel", type=int, default=None, help="runs at once")
    sw.add_argument("--ray-address", default=None, help="run each run as a task on this cluster")
    sw.add_argument(
        "--listen-host", default="127.0.0.1", help="learners' listen host (0.0.0.0: multi-node)"
    )
    sw.add_argument(
        "--port-base", type=int, default=7700, help="run slot k listens on port-base + k"
    )
    sw.set_defaults(func=cmd_sweep)
    rp = sub.add_parser(
        "report", help="the paper's table and figures: runs by algorithm and setting"
    )
    rp.add_argument(
        "run_dirs",
        nargs="+",
        metavar="[LABEL=]RUN_DIR",
        help="a run; LABEL= groups it under that name instead of its algorithm",
    )
    rp.add_argument("--out", required=True, help="folder for report.md and report_<setting>.png")
    rp.add_argument("--max-steps", type=int, default=None, help="clip every curve here")
    rp.add_argument("--curves", default=None, help="the paper's curves (csv.gz)")
    rp.set_defaults(func=cmd_report)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (C.ConfigError, ValueError) as e:
        print(f"ddfg: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("ddfg: interrupted; the checkpoint is saved", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
