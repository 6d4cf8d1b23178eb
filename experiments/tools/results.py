"""The run artefacts of the notebook, one compressed archive per study:
``experiments/results/STUDY.tar.gz`` holds run dirs as ``STUDY/NAME/metrics.jsonl`` (and
``STUDY/NAME/config.yaml`` where one was kept), so that once extracted ``ddfg compare``,
``ddfg report``, ``ddfg plot`` and the tools read them as they read ``runs/NAME``; a study
may hold other files beside its run dirs (``STUDY/report.md``). The archives are written
byte-for-byte reproducibly (sorted members, no dates, no owners), so packing the same runs
again changes nothing in git.

    python -m experiments.tools.results list [STUDY]                  # studies, their runs
    python -m experiments.tools.results extract STUDY [--to DIR]      # -> DIR/STUDY/NAME/
    python -m experiments.tools.results pack STUDY runs/A runs/B ...  # add or replace runs
"""

from __future__ import annotations

import argparse
import gzip
import io
import tarfile
import tempfile
from pathlib import Path

RESULTS = Path(__file__).resolve().parents[1] / "results"
RUN_FILES = ("metrics.jsonl", "config.yaml")  # what a run dir keeps in an archive


def archive(study: str, root: Path = RESULTS) -> Path:
    return Path(root) / f"{study}.tar.gz"


def studies(root: Path = RESULTS) -> list[str]:
    return sorted(p.name.removesuffix(".tar.gz") for p in Path(root).glob("*.tar.gz"))


def read(study: str, root: Path = RESULTS) -> dict[str, bytes]:
    """An archive's files: {path inside the study (``NAME/metrics.jsonl``): bytes}."""
    path = archive(study, root)
    if not path.exists():
        known = ", ".join(studies(root)) or "none"
        raise FileNotFoundError(f"no study {study!r} at {path} (studies: {known})")
    out = {}
    with tarfile.open(path, "r:gz") as tar:
        for m in tar.getmembers():
            if m.isfile():
                head, _, rest = m.name.partition("/")
                if head != study or not rest:
                    raise ValueError(f"{path}: member {m.name!r} is not under {study}/")
                out[rest] = tar.extractfile(m).read()
    return out


def write(study: str, files: dict[str, bytes], root: Path = RESULTS) -> Path:
    """(Re)write a study's archive with exactly ``files`` (paths inside the study)."""
    path = archive(study, root)
    path.parent.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    with (
        gzip.GzipFile(fileobj=buf, mode="wb", mtime=0, compresslevel=9) as gz,
        tarfile.open(fileobj=gz, mode="w", format=tarfile.PAX_FORMAT) as tar,
    ):
        for name in sorted(files):
            data = files[name]
            info = tarfile.TarInfo(f"{study}/{name}")
            info.size, info.mode, info.mtime = len(data), 0o644, 0
            tar.addfile(info, io.BytesIO(data))
    path.write_bytes(buf.getvalue())
    return path


def runs(study: str, root: Path = RESULTS) -> list[str]:
    """The run dirs a study holds (relative paths that hold a metrics.jsonl)."""
    return sorted(n.rsplit("/", 1)[0] for n in read(study, root) if n.endswith("/metrics.jsonl"))


def extract(study: str, dest: str | Path, root: Path = RESULTS) -> Path:
    """Unpack a study under ``dest``; returns ``dest/STUDY`` (its run dirs inside)."""
    base = Path(dest) / study
    for name, data in read(study, root).items():
        out = base / name
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_bytes(data)
    return base


def pack(study: str, run_dirs: list[str | Path], root: Path = RESULTS, *, prefix: str = "") -> Path:
    """Add run dirs to a study (``RUN_FILES`` of each, as ``PREFIX/NAME/...``), replacing a run
    of the same name; the rest of the archive is kept."""
    path = archive(study, root)
    files = read(study, root) if path.exists() else {}
    for d in map(Path, run_dirs):
        if not (d / "metrics.jsonl").is_file():
            raise ValueError(f"{d}: no metrics.jsonl (not a run dir)")
        name = f"{prefix.strip('/')}/{d.name}" if prefix else d.name
        files = {k: v for k, v in files.items() if not k.startswith(f"{name}/")}
        for f in RUN_FILES:
            if (d / f).is_file():
                files[f"{name}/{f}"] = (d / f).read_bytes()
    return write(study, files, root)


class Studies:
    """Studies extracted into one temporary folder, each at most once, for reading run
    dirs by name: ``with Studies() as s: s.run("default-2m", "ann-s0")``."""

    def __init__(self, root: Path = RESULTS):
        self.root, self._tmp, self._done = Path(root), None, {}

    def __enter__(self) -> Studies:
        self._tmp = tempfile.TemporaryDirectory(prefix="ddfg-results-")
        return self

    def __exit__(self, *exc) -> None:
        self._tmp.cleanup()

    def study(self, study: str) -> Path:
        if study not in self._done:
            self._done[study] = extract(study, self._tmp.name, self.root)
        return self._done[study]

    def run(self, study: str, name: str) -> Path:
        d = self.study(study) / name
        if not (d / "metrics.jsonl").is_file():
            where = archive(study, self.root)
            raise FileNotFoundError(f"study {study!r} has no run {name!r} ({where})")
        return d


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    ls = sub.add_parser("list")
    ls.add_argument("study", nargs="?")
    ex = sub.add_parser("extract")
    ex.add_argument("study")
    ex.add_argument("--to", default="runs/results")
    pk = sub.add_parser("pack")
    pk.add_argument("study")
    pk.add_argument("runs", nargs="+")
    pk.add_argument("--prefix", default="", help="a folder inside the study for these runs")
    args = ap.parse_args(argv)
    if args.cmd == "list":
        for s in [args.study] if args.study else studies():
            names, mb = runs(s), archive(s).stat().st_size / 1e6
            print(f"{s} ({mb:.1f} MB, {len(names)} runs): {' '.join(names)}")
    elif args.cmd == "extract":
        print(extract(args.study, args.to))
    else:
        print(pack(args.study, args.runs, prefix=args.prefix))


if __name__ == "__main__":
    main()
