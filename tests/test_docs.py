"""The docs stand alone: every link and path they name resolves inside the repository, and nothing points outside it.

Repository files are what git knows: tracked files plus new ones not ignored (``git ls-files --cached --others
--exclude-standard``), so a doc naming a file that only exists as a build product fails.
"""
from __future__ import annotations

import dataclasses
import fnmatch
import importlib
import re
import subprocess
from pathlib import Path, PurePosixPath

import pytest

REPO = Path(__file__).resolve().parents[1]
THIS = PurePosixPath(Path(__file__).resolve().relative_to(REPO).as_posix())

# Generated or installed trees: a doc may name paths inside them (.venv/bin/rollflap, build/cmake.configure.log).
GENERATED = {".venv", "build", "install", "log", "demo_output"}
# ROS interface names look like paths: rollflap_ros/msg/RollCommand, sensor_msgs/msg/JointState, rollflap_ros/srv/...
ROS_INTERFACE = re.compile(r"^\w+/(msg|srv|action)/(\w+|\.\.\.)$")
# Bare file names (no directory) that count as paths when they end like this.
FILE_SUFFIXES = (".md", ".py", ".yaml", ".yml", ".urdf", ".msg", ".srv", ".cmake", ".txt", ".xml", ".ini", ".png",
                 ".toml", ".cfg", ".sh")
LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
REF_LINK = re.compile(r"^\s*\[[^\]]+\]:\s*(\S+)", re.M)
FENCE = re.compile(r"^(```|~~~).*?^\1[ \t]*$", re.M | re.S)
SPAN = re.compile(r"`([^`\n]+)`")


def _git_files() -> set[PurePosixPath] | None:
    try:
        out = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"], cwd=REPO,
                             capture_output=True, check=True, timeout=60).stdout
    except (OSError, subprocess.SubprocessError):
        return None
    files = {PurePosixPath(p) for p in out.decode().split("\0") if p}
    return {f for f in files if (REPO / f).is_file()} or None


FILES = _git_files()
needs_git = pytest.mark.skipif(FILES is None, reason="not a git checkout (no `git ls-files`): nothing to check against")
DIRS = {d for f in (FILES or ()) for d in f.parents if d != PurePosixPath(".")}
TOP = {f.parts[0] for f in (FILES or ())}
DOCS = sorted(f for f in (FILES or ()) if f == PurePosixPath("README.md") or (f.parent == PurePosixPath("docs")
                                                                             and f.suffix == ".md"))


def _resolve(base: PurePosixPath, target: str) -> PurePosixPath | None:
    """``target`` relative to directory ``base`` (repo-relative), normalised; None if it leaves the repository."""
    parts: list[str] = list(base.parts) if base != PurePosixPath(".") else []
    for part in PurePosixPath(target).parts:
        if part == "..":
            if not parts:
                return None
            parts.pop()
        elif part != ".":
            parts.append(part)
    return PurePosixPath(*parts) if parts else PurePosixPath(".")


def _exists(path: PurePosixPath) -> bool:
    if any(c in path.as_posix() for c in "*?["):
        return any(fnmatch.fnmatchcase(f.as_posix(), path.as_posix()) for f in FILES)
    return path in FILES or path in DIRS or path == PurePosixPath(".")


def _problem(doc: PurePosixPath, target: str) -> str | None:
    """Why ``target`` (a link or a path named in ``doc``) does not resolve inside the repository, or None."""
    where = _resolve(doc.parent, target)
    if where is None:
        return "points outside the repository"
    if not _exists(where):
        return f"no such file or directory in the repository ({where})"
    return None


def _links(text: str) -> list[str]:
    targets = LINK.findall(text) + REF_LINK.findall(text)
    return [t.split("#", 1)[0] for t in targets
            if not re.match(r"^[a-z][a-z0-9+.-]*:", t, re.I) and not t.startswith("#") and t.split("#", 1)[0]]


def _path_tokens(text: str) -> list[str]:
    """Inline code spans, and whitespace-separated words of fenced blocks, that may be paths."""
    fenced = [m.group(0) for m in FENCE.finditer(text)]
    inline = SPAN.findall(FENCE.sub("", text))
    words = [w for block in fenced for w in block.split()[1:]]
    return [t.strip() for t in inline] + words


