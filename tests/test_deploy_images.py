"""The two image paths (docs/deploy.md, "Images"), checked without building anything.

The default path (`docker compose up` anywhere with Docker and internet) must name only
public images and install the CPU torch pinned as in pyproject.toml; the offline path
(deploy/build-images.sh + deploy/compose-offline.yml, what `make compose-test` runs) must
keep its stand-in images and wheelhouse. These tests read the files as Docker would, so the
two paths cannot drift apart from pyproject.toml or from each other.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import tomllib
import yaml

ROOT = Path(__file__).resolve().parent.parent
DOCKERFILE = ROOT / "deploy" / "Dockerfile"


def _pyproject() -> dict:
    with open(ROOT / "pyproject.toml", "rb") as f:
        return tomllib.load(f)


def _instructions(text: str) -> list[tuple[str, str]]:
    """Dockerfile -> [(INSTRUCTION, arguments)], continuation lines joined, comments out."""
    out, buf = [], ""
    for line in text.splitlines():
        if not buf and (not line.strip() or line.lstrip().startswith("#")):
            continue
        if line.rstrip().endswith("\\"):
            buf += line.rstrip()[:-1] + "\n"
            continue
        buf += line
        word, _, rest = buf.strip().partition(" ")
        out.append((word.upper(), rest.strip()))
        buf = ""
    return out


def _arg_defaults(instrs) -> dict[str, str]:
    args = {}
    for word, rest in instrs:
        if word == "ARG" and "=" in rest:
            k, v = rest.split("=", 1)
            args[k] = v
    return args


def _public(image: str) -> bool:
    """A registry image anyone can pull: not one of our local stand-ins, with a fixed tag."""
    name, _, tag = image.rpartition(":")
    return bool(name) and not name.startswith("ddfg") and tag not in ("", "latest")


def _default(value: str) -> str:
    """``${VAR:-default}`` -> default (the value itself when it is not such a reference)."""
    m = re.fullmatch(r"\$\{\w+:-([^}]*)\}", value)
    return m.group(1) if m else value


def test_the_default_base_is_public_python_matching_the_cpu_torch():
    instrs = _instructions(DOCKERFILE.read_text())
    args = _arg_defaults(instrs)
    base = args["BASE_IMAGE"]
    assert _public(base), base
    assert base.startswith("python:3.11-"), base  # cp311, as the offline wheelhouse
    froms = [rest for word, rest in instrs if word == "FROM"]
    assert froms and all(f.split()[0] == "${BASE_IMAGE}" for f in froms), froms
    assert args["DEPS"] == "index"
    # PyTorch's own CPU wheel index (not a CUDA build, not PyPI's torch)
    assert re.fullmatch(r"https://download\.pytorch\.org/whl/cpu/?", args["TORCH_INDEX"])


def test_the_default_path_installs_what_pyproject_pins():
    """The Dockerfile's own requirement list (its python snippet, run here on pyproject.toml
    with the EXTRAS build argument's default) is pyproject's dependencies and those of the
    extras (ray: the cluster stack), torch pinned with ==, and torch goes to the CPU index."""
    text = DOCKERFILE.read_text()
    instrs = _instructions(text)
    run = next(rest for word, rest in instrs if word == "RUN" and "DEPS" in rest)
    snippet = re.search(r'python -c "(.+?)" \$EXTRAS >/tmp/requirements.txt', run, re.S).group(1)
    code = snippet.replace("/src/pyproject.toml", str(ROOT / "pyproject.toml"))
    extras = _arg_defaults(instrs)["EXTRAS"].split()
    assert "ray" in extras, extras
    printed = subprocess.run(
        [sys.executable, "-c", code, *extras], capture_output=True, text=True, check=True
    ).stdout.split()
    project = _pyproject()["project"]
    deps = project["dependencies"] + [
        r for e in extras for r in project["optional-dependencies"][e]
    ]
    assert printed == [d.replace(" ", "") for d in deps] + ["setuptools>=64"]
    torch = [d for d in project["dependencies"] if d.startswith("torch")]
    assert len(torch) == 1 and re.fullmatch(r"torch==\d+\.\d+\.\d+", torch[0]), torch
    assert "grep '^torch==' /tmp/requirements.txt" in run
    assert '--index-url "$TORCH_INDEX" "$torch"' in run
    # and every package pyproject ships is copied into the image
    packages = _pyproject()["tool"]["setuptools"]["packages"]["find"]["include"]
    copied = {rest.split()[0] for word, rest in _instructions(text) if word == "COPY"}
    for pkg in packages:
        assert pkg.rstrip("*") in copied, pkg


def test_compose_defaults_name_only_public_images():
    compose = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    built = {"ddfg:latest"}  # built by compose itself from deploy/Dockerfile
    images = {}
    for name, svc in compose["services"].items():
        image = svc.get("image") or compose["x-ddfg"]["image"]
        images[name] = _default(image)
    for name, image in images.items():
        assert image in built or _public(image), (name, image)
    assert images["prometheus"].startswith("prom/prometheus:")
    assert images["grafana"].startswith("grafana/")
    # the one build in the default file is the default path: no build args that pick the
    # offline base or wheelhouse
    builds = [s["build"] for s in compose["services"].values() if "build" in s]
    assert builds == [{"context": ".", "dockerfile": "deploy/Dockerfile"}]


def test_the_offline_path_is_kept():
    over = yaml.safe_load((ROOT / "deploy" / "compose-offline.yml").read_text())
    prom = over["services"]["prometheus"]
    assert _default(prom["image"]) == "ddfg-prometheus:bookworm"
    assert (ROOT / prom["build"]["context"] / "Dockerfile").is_file()
    script = (ROOT / "deploy" / "build-images.sh").read_text()
    assert "--build-arg DEPS=wheelhouse" in script
    assert '--build-arg WHEELHOUSE="$WHEELHOUSE"' in script
    assert re.search(r"^WHEELHOUSE=deploy/wheelhouse$", script, re.M)
    assert "--network none" in script
    test = (ROOT / "deploy" / "compose-test.sh").read_text()
    assert "export COMPOSE_FILE=docker-compose.yml:deploy/compose-offline.yml" in test
    assert "up -d --no-build" in test
    # the Dockerfile's COPY of the wheelhouse works with none in the context
    ignored = (ROOT / ".dockerignore").read_text().split()
    assert "deploy/wheelhouse" in ignored
    args = _arg_defaults(_instructions(DOCKERFILE.read_text()))
    stand_in = args["WHEELHOUSE"]
    assert (ROOT / stand_in).is_dir() and stand_in not in ignored
    tracked = subprocess.run(
        ["git", "ls-files", stand_in], cwd=ROOT, capture_output=True, text=True
    ).stdout
    if (ROOT / ".git").exists():
        assert tracked.strip(), f"{stand_in} must be committed (a fresh clone builds with it)"


def test_instruction_parser_joins_continuations():
    instrs = _instructions("# c\nARG A=1\nRUN echo a \\\n    b\n\nFROM x AS y\n")
    assert instrs == [("ARG", "A=1"), ("RUN", "echo a \n    b"), ("FROM", "x AS y")]


def _copy_sources(instrs, build_args: dict[str, str]) -> list[str]:
    """Every source path a COPY takes from the build context (not --from a stage), with
    ${ARG} replaced by the build argument (or the ARG's default)."""
    args = {**_arg_defaults(instrs), **build_args}
    out = []
    for word, rest in instrs:
        if word != "COPY" or rest.startswith("--from"):
            continue
        *sources, _dest = rest.split()
        for src in sources:
            src = re.sub(r"\$\{(\w+)\}", lambda m: args[m.group(1)], src)
            out.append(src.rstrip("/"))
    return out


def test_the_offline_build_context_holds_every_path_the_dockerfile_copies():
    """build-images.sh sends a context of named paths only; a package the Dockerfile copies
    but the context lacks stops the build at that COPY (launch/ did, after it moved out of
    ddfg/). Read the context the script itself prints, and every COPY source must be in it."""
    printed = subprocess.run(
        ["bash", str(ROOT / "deploy" / "build-images.sh"), "--print-context"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    assert printed, "build-images.sh --print-context printed nothing"
    script = (ROOT / "deploy" / "build-images.sh").read_text()
    wheelhouse = re.search(r"^WHEELHOUSE=(\S+)$", script, re.M).group(1)
    sources = _copy_sources(_instructions(DOCKERFILE.read_text()), {"WHEELHOUSE": wheelhouse})
    assert "launch" in sources and wheelhouse in sources, sources

    def sent(src: str) -> bool:
        return any(src == p or src.startswith(p + "/") for p in printed)

    for src in sources:
        if any(c in src for c in "*?["):  # a glob (README.m[d]): optional, but what it
            matches = [p.relative_to(ROOT).as_posix() for p in ROOT.glob(src)]  # finds is sent
            assert all(sent(m) for m in matches), (src, matches, printed)
        else:
            assert sent(src), f"the Dockerfile copies {src}, the build context lacks it: {printed}"
    # and what is sent exists in a fresh clone (the wheelhouse is made by the script first)
    for p in printed:
        assert p == wheelhouse or (ROOT / p).exists(), p
