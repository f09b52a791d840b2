"""The committed lock (requirements-*.txt, `make lock`): complete, hashed, and in step with
pyproject.toml and with itself, so that every install takes the same files next month."""

import re
import tomllib
from pathlib import Path

import pytest
from packaging.markers import default_environment
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
# lock (requirements-<name>) -> the extras of pyproject.toml it locks, beside the core ones
SETS = {
    "test.txt": ("train", "dev"),
    "serve.txt": ("serve",),
    "train-cuda.txt": ("train", "export"),
}
PIN = re.compile(r"^([A-Za-z0-9._-]+)==(\S+)")


def parse_lock(path: Path) -> dict[str, tuple[str, list[str]]]:
    """name -> (version, hashes) of a `uv pip compile --generate-hashes` file."""
    pins: dict[str, tuple[str, list[str]]] = {}
    name = None
    for raw in path.read_text().splitlines():
        line = raw.strip().removesuffix("\\").strip()
        if not line or line.startswith("#"):
            continue
        if line.startswith("--hash="):
            assert name, f"{path.name}: a hash before any pin"
            pins[name][1].append(line.removeprefix("--hash="))
            continue
        match = PIN.match(line)
        assert match, f"{path.name}: not a == pin: {raw!r}"
        name = canonicalize_name(match[1])
        pins[name] = (match[2], [])
    return pins


LOCKED = {name: parse_lock(ROOT / f"requirements-{name}") for name in [*SETS, "torch-cpu.txt"]}


def extra_requirements(extras) -> list[Requirement]:
    """pyproject.toml's core requirements and those of `extras`, self-references expanded."""
    todo, seen, out = list(extras), set(), [Requirement(r) for r in PYPROJECT["dependencies"]]
    while todo:
        extra = todo.pop()
        if extra in seen:
            continue
        seen.add(extra)
        for text in PYPROJECT["optional-dependencies"][extra]:
            req = Requirement(text)
            if canonicalize_name(req.name) == "handtex":
                todo.extend(req.extras)
            else:
                out.append(req)
    return out


@pytest.mark.parametrize("name", sorted(LOCKED))
def test_every_package_is_pinned_with_sha256_hashes(name):
    pins = LOCKED[name]
    assert pins, f"{name} is empty"
    for package, (_, hashes) in pins.items():
        assert hashes and all(h.startswith("sha256:") for h in hashes), package
    header = (ROOT / f"requirements-{name}").read_text().split("\n", 3)[1]
    assert "make lock" in header  # how to refresh it


@pytest.mark.parametrize("name", sorted(SETS))
def test_the_lock_satisfies_pyproject(name):
    """A requirement edited in pyproject.toml without `make lock` fails here."""
    pins = LOCKED[name]
    env = {**default_environment(), "sys_platform": "linux", "platform_system": "Linux"}
    for req in extra_requirements(SETS[name]):
        if req.marker is not None and not req.marker.evaluate({**env, "extra": ""}):
            continue
        package = canonicalize_name(req.name)
        assert package in pins, f"{name} lacks {req} (run `make lock`)"
        version = Version(pins[package][0])
        assert req.specifier.contains(version, prereleases=True), (
            f"{name} pins {package}=={version}, pyproject.toml asks {req} (run `make lock`)"
        )


def test_the_sets_agree_on_every_shared_version():
    """The tests exercise the versions that the service and the train image install."""
    test = LOCKED["test.txt"]
    for name in ("serve.txt", "train-cuda.txt", "torch-cpu.txt"):
        for package, (version, _) in LOCKED[name].items():
            if package in test and package != "torch":
                assert test[package][0] == version, f"{package}: {name} {version}, test.txt"
    torch_cpu, torch_cuda = (
        LOCKED["torch-cpu.txt"]["torch"][0],
        LOCKED["train-cuda.txt"]["torch"][0],
    )
    assert torch_cpu.endswith("+cpu") and Version(torch_cpu).public == torch_cuda
    assert LOCKED["test.txt"]["torch"] == LOCKED["torch-cpu.txt"]["torch"]


def test_the_service_set_has_no_torch_and_the_test_set_no_cuda():
    assert not {"torch", "triton"} & set(LOCKED["serve.txt"])
    assert not [p for p in LOCKED["test.txt"] if p.startswith("nvidia-") or p == "triton"]
    assert [p for p in LOCKED["train-cuda.txt"] if p.startswith("nvidia-")]


def test_the_installs_read_the_lock():
    make = (ROOT / "Makefile").read_text()
    test_install = make.split("$(VENV)/.installed-test:", 1)[1].split("\n\n", 1)[0]
    lines = [line.strip() for line in test_install.splitlines()[1:]]
    # the CPU torch first, then the rest, then the project without its dependencies
    assert lines[:3] == [
        "$(BIN)/$(LOCKED) requirements-torch-cpu.txt",
        "$(BIN)/$(LOCKED) requirements-test.txt",
        "$(BIN)/$(SELF) -e .",
    ]
    assert "LOCKED := pip install -q --require-hashes -r" in make
    assert "SELF := pip install -q --no-deps --no-build-isolation" in make


def test_test_latest_upgrades_everything_but_the_cpu_torch():
    """`make test-latest` takes the newest releases, except torch: the newest on PyPI is a
    CUDA build of several GB, so it stays the locked CPU build."""
    make = (ROOT / "Makefile").read_text()
    recipe = make.split("\ntest-latest:", 1)[1].split("\n\n", 1)[0]
    assert "$(LOCKED) requirements-torch-cpu.txt" in recipe
    assert "--upgrade-strategy eager" in recipe and "-c requirements/torch-cpu.in" in recipe
    assert "python -m pytest" in recipe and "$(call LINT," in recipe