def _repo_path(doc: PurePosixPath, token: str) -> str | None:
    """The repository path ``token`` names (relative to ``doc``'s directory), or None if it does not look like one."""
    token = token.split("::", 1)[0]
    if ROS_INTERFACE.match(token) or "..." in token.replace("../", ""):
        return None  # an interface name, or an elided path
    token = token.rstrip(".,;:)").strip("'\"(")
    if not token or any(c in token for c in " $<>~{}=|\\") or token.startswith("/") or "://" in token:
        return None
    path = token.rstrip("/")
    first = PurePosixPath(path).parts[0] if path else ""
    if first in GENERATED:
        return None
    if token.startswith(("./", "../")):
        return path
    if "/" in path or (token.endswith("/") and first in TOP):
        if first in TOP:
            return "/".join([".."] * len(doc.parent.parts) + [path]) if doc.parent.parts else path
        if _resolve(doc.parent, first) in DIRS:
            return path
        return None
    if path.endswith(FILE_SUFFIXES) and not path.startswith("."):
        return path  # a bare file name (no "/"): checked by name
    return None


def _bare_name_known(name: str) -> bool:
    return any(f.name == name or fnmatch.fnmatchcase(f.name, name) for f in FILES)


@needs_git
@pytest.mark.parametrize("doc", DOCS, ids=str)
def test_every_relative_link_resolves_inside_the_repository(doc):
    text = (REPO / doc).read_text(encoding="utf-8")
    bad = [f"{target}: {why}" for target in _links(text) if (why := _problem(doc, target))]
    assert not bad, f"{doc}: broken links:\n  " + "\n  ".join(bad)


@needs_git
@pytest.mark.parametrize("doc", DOCS, ids=str)
def test_every_repository_path_a_doc_names_exists(doc):
    text = (REPO / doc).read_text(encoding="utf-8")
    bad = []
    for token in _path_tokens(text):
        path = _repo_path(doc, token)
        if path is None:
            continue
        if "/" not in token.rstrip(".,;:)"):
            if not _bare_name_known(path):
                bad.append(f"`{token}`: no file of that name in the repository")
        elif why := _problem(doc, path):
            bad.append(f"`{token}`: {why}")
    assert not bad, f"{doc}: paths that do not resolve:\n  " + "\n  ".join(sorted(set(bad)))


def test_the_path_checks_tell_paths_from_other_names():
    doc = PurePosixPath("docs/x.md")
    assert _repo_path(doc, "rollflap_ros/msg/RollCommand") is None
    assert _repo_path(doc, "rollflap_ros/msg/...") is None
    assert _repo_path(doc, "bench/bench_map.py,") == "../bench/bench_map.py"
    assert _repo_path(doc, "/roll_command") is None
    assert _repo_path(doc, ".venv/bin/rollflap") is None
    assert _repo_path(doc, "tests/model/test_aero.py::test_x") == "../tests/model/test_aero.py"
    assert _repo_path(doc, "../shared/design/x.md") == "../shared/design/x.md"
    assert _resolve(PurePosixPath("docs"), "../../shared/x.md") is None
    assert _resolve(PurePosixPath("docs"), "../README.md") == PurePosixPath("README.md")
    assert _links("[a](b.md#c) [d](https://e) [f](#g) ![h](i.png)") == ["b.md", "i.png"]
    assert _python_problem("rollflap_ros.model.aero.wing_torque") is None
    assert _python_problem("aero.no_such_function") is not None
    assert _python_problem("Trajectory.roll_rate") is None  # a dataclass field
    assert _python_problem("DownstrokeProfile.feasible") is None  # not a model name: not checked


# A reference outside the repository: the shared design folder next to the project.
OUTSIDE = re.compile(rb"\.\./shared\b|\bshared/(design|paper)/")
# "model.md" is the repository's docs/model.md; from inside docs/ a Markdown link may name it relative.
MODEL_MD = re.compile(rb"model\.md")
RELATIVE_MODEL_LINK = re.compile(rb"\]\(\s*<?(\./)?model\.md")


@needs_git
def test_no_file_points_outside_the_repository_or_at_a_bare_model_md():
    bad = []
    for path in sorted(FILES):
        if path == THIS:
            continue  # this file names the patterns it looks for
        data = (REPO / path).read_bytes()
        if b"\0" in data[:8192]:
            continue  # binary
        lines = data.split(b"\n")
        for number, line in enumerate(lines, start=1):
            if OUTSIDE.search(line):
                bad.append(f"{path}:{number}: {line.strip().decode(errors='replace')[:120]}")
            for m in MODEL_MD.finditer(line):
                if line[max(0, m.start() - 5):m.start()] == b"docs/":
                    continue
                if path.parent == PurePosixPath("docs") and RELATIVE_MODEL_LINK.search(line[:m.end()]):
                    continue
                bad.append(f"{path}:{number}: {line.strip().decode(errors='replace')[:120]}")
    assert not bad, ("name docs/model.md (or link it relatively from docs/), never a path outside the repository:\n  "
                     + "\n  ".join(sorted(set(bad))))


# Python names in code spans: rollflap_ros.model.aero.wing_torque, or short forms relative to rollflap_ros.model
# (aero.wing_torque, RollPlanner.plan, Trajectory.roll_rate).
DOTTED = re.compile(r"^[A-Za-z_]\w*(\.[A-Za-z_]\w*)+$")
MODEL_MODULES = sorted(p.stem for p in (REPO / "rollflap_ros" / "model").glob("*.py") if p.stem != "__init__")


def _has(obj, name: str) -> bool:
    if hasattr(obj, name):
        return True
    return dataclasses.is_dataclass(obj) and name in {f.name for f in dataclasses.fields(obj)}


def _python_problem(name: str) -> str | None:
    """Why the dotted ``name`` names nothing in the package, or None; names of other packages are not checked."""
    parts = name.split(".")
    if parts[0] == "rollflap_ros":
        for cut in range(len(parts), 0, -1):
            try:
                obj = importlib.import_module(".".join(parts[:cut]))
            except ModuleNotFoundError:
                continue
            rest = parts[cut:]
            break
        else:
            return "no such module"
    elif parts[0] in MODEL_MODULES:
        obj, rest = importlib.import_module(f"rollflap_ros.model.{parts[0]}"), parts[1:]
    else:
        owners = [m for m in (importlib.import_module(f"rollflap_ros.model.{m}") for m in MODEL_MODULES)
                  if isinstance(getattr(m, parts[0], None), type)]
        if not owners:
            return None  # not a name of the model package (a message field, a ROS type, ...)
        obj, rest = getattr(owners[0], parts[0]), parts[1:]
    for part in rest:
        if not _has(obj, part):
            return f"{type(obj).__name__} {getattr(obj, '__name__', obj)!s} has no attribute {part!r}"
        obj = getattr(obj, part, None)
    return None


@needs_git
@pytest.mark.parametrize("doc", DOCS, ids=str)
def test_every_python_name_a_doc_names_exists(doc):
    text = (REPO / doc).read_text(encoding="utf-8")
    names = {t.strip() for t in SPAN.findall(FENCE.sub("", text)) if DOTTED.match(t.strip())}
    names |= {w for block in FENCE.finditer(text) for w in re.findall(r"rollflap_ros\.[\w.]*\w", block.group(0))}
    bad = sorted(f"`{n}`: {why}" for n in names if (why := _python_problem(n)))
    assert not bad, f"{doc}: names that are not in the package:\n  " + "\n  ".join(bad)


# The numbers docs/model.md quotes, recomputed: the note must keep describing what the code does.
def test_model_note_parameter_example():
    from rollflap_ros.model.params import PhysicalParams

    model = PhysicalParams(air_density=1.2, mean_chord=0.08, wing_length=0.3, body_inertia=1e-3, wing_inertia=1e-4,
                           airspeed=2.0, stroke_duration=0.1).to_model()
    assert (model.c_star, model.i_star, model.u_star) == pytest.approx((0.1944, 0.1, 2.0 / 3.0))


def test_model_note_examples():
    import math

    from rollflap_ros.model.dynamics import simulate
    from rollflap_ros.model.inverse import RollPlanner
    from rollflap_ros.model.params import ModelParams
    from rollflap_ros.model.zero_momentum import solve_peak_times

    params = ModelParams(c_star=1.0)
    sol = solve_peak_times(params=params, profile="triangular", sweep_right=math.radians(60),
                           sweep_left=math.radians(120))
    assert (float(sol.peak_right), float(sol.peak_left)) == pytest.approx((0.724568, 0.275432), abs=1e-6)
    assert math.degrees(float(sol.roll_final)) == pytest.approx(29.10, abs=0.005)
    planner = RollPlanner(params=params, reference_duration=0.1)
    low, high = planner.reachable_range(stroke_duration=0.1)
    assert (math.degrees(low), math.degrees(high)) == pytest.approx((-63.82, 63.82), abs=0.005)
    plan = planner.plan(roll=math.radians(30), stroke_duration=0.1)
    assert (math.degrees(plan.sweep_right), math.degrees(plan.sweep_left)) == pytest.approx((59.25, 120.75), abs=0.005)
    wide = planner.plan(roll=math.radians(60), stroke_duration=0.1)
    assert math.degrees(wide.sweep_right + wide.sweep_left) / 2 == pytest.approx(99.05, abs=0.005)
    assert (wide.peak_right, wide.peak_left) == pytest.approx((0.95, 0.05))
    # §8: the +30° plan flown at C* = 2 ends rolling at -1.18 rad/s, then drifts -25.0° in 1 s at U = 0.
    flown = simulate(params=ModelParams(c_star=2.0), profile=plan.profile, sweep_right=plan.sweep_right,
                     sweep_left=plan.sweep_left, peak_right=plan.peak_right, peak_left=plan.peak_left, n_eval=2)
    assert math.degrees(flown.roll_final) == pytest.approx(28.92, abs=0.005)
    rate = flown.roll_rate_final / 0.1
    assert rate == pytest.approx(-1.18, abs=0.005)
    assert math.degrees(-math.log(1 + 4.0 * abs(rate) * 1.0) / 4.0) == pytest.approx(-25.0, abs=0.05)


@pytest.mark.parametrize("u_star", [0.0, 1.0])
def test_model_note_residual_roll_rate_with_the_wings_at_rest(u_star):
    import math

    from rollflap_ros.model.params import ModelParams
    from rollflap_ros.sim.rig import RigSimulator

    c_star, i_star, t_f, rate0, dt = 1.0, 0.3, 0.1, 2.0, 1e-3
    rig = RigSimulator(params=ModelParams(c_star=c_star, i_star=i_star, u_star=u_star), stroke_duration=t_f)
    # A body rolling at rate0 with the wings at rest (RigSimulator has no public way to start there).
    rig._state = type(rig.state)(roll_rate=rate0, momentum=(1 + 2 * i_star) * rate0)
    rates = []
    for _ in range(2000):
        state = rig.step(dt=dt, wing_right=0.0, wing_left=0.0, wing_rate_right=0.0, wing_rate_left=0.0)
        rates.append(state.roll_rate)
    t = 2000 * dt
    if u_star == 0.0:  # ψ̇ = ψ̇₀ / (1 + k ψ̇₀ t), ψ = ln(1 + k ψ̇₀ t) / k, k = 2C*/(1 + 2I*): it never stops
        k = 2 * c_star / (1 + 2 * i_star)
        assert state.roll_rate == pytest.approx(rate0 / (1 + k * rate0 * t), rel=1e-9)
        assert state.roll == pytest.approx(math.log(1 + k * rate0 * t) / k, rel=1e-9)
    else:  # exponential decay at λ = 8 C* U / (3 (1 + 2I*)) per τ once |ψ'| ≪ U, and a bounded drift
        lam = 8 * c_star * (u_star / t_f) / (3 * (1 + 2 * i_star))
        assert math.log(rates[999] / rates[-1]) / (1000 * dt) == pytest.approx(lam, rel=1e-6)
        assert 0.0 < state.roll < rate0 / lam
