"""Files are input too (issue 25): every file the package reads, made hostile, and the attack files of the issue kept
as fixed regression cases.

For every input the entry point either succeeds or refuses with a ``ValueError`` (``FileRefused``, ``PlanError``)
whose message names the file and is short (under :data:`MAX_MESSAGE` characters: it never echoes what the file
holds); never another exception, never ``MemoryError``, never a hang. Through the command line: exit 0 or 2 and no
traceback. A symbolic link planted in a campaign folder never has its target written.

* Fixed cases (:mod:`faults.hostile_files`): the 468-byte alias bombs under ``repeats:`` and ``model:``, a
  10^6-leaf bomb, ``/dev/zero``, a FIFO, 5000-deep nesting, duplicate keys, a ``!!python`` tag; campaign folders
  with planted links (``trials.csv.tmp``, ``plan.yaml.tmp``, ``run-002.mcap``, ``report.png``), a tampered
  ``plan.yaml`` (``runs: [1, 2]``, ``plan: [1, 2]``), a 200 KB CSV field; recordings: a ~384 KB file with a zstd
  chunk of 3 GiB of zeros, a 77-byte file whose schema name length reads 0xFFFFFFF0, an empty file, an unknown
  chunk compression, a RollState schema without ``roll``. Some also through ``python -m rollflap_ros campaign``
  in a child process (exit 2, no traceback).
* Fuzz targets (Hypothesis, a fixed budget, derandomised, no database): plan YAML for the strict loader and
  ``load_plan``; campaign folders for ``folder_state`` and ``read_trials_csv``; MCAP files mutated from valid
  recordings (truncated, bit-flipped, a length field inflated, a chunk recompressed, declared larger or padded
  with zeros, its compression renamed, bytes spliced in) for ``open_mcap``, ``read_messages``,
  ``read_parameters`` and ``rollflap identify``.

Each fuzz target and each fixed case runs under a memory budget (:func:`memory_budget`: the soft ``RLIMIT_AS`` at
the process's VmSize + 1 GiB, so that a blow-up is a ``MemoryError``, which fails the test) and a time limit
(:func:`time_limit`, and ``pytest.mark.timeout``). Each fuzz target prints one line (``pytest -s``): inputs tried,
outcomes counted, the peak RSS growth of one call, and records the same figures (the ``figures`` fixture) for the
README's "Reliability and safety".
"""
from __future__ import annotations

import contextlib
import io
import os
import resource
import signal
import subprocess
import sys
import tempfile
import time
import traceback
import warnings
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import pytest
import yaml
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from faults import hostile_files as H
from rollflap_ros.campaign import DEFAULTS, STROKE_KEYS, folder_state, load_plan, parse_plan, read_trials_csv
from rollflap_ros.cli import main
from rollflap_ros.files.mcap_bounds import open_mcap
from rollflap_ros.files.yaml_doc import load_yaml
from rollflap_ros.recording import read_messages, read_parameters
from support import REPO

GiB = 1 << 30
MAX_MESSAGE = 500          # the longest refusal message accepted [characters]
MAX_STDERR = 2000          # the longest stderr of a refused command (the message plus a warning or two)
CALL_LIMIT = 20.0          # the longest one call may take before it is a hang [s]
PYTHON = sys.executable  # the venv this suite runs in (Kilted's .venv, or .venv-jazzy)
PLAN = parse_plan(data=H.VALID_PLAN, source="plan")
OTHER_PLAN = parse_plan(data={**H.VALID_PLAN, "repeats": 3}, source="plan")
FUZZ = dict(deadline=None, derandomize=True, database=None, phases=(Phase.explicit, Phase.generate),
            suppress_health_check=list(HealthCheck))


# ------------------------------------------------------------------------------------------- budgets and verdicts

def _status_kib(key: str) -> int:
    with open("/proc/self/status") as stream:
        for line in stream:
            if line.startswith(key + ":"):
                return int(line.split()[1])
    raise KeyError(key)


def _reset_peak() -> bool:
    """Reset VmHWM to the current RSS (Linux: ``echo 5 > /proc/self/clear_refs``); False where that is refused."""
    try:
        with open("/proc/self/clear_refs", "w") as stream:
            stream.write("5")
        return True
    except OSError:
        return False


@dataclass
class Budget:
    """The memory budget of a block: its address-space limit and the largest RSS growth seen in one call."""

    limit: int
    peak_growth: int = 0
    peak_rss: int = 0
    peak_resettable: bool = True

    @contextlib.contextmanager
    def call(self):
        """Measure the peak RSS growth of one call (VmHWM after a reset, else ru_maxrss)."""
        self.peak_resettable = _reset_peak()
        before = _status_kib("VmRSS") * 1024
        maxrss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
        try:
            yield
        finally:
            if self.peak_resettable:
                peak = _status_kib("VmHWM") * 1024
                growth = peak - before
            else:
                peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
                growth = peak - maxrss
            self.peak_growth = max(self.peak_growth, growth)
            self.peak_rss = max(self.peak_rss, peak)


@contextlib.contextmanager
def memory_budget(extra: int = GiB):
    """The soft RLIMIT_AS at the current VmSize + ``extra`` for the block (restored after): an allocation past it is
    a MemoryError, which every verdict below counts as a failure."""
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    limit = _status_kib("VmSize") * 1024 + extra
    if hard != resource.RLIM_INFINITY:
        limit = min(limit, hard)
    resource.setrlimit(resource.RLIMIT_AS, (limit, hard))
    try:
        yield Budget(limit=limit)
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))


class Hang(BaseException):
    """A call that did not return in time (a BaseException, so that no ``except Exception`` of the code swallows it)."""


@contextlib.contextmanager
def time_limit(seconds: float, what: str):
    """Raise :class:`Hang` in the block after ``seconds``; pytest-timeout's own alarm (same signal) is put back."""
    def on_alarm(signum, frame):
        raise Hang(f"{what}: still running after {seconds:g} s")

    previous_handler = signal.signal(signal.SIGALRM, on_alarm)
    previous_delay, _ = signal.getitimer(signal.ITIMER_REAL)
    start = time.monotonic()
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous_handler)
        if previous_delay:
            signal.setitimer(signal.ITIMER_REAL, max(0.01, previous_delay - (time.monotonic() - start)))


def _where(error: BaseException) -> str:
    frames = traceback.extract_tb(error.__traceback__)
    if not frames:
        return ""
    frame = frames[-1]
    return f" at {Path(frame.filename).name}:{frame.lineno} in {frame.name}"


@dataclass
class Tally:
    """Outcomes of one target: counts by outcome, and the failures grouped by what went wrong (3 inputs each)."""

    target: str
    tried: int = 0
    counts: Counter = field(default_factory=Counter)
    failures: dict[str, list[str]] = field(default_factory=dict)
    started: float = field(default_factory=time.monotonic)

    def fail(self, problem: str, example: str) -> None:
        self.counts["FAILED"] += 1
        self.failures.setdefault(problem, [])
        if len(self.failures[problem]) < 3:
            self.failures[problem].append(example)

    def report(self, budget: Budget, figures: Any = None) -> str:
        seconds = time.monotonic() - self.started
        line = (f"[files] {self.target}: {self.tried} inputs, outcomes {dict(sorted(self.counts.items()))}, peak RSS "
                f"{budget.peak_rss / 2**20:.0f} MiB, at most {budget.peak_growth / 2**20:.1f} MiB above the RSS before "
                f"the call ({'VmHWM' if budget.peak_resettable else 'ru_maxrss'}), address space limit "
                f"{budget.limit / GiB:.2f} GiB, {seconds:.1f} s")
        print(line)
        if figures is not None:
            figures.set("inputs_tried", self.tried)
            figures.set("outcomes", dict(self.counts))
            figures.set("peak_rss_growth_mib", round(budget.peak_growth / 2**20, 1))
            figures.set("peak_rss_mib", round(budget.peak_rss / 2**20))
            figures.set("seconds", round(seconds, 1))
        return line

    def assert_clean(self) -> None:
        if self.failures:
            lines = [f"{self.target}: {self.counts['FAILED']} of {self.tried} inputs failed"]
            for problem, examples in self.failures.items():
                lines.append(f"- {problem}")
                lines.extend(f"    input: {example}" for example in examples)
            pytest.fail("\n".join(lines), pytrace=False)


def _refusal_problem(error: ValueError, names: Sequence[str]) -> str:
    """"" when ``error`` is a proper refusal: short and naming the file (one of ``names``)."""
    text = str(error)
    problems = []
    if len(text) >= MAX_MESSAGE:
        problems.append(f"a message of {len(text)} characters")
    if names and not any(name and name in text for name in names):
        problems.append("a message that does not name the file")
    return "; ".join(problems)


def attempt(tally: Tally, budget: Budget, call: Callable[[], Any], *, names: Sequence[str], example: str) -> str:
    """Run ``call`` once and count its outcome: ``ok``, ``refused`` (a proper ValueError) or a failure."""
    tally.tried += 1
    try:
        with budget.call(), time_limit(CALL_LIMIT, tally.target), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            call()
    except Hang as error:
        tally.fail(f"hang: {error}", example)
        return "hang"
    except MemoryError as error:
        tally.fail(f"MemoryError{_where(error)}", example)
        return "MemoryError"
    except ValueError as error:
        problem = _refusal_problem(error, names)
        if problem:
            tally.fail(f"{type(error).__name__} with {problem}{_where(error)}",
                       f"{example} -> {str(error)[:160]!r}")
            return "bad refusal"
        tally.counts["refused"] += 1
        return "refused"
    except Exception as error:  # noqa: BLE001 - any other exception is the finding
        tally.fail(f"{type(error).__name__}{_where(error)}", f"{example} -> {str(error)[:160]!r}")
        return type(error).__name__
    tally.counts["ok"] += 1
    return "ok"


def run_cli(argv: Sequence[str]) -> tuple[int, str]:
    """``rollflap.cli.main(argv)`` in this process: (exit status, stderr)."""
    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        status = main(list(argv))
    return status, err.getvalue()


def attempt_cli(tally: Tally, budget: Budget, argv: Sequence[str], *, example: str,
                allowed: Sequence[int] = (0, 2)) -> int | None:
    """Run the command in-process and count its exit status; another status, an exception, a traceback on stderr
    or a long stderr is a failure."""
    tally.tried += 1
    try:
        with budget.call(), time_limit(CALL_LIMIT, tally.target), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            status, err = run_cli(argv)
    except Hang as error:
        tally.fail(f"hang: {error}", example)
        return None
    except BaseException as error:  # noqa: BLE001 - main() lets this out: a traceback on the command line
        tally.fail(f"{type(error).__name__} out of main(){_where(error)}", f"{example} -> {str(error)[:160]!r}")
        return None
    problems = []
    if status not in allowed:
        problems.append(f"exit {status}")
    if "Traceback" in err:
        problems.append("a traceback on stderr")
    if len(err) >= MAX_STDERR:
        problems.append(f"{len(err)} characters on stderr")
    if problems:
        tally.fail(", ".join(problems), f"{example} -> {err[-200:]!r}")
        return status
    tally.counts[f"exit {status}"] += 1
    return status


# ------------------------------------------------------------------------------------------------- fixed: plans

PLAN_ATTACKS: dict[str, Callable[[], str]] = {
    "alias-bomb-repeats": lambda: H.alias_bomb("repeats"),
    "alias-bomb-model": lambda: H.alias_bomb("model"),
    "leaf-bomb-1e6": H.leaf_bomb,
    "deep-5000": H.deep_plan,
    "deep-5000-mappings": lambda: "roll_deg: " + "{a: [" * 2500 + "1" + "]}" * 2500 + "\n",
    "duplicate-keys": H.duplicate_key_plan,
    "python-tag": H.python_tag_plan,
}


def _plan_path(tmp_path: Path, case: str) -> Path:
    """The plan file of a fixed case: a written file, /dev/zero, or a FIFO."""
    if case == "dev-zero":
        return Path("/dev/zero")
    if case == "fifo":
        return H.make_fifo(tmp_path / "plan-fifo.yaml")
    return H.write(tmp_path / f"{case}.yaml", PLAN_ATTACKS[case]())


@pytest.mark.timeout(60)
def test_attack_files_are_the_issues():
    """The generators make what the issue describes (sizes, the length field, the bomb's expansion)."""
    assert len(H.alias_bomb("repeats").encode()) == len(H.alias_bomb("model").encode()) == 468
    assert len(H.schema_name_bomb()) == 77
    leaves = yaml.safe_load(H.leaf_bomb())["repeats"][-1]
    assert _count_leaves(leaves, {}) == 10**6
    bomb = H.zstd_bomb_recording()
    assert 370_000 < len(bomb) < 400_000
    (size, compression, compressed), = [H.chunk_parts(bomb, c) for c in H.chunks_of(bomb)][1:]
    assert (size, compression) == (H.ZSTD_BOMB_SIZE, "zstd") and len(compressed) < len(bomb)
    import zstandard
    assert zstandard.frame_content_size(compressed) == H.ZSTD_BOMB_SIZE


def _count_leaves(value, seen: dict) -> int:
    """Leaves of a list tree whose sublists are shared (aliases): counted once per reference, built once."""
    if not isinstance(value, list):
        return 1
    if id(value) not in seen:
        seen[id(value)] = sum(_count_leaves(item, seen) for item in value)
    return seen[id(value)]


# Explicit tags whose values PyYAML's constructors turn into ValueError, KeyError, TypeError or AttributeError
# (not YAMLError), some quoting the value: the strict loader must refuse each as a FileRefused naming the file.
ODD_TAGS = {
    "float-abc": "rest: !!float abc\n",
    "float-long": "rest: !!float " + "x" * 100_000 + "\n",
    "int-x": "repeats: !!int x\n",
    "int-0b2": "repeats: !!int 0b2\n",
    "bool-maybe": "repeats: !!bool maybe\n",
    "set-of-scalar": "roll_deg: !!set [1]\n",
    "map-of-sequence": "model: !!map [1]\n",
    "timestamp-x": "rest: !!timestamp x\n",
    "timestamp-month-13": "rest: !!timestamp 2001-13-45\n",
    "timestamp-feb-30": "rest: !!timestamp 2001-02-30\n",
    "control-character": "roll_deg: [10]\x1b\n",
    "c1-character": "\x82roll_deg: [10]\n",
}


@pytest.mark.timeout(60)
@pytest.mark.parametrize("case", list(ODD_TAGS))
def test_strict_loader_refuses_odd_scalars(tmp_path, case):
    """What the plan fuzz found past the issue's list: tags with values their constructors cannot build, and
    characters YAML does not allow; refused by ``load_yaml`` and ``load_plan`` as a short ValueError naming the
    file."""
    text = ODD_TAGS[case]
    path = H.write(tmp_path / f"{case}.yaml", text)
    tally = Tally(f"odd scalar {case}")
    with memory_budget() as budget:
        attempt(tally, budget, lambda: load_yaml(text=text, source="odd.yaml"), names=["odd.yaml"],
                example=f"load_yaml {case}")
        attempt(tally, budget, lambda: load_plan(path=path), names=[str(path), path.name], example=f"load_plan {case}")
    tally.report(budget)
    tally.assert_clean()
    assert tally.counts["refused"] == 2


@pytest.mark.timeout(60)
@pytest.mark.parametrize("case", [*PLAN_ATTACKS, "dev-zero", "fifo"])
def test_attack_plan_is_refused_in_bounds(tmp_path, case):
    """``load_plan`` refuses every attack plan (a ValueError naming the file, short), in bounded memory and time;
    the strict YAML loader refuses the text ones by itself."""
    path = _plan_path(tmp_path, case)
    tally = Tally(f"load_plan {case}")
    with memory_budget() as budget:
        verdict = attempt(tally, budget, lambda: load_plan(path=path), names=[str(path), path.name], example=case)
        if case in PLAN_ATTACKS:
            text = PLAN_ATTACKS[case]()
            attempt(tally, budget, lambda: load_yaml(text=text, source="attack.yaml"), names=["attack.yaml"],
                    example=f"load_yaml {case}")
    tally.report(budget)
    tally.assert_clean()
    assert verdict == "refused", f"load_plan accepted {case}"
    if case in PLAN_ATTACKS:
        assert tally.counts["refused"] == 2, f"load_yaml accepted {case}"


# ----------------------------------------------------------------------------------------- fixed: campaign folders

def _campaign(tmp_path: Path, *, done: int | None = None) -> Path:
    return H.campaign_folder(tmp_path / "campaign", PLAN, done=done)


def _changed(targets: dict[str, H.Target]) -> list[str]:
    return [f"{name}: {change}" for name, target in targets.items() if (change := target.changed())]


@pytest.mark.timeout(60)
@pytest.mark.parametrize("done", [None, 2], ids=["complete", "interrupted"])
def test_planted_links_are_never_written_through(tmp_path, done):
    """Links planted in a campaign folder point outside it; reading the folder and writing its files (the writes
    ``--resume`` makes: trials.csv, plan.yaml, report.png, a recording) leave every target as it was."""
    from rollflap_ros.campaign import report_figure, write_plan_file, write_trials_csv
    from rollflap_ros.files.writing import create_file, write_file

    out = _campaign(tmp_path, done=done)
    targets = H.plant_symlinks(out, tmp_path / "outside")
    names = [str(out), out.name, "plan.yaml", "trials.csv", *H.PLANTED]
    tally = Tally("planted links")
    state: list[Any] = []
    with memory_budget() as budget:
        attempt(tally, budget, lambda: state.append(folder_state(out=out, plan=PLAN, resume=True)), names=names,
                example="folder_state --resume")
        records = state[0].records if state else []
        runs = state[0].runs if state else []
        attempt(tally, budget, lambda: write_trials_csv(path=out / "trials.csv", records=records), names=names,
                example="write_trials_csv")
        attempt(tally, budget, lambda: write_plan_file(path=out / "plan.yaml", plan=PLAN, runs=runs), names=names,
                example="write_plan_file")
        attempt(tally, budget, lambda: report_figure(records=records, path=out / "report.png"), names=names,
                example="report_figure")
        for name in H.PLANTED:
            for overwrite in (False, True):
                verdict = attempt(tally, budget, lambda: write_file(path=out / name, data=b"x", overwrite=overwrite),
                                  names=[name], example=f"write_file {name} overwrite={overwrite}")
                if verdict != "refused":
                    tally.fail("write_file did not refuse a symbolic link", f"{name} overwrite={overwrite}")
                verdict = attempt(tally, budget, lambda: create_file(path=out / name, overwrite=overwrite).close(),
                                  names=[name], example=f"create_file {name} overwrite={overwrite}")
                if verdict != "refused":
                    tally.fail("create_file did not refuse a symbolic link", f"{name} overwrite={overwrite}")
    tally.report(budget)
    assert not _changed(targets), _changed(targets)
    tally.assert_clean()


@pytest.mark.timeout(60)
@pytest.mark.parametrize("kind", ["runs", "plan", "plan-fingerprint"])
def test_tampered_plan_file_is_refused(tmp_path, kind):
    """``plan.yaml`` tampered with (``runs: [1, 2]``; ``plan: [1, 2]`` with its fingerprint or another): refused
    with a ValueError naming it."""
    out = _campaign(tmp_path)
    (out / "plan.yaml").write_text(H.tampered_plan_file(PLAN, kind), encoding="utf-8")
    tally = Tally(f"tampered plan.yaml {kind}")
    with memory_budget() as budget:
        verdict = attempt(tally, budget, lambda: folder_state(out=out, plan=PLAN, resume=True),
                          names=[str(out / "plan.yaml"), "plan.yaml"], example=f"plan.yaml {kind}")
    tally.report(budget)
    tally.assert_clean()
    assert verdict == "refused", f"folder_state accepted a plan.yaml tampered with ({kind})"


@pytest.mark.timeout(60)
def test_long_csv_field_is_bounded(tmp_path):
    """A 200 KB field in trials.csv (csv's own field limit is 131072): read or refused, never a csv.Error."""
    out = _campaign(tmp_path)
    (out / "trials.csv").write_text(H.long_field_csv(PLAN), encoding="utf-8")
    names = [str(out / "trials.csv"), "trials.csv"]
    tally = Tally("200 KB csv field")
    with memory_budget() as budget:
        attempt(tally, budget, lambda: read_trials_csv(path=out / "trials.csv"), names=names,
                example="read_trials_csv")
        attempt(tally, budget, lambda: folder_state(out=out, plan=PLAN, resume=True), names=names,
                example="folder_state")
    tally.report(budget)
    tally.assert_clean()


@pytest.mark.timeout(60)
@pytest.mark.parametrize("entry", ["plan.yaml", "trials.csv"])
def test_fifo_in_campaign_folder_does_not_hang(tmp_path, entry):
    """A FIFO in place of plan.yaml or trials.csv: ``folder_state`` answers (refuses) instead of blocking."""
    out = _campaign(tmp_path)
    (out / entry).unlink()
    H.make_fifo(out / entry)
    tally = Tally(f"{entry} a FIFO")
    with memory_budget() as budget:
        verdict = attempt(tally, budget, lambda: folder_state(out=out, plan=PLAN, resume=True),
                          names=[str(out / entry), entry], example=f"{entry} a FIFO")
        if entry == "trials.csv":
            attempt(tally, budget, lambda: read_trials_csv(path=out / entry), names=[str(out / entry), entry],
                    example="read_trials_csv of a FIFO")
    tally.report(budget)
    tally.assert_clean()
    assert verdict == "refused"


# ------------------------------------------------------------------------------------------- fixed: recordings

VALID_RECORDINGS: dict[str, Callable[[], bytes]] = {
    "valid-zstd": lambda: H.roll_state_recording(),
    "valid-lz4": lambda: H.roll_state_recording(compression="lz4"),
    "valid-uncompressed": lambda: H.roll_state_recording(compression=""),
    "valid-unchunked": lambda: H.roll_state_recording(chunked=False),
    "valid-one-big-chunk": lambda: H.roll_state_recording(chunk_size=1 << 20, n_strokes=40),
}
ATTACK_RECORDINGS: dict[str, Callable[[], bytes]] = {
    "zstd-bomb-3GiB": H.zstd_bomb_recording,
    "zstd-bomb-declared-small": lambda: H.zstd_bomb_recording(declared=4096),
    "zstd-bomb-frame-unsized": lambda: H.zstd_bomb_recording(size=1 << 30, sized=False, declared=4096),
    "declared-2^62": H.declared_huge_recording,
    "schema-name-0xFFFFFFF0": H.schema_name_bomb,
    "empty": lambda: b"",
    "unknown-compression": H.unknown_compression_recording,
    "no-roll-field": H.rollless_recording,
}


@pytest.mark.timeout(60)
@pytest.mark.parametrize("case", [*VALID_RECORDINGS, "unfinished"])
def test_valid_recordings_still_read(tmp_path, case):
    """No false refusal: valid recordings (zstd, lz4, none, unchunked, one 0.5 MB chunk) are read whole and
    identified (exit 0); an unfinished one (no summary) is read up to its end."""
    data = H.roll_state_recording(finished=False) if case == "unfinished" else VALID_RECORDINGS[case]()
    path = H.write(tmp_path / f"{case}.mcap", data)
    with memory_budget(), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        messages = list(read_messages(path))
        status, err = run_cli(["identify", str(path)])
    assert len(messages) == len(H.flight(40 if case == "valid-one-big-chunk" else 4))
    assert status == 0 and "Traceback" not in err, err
    if case != "unfinished":
        open_mcap(path=path).close()
        assert set(read_parameters(path)) == set(H.PARAMETERS)


@pytest.mark.timeout(60)
@pytest.mark.parametrize("case", list(ATTACK_RECORDINGS))
def test_attack_recording_is_refused_in_bounds(tmp_path, case):
    """Every attack recording: the readers succeed or refuse (a ValueError naming the file), in bounded memory;
    ``rollflap identify`` exits 2 without a traceback."""
    path = H.write(tmp_path / f"{case}.mcap", ATTACK_RECORDINGS[case]())
    names = [str(path), path.name]
    tally = Tally(f"recording {case}")
    with memory_budget() as budget:
        attempt(tally, budget, lambda: open_mcap(path=path).close(), names=names, example=f"open_mcap {case}")
        attempt(tally, budget, lambda: sum(1 for _ in read_messages(path)), names=names,
                example=f"read_messages {case}")
        attempt(tally, budget, lambda: read_parameters(path), names=names, example=f"read_parameters {case}")
        attempt_cli(tally, budget, ["identify", str(path)], example=f"identify {case}", allowed=(2,))
    tally.report(budget)
    tally.assert_clean()


# ---------------------------------------------------------------------------- fixed: the command in a child process

@dataclass(frozen=True)
class CampaignRun:
    argv: list[str]
    targets: dict[str, H.Target]


def _campaign_cases(root: Path) -> dict[str, CampaignRun]:
    cases: dict[str, CampaignRun] = {}
    for case in [*PLAN_ATTACKS, "dev-zero", "fifo"]:
        folder = root / case
        folder.mkdir()
        plan = _plan_path(folder, case)
        cases[f"plan {case}"] = CampaignRun([str(plan), "--out", str(folder / "out")], {})
    plan_file = H.write(root / "plan.yaml", H.VALID_PLAN_TEXT)
    for done in (None, 2):
        folder = H.campaign_folder(root / f"links-{done}", PLAN, done=done)
        targets = H.plant_symlinks(folder, root / f"outside-{done}")
        cases[f"links {'complete' if done is None else 'interrupted'}"] = CampaignRun(
            [str(plan_file), "--out", str(folder), "--resume"], targets)
    for kind in ("runs", "plan", "plan-fingerprint"):
        folder = H.campaign_folder(root / f"tampered-{kind}", PLAN)
        (folder / "plan.yaml").write_text(H.tampered_plan_file(PLAN, kind), encoding="utf-8")
        cases[f"tampered {kind}"] = CampaignRun([str(plan_file), "--out", str(folder), "--resume"], {})
    folder = H.campaign_folder(root / "long-field", PLAN)
    (folder / "trials.csv").write_text(H.long_field_csv(PLAN), encoding="utf-8")
    cases["csv 200 KB field"] = CampaignRun([str(plan_file), "--out", str(folder), "--resume"], {})
    return cases


CAMPAIGN_CASES = [*(f"plan {c}" for c in [*PLAN_ATTACKS, "dev-zero", "fifo"]), "links complete",
                  "links interrupted", "tampered runs", "tampered plan", "tampered plan-fingerprint",
                  "csv 200 KB field"]
CHILD_LIMIT = 45.0           # the longest a child may run [s]
CHILD_MEMORY = 3 * GiB       # its address space


def _child_limits() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (CHILD_MEMORY, CHILD_MEMORY))


@pytest.fixture(scope="module")
def campaign_runs(tmp_path_factory):
    """Every ``python -m rollflap_ros campaign`` case started at once (they share the two cores), from the repository
    so that the source tree runs (not the venv's installed copy), each with a time and an address-space limit; each
    test waits for its own. ``--wait 1``: a case that got as far as looking for
    a rig gives up after a second (exit 1)."""
    root = tmp_path_factory.mktemp("campaign-runs")
    cases = _campaign_cases(root)
    processes = {}
    for name, case in cases.items():
        processes[name] = (subprocess.Popen([str(PYTHON), "-m", "rollflap_ros", "campaign", *case.argv, "--wait", "1"],
                                            cwd=REPO, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                            stderr=subprocess.PIPE, preexec_fn=_child_limits),
                           time.monotonic())
    results: dict[str, tuple[int | None, str, float]] = {}

    def result(name: str) -> tuple[int | None, str, float]:
        if name not in results:
            process, started = processes[name]
            try:
                _, err = process.communicate(timeout=max(0.1, started + CHILD_LIMIT - time.monotonic()))
                results[name] = (process.returncode, err.decode(errors="replace"), time.monotonic() - started)
            except subprocess.TimeoutExpired:
                process.kill()
                _, err = process.communicate()
                results[name] = (None, err.decode(errors="replace"), time.monotonic() - started)
        return results[name]

    yield cases, result
    for process, _ in processes.values():
        if process.poll() is None:
            process.kill()
            process.wait()


@pytest.mark.timeout(90)
@pytest.mark.parametrize("case", CAMPAIGN_CASES)
def test_campaign_command_refuses_attack(campaign_runs, case):
    """``rollflap campaign`` on each attack: exit 2 with a short reason, no traceback, in time; planted links'
    targets unchanged."""
    cases, result = campaign_runs
    status, err, seconds = result(case)
    print(f"[files] campaign {case}: exit {status} in {seconds:.1f} s: {err.strip()[-160:]!r}")
    assert status is not None, f"still running after {CHILD_LIMIT:g} s (killed); stderr {err[-300:]!r}"
    assert "Traceback" not in err, err[-1500:]
    assert status == 2, f"exit {status}: {err[-500:]!r}"
    assert len(err) < MAX_STDERR, f"{len(err)} characters on stderr"
    assert not _changed(cases[case].targets), _changed(cases[case].targets)


# ------------------------------------------------------------------------------------------------- fuzz: plans

PLAN_KEYS = list(DEFAULTS)
SCALARS = st.one_of(
    st.none(), st.booleans(), st.integers(-10**20, 10**20), st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12), st.sampled_from(["nan", ".inf", "1e309", "triangular", "smooth", "0x10", "1_000", "~"]))
KEYS = st.one_of(st.sampled_from([*PLAN_KEYS, *STROKE_KEYS, "c_star", "i_star", "u_star", "runs", "plan"]),
                 st.text(max_size=8), st.integers(-3, 3))
VALUES = st.recursive(SCALARS, lambda inner: st.one_of(st.lists(inner, max_size=5),
                                                       st.dictionaries(KEYS, inner, max_size=5)), max_leaves=16)
NUMBER = st.one_of(st.floats(-400, 400), st.integers(-5, 20_000), VALUES)
STROKE = st.fixed_dictionaries({}, optional={k: NUMBER for k in STROKE_KEYS})
PLANS = st.fixed_dictionaries({}, optional={
    "roll_deg": st.one_of(st.lists(NUMBER, max_size=6), VALUES),
    "strokes": st.one_of(st.lists(STROKE, max_size=3), VALUES),
    "repeats": NUMBER, "stroke_duration": NUMBER, "rest": NUMBER,
    "profile": st.one_of(st.sampled_from(["triangular", "smooth", "square"]), VALUES),
    "model": st.one_of(st.fixed_dictionaries({}, optional={k: NUMBER for k in ("c_star", "i_star", "u_star")}),
                       VALUES),
    "junk": VALUES})
TAGS = ["!!python/object/apply:os.system ['true']", "!!python/name:os.system", "!!binary aGVsbG8=", "!!set {a, b}",
        "!!omap [a: 1]", "!!timestamp 2001-12-14", "!custom 1", "!!float nan", "!!str 3", "!!int '7'", "!!null ''",
        "!!float", "!!int", "!!bool", "!!timestamp", "!!set", "!!map", "!!seq", "!!binary"]


def _dump(document: Any, flow: bool) -> str:
    return yaml.safe_dump(document, default_flow_style=flow, sort_keys=False, allow_unicode=True)


@st.composite
def plan_texts(draw) -> tuple[str, str]:
    """(YAML text, what it is): a dumped plan-like document, one with shared (aliased) parts, a small alias bomb,
    a dumped plan mutated as text (duplicate lines, tags, anchors and aliases, deep brackets, merge keys, stray
    characters, several documents, cut short), or any text."""
    kind = draw(st.sampled_from(["plan", "aliased", "bomb", "mutated", "mutated", "text"]))
    if kind == "plan":
        return _dump(draw(PLANS), draw(st.booleans())), kind
    if kind == "aliased":
        shared = draw(st.one_of(st.lists(NUMBER, min_size=1, max_size=4), STROKE, VALUES.filter(
            lambda v: isinstance(v, (list, dict)))))
        document = draw(PLANS)
        key = draw(st.sampled_from(PLAN_KEYS))
        document[key] = [shared] * draw(st.integers(2, 5)) if draw(st.booleans()) else shared
        document[draw(st.sampled_from(PLAN_KEYS))] = shared
        return _dump(document, draw(st.booleans())), f"{kind} under {key}"
    if kind == "bomb":
        levels, fan = draw(st.integers(1, 5)), draw(st.integers(1, 9))
        key = draw(st.sampled_from(PLAN_KEYS))
        lines = ["roll_deg: [10]" if key != "roll_deg" else "repeats: 1", f"{key}:",
                 f"  - &l0 [{', '.join(['1'] * fan)}]"]
        lines += [f"  - &l{k} [{', '.join([f'*l{k - 1}'] * fan)}]" for k in range(1, levels)]
        return "\n".join(lines) + "\n", f"bomb {fan}^{levels} under {key}"
    if kind == "mutated":
        text = _dump(draw(PLANS) or dict(H.VALID_PLAN), draw(st.booleans()))
        lines = text.splitlines() or [""]
        ops = []
        for _ in range(draw(st.integers(1, 3))):
            op = draw(st.sampled_from(["duplicate", "tag", "anchor", "deep", "merge", "char", "documents", "cut",
                                       "long"]))
            ops.append(op)
            i = draw(st.integers(0, len(lines) - 1))
            if op == "duplicate":
                lines.insert(draw(st.integers(0, len(lines))), lines[i])
            elif op == "tag":
                lines[i] = lines[i].replace(": ", f": {draw(st.sampled_from(TAGS))} ", 1) if ": " in lines[i] \
                    else lines[i] + " " + draw(st.sampled_from(TAGS))
            elif op == "anchor":
                j = draw(st.integers(0, len(lines) - 1))
                lines[i] = lines[i].replace(": ", ": &x ", 1) if ": " in lines[i] else lines[i]
                lines[j] = lines[j].split(": ", 1)[0] + ": *x" if ": " in lines[j] else lines[j] + " *x"
            elif op == "deep":
                n = draw(st.integers(1, 400))
                lines[i] = lines[i].split(": ", 1)[0] + ": " + "[" * n + "1" + "]" * n if ": " in lines[i] \
                    else "[" * n + "]" * n
            elif op == "merge":
                lines.insert(i, "<<: {repeats: 2}")
            elif op == "char":
                j = draw(st.integers(0, len(lines[i])))
                lines[i] = lines[i][:j] + draw(st.characters()) + lines[i][j:]
            elif op == "documents":
                lines.insert(i, "---")
            elif op == "cut":
                lines = lines[:i] + [lines[i][:draw(st.integers(0, len(lines[i])))]]
            elif op == "long":
                lines[i] = lines[i] + " " + "9" * draw(st.sampled_from([100, 5000, 100_000]))
        return "\n".join(lines) + "\n", "mutated: " + ", ".join(ops)
    return draw(st.text(max_size=200)), kind


def _show(text: str) -> str:
    return repr(text) if len(text) <= 200 else f"{text[:160]!r}... ({len(text)} characters)"


@pytest.mark.timeout(120)
def test_fuzz_plan_yaml(tmp_path, figures):
    """Plan YAML for the strict loader (``load_yaml``) and for ``load_plan`` (as a file; some as raw bytes)."""
    tally = Tally("fuzz plan YAML (load_yaml + load_plan)")
    folder = Path(tempfile.mkdtemp(dir=tmp_path))
    path = folder / "fuzz-plan.yaml"

    @settings(max_examples=300, **FUZZ)
    @given(plan_texts(), st.one_of(st.none(), st.binary(max_size=120)))
    def run(generated, raw):
        text, kind = generated
        attempt(tally, budget, lambda: load_yaml(text=text, source="fuzz-plan.yaml"), names=["fuzz-plan.yaml"],
                example=f"load_yaml [{kind}] {_show(text)}")
        if raw is not None:
            path.write_bytes(raw)
            example = f"load_plan raw bytes {raw!r}"
        else:
            path.write_text(text, encoding="utf-8")
            example = f"load_plan [{kind}] {_show(text)}"
        attempt(tally, budget, lambda: load_plan(path=path), names=[str(path), path.name], example=example)

    with memory_budget() as budget:
        run()
    tally.report(budget, figures)
    tally.assert_clean()


# ---------------------------------------------------------------------------------------- fuzz: campaign folders

CELLS = st.one_of(st.text(max_size=30), st.sampled_from(["nan", "inf", "-1", "1e400", "true", "", "9" * 40, "x"]))


@st.composite
def campaign_folders(draw) -> dict[str, Any]:
    """A description of a campaign folder: what plan.yaml and trials.csv are, which links are planted."""
    spec: dict[str, Any] = {"plan_kind": draw(st.sampled_from(
        ["valid", "valid", "runs", "plan", "fingerprint", "document", "mutated", "bytes", "missing", "folder",
         "link-outside", "link-dangling", "empty"])),
        "csv_kind": draw(st.sampled_from(
        ["valid", "some", "cells", "cells", "long-field", "header", "duplicate-row", "unknown-trial", "bytes",
         "missing", "folder", "link-outside", "empty", "cut"])),
        "resume_plan": draw(st.sampled_from(["same", "same", "other"])),
        "links": draw(st.lists(st.sampled_from(H.PLANTED), unique=True, max_size=4)),
        "dangling": draw(st.booleans())}
    if spec["plan_kind"] in ("runs", "plan", "fingerprint", "document"):
        spec["value"] = draw(VALUES)
    if spec["plan_kind"] == "mutated":
        spec["mutation"] = draw(st.tuples(st.integers(0, 10**6), st.sampled_from(["cut", "duplicate", "alias"])))
    if spec["plan_kind"] == "bytes" or spec["csv_kind"] == "bytes":
        spec["bytes"] = draw(st.binary(max_size=200))
    if spec["csv_kind"] == "some":
        spec["done"] = draw(st.integers(0, PLAN.n_trials))
    if spec["csv_kind"] == "cells":
        spec["cells"] = draw(st.lists(st.tuples(st.integers(1, PLAN.n_trials), st.integers(0, 40), CELLS),
                                      min_size=1, max_size=4))
    if spec["csv_kind"] == "long-field":
        spec["size"] = draw(st.sampled_from([1000, 131_072, 131_073, 200_000]))
        spec["column"] = draw(st.integers(0, 30))
    if spec["csv_kind"] == "header":
        spec["header"] = draw(st.sampled_from(["drop", "rename", "swap", "extra"]))
    if spec["csv_kind"] == "cut":
        spec["cut"] = draw(st.integers(0, 10**6))
    return spec


def _build_folder(root: Path, spec: dict[str, Any]) -> tuple[Path, dict[str, H.Target], list[Path]]:
    """The folder ``spec`` describes, under ``root``; returns it, the targets of its links and paths that must stay
    absent (targets of dangling links)."""
    from rollflap_ros.campaign import CSV_FIELDS

    out = H.campaign_folder(root / "campaign", PLAN, recording=b"\x89MCAP0\r\n")
    outside = root / "outside"
    targets: dict[str, H.Target] = {}
    absent: list[Path] = []
    plan_text = H.plan_file_text(H.plan_document(PLAN, runs=[H.run_entry(1)]))
    kind = spec["plan_kind"]
    plan_path = out / "plan.yaml"
    if kind == "runs":
        plan_path.write_text(H.plan_file_text(H.plan_document(PLAN, runs=spec["value"] if isinstance(
            spec["value"], list) else [spec["value"]])), encoding="utf-8")
    elif kind == "plan":
        plan_path.write_text(H.plan_file_text(H.plan_document(PLAN, plan_value=spec["value"])), encoding="utf-8")
    elif kind == "fingerprint":
        plan_path.write_text(H.plan_file_text(H.plan_document(PLAN, fingerprint=spec["value"])), encoding="utf-8")
    elif kind == "document":
        plan_path.write_text(yaml.safe_dump(spec["value"]), encoding="utf-8")
    elif kind == "mutated":
        at, how = spec["mutation"]
        at %= len(plan_text)
        text = plan_text[:at] if how == "cut" else plan_text + plan_text.splitlines()[-1] + "\n" \
            if how == "duplicate" else plan_text.replace("fingerprint: ", "fingerprint: &f ", 1) + "x: *f\n"
        plan_path.write_text(text, encoding="utf-8")
    elif kind == "bytes":
        plan_path.write_bytes(spec["bytes"])
    elif kind == "missing":
        plan_path.unlink()
    elif kind == "folder":
        plan_path.unlink()
        plan_path.mkdir()
    elif kind in ("link-outside", "link-dangling"):
        plan_path.unlink()
        target = outside / "plan.yaml.target"
        if kind == "link-outside":
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_text(plan_text, encoding="utf-8")
            targets["plan.yaml"] = H.Target(target, target.read_bytes(), os.stat(target).st_mtime_ns)
        else:
            absent.append(target)
        os.symlink(target, plan_path)
    elif kind == "empty":
        plan_path.write_bytes(b"")

    rows = H.trial_rows(PLAN, done=spec.get("done"))
    kind = spec["csv_kind"]
    csv_path = out / "trials.csv"
    if kind == "cells":
        for row, column, value in spec["cells"]:
            rows[min(row, len(rows) - 1)][column % len(CSV_FIELDS)] = value
    elif kind == "long-field":
        rows[1][spec["column"] % len(CSV_FIELDS)] = "7" * spec["size"]
    elif kind == "header":
        how = spec["header"]
        rows[0] = rows[0][1:] if how == "drop" else ["x", *rows[0][1:]] if how == "rename" else \
            [rows[0][1], rows[0][0], *rows[0][2:]] if how == "swap" else [*rows[0], "extra"]
    elif kind == "duplicate-row":
        rows.append(list(rows[1]))
    elif kind == "unknown-trial":
        rows[1][0] = "roll99.r7"
    text = H.csv_text(rows)
    if kind in ("valid", "some", "cells", "long-field", "header", "duplicate-row", "unknown-trial"):
        csv_path.write_text(text, encoding="utf-8")
    elif kind == "bytes":
        csv_path.write_bytes(spec["bytes"])
    elif kind == "missing":
        csv_path.unlink()
    elif kind == "folder":
        csv_path.unlink()
        csv_path.mkdir()
    elif kind == "link-outside":
        csv_path.unlink()
        target = outside / "trials.csv.target"
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text(text, encoding="utf-8")
        targets["trials.csv"] = H.Target(target, target.read_bytes(), os.stat(target).st_mtime_ns)
        os.symlink(target, csv_path)
    elif kind == "empty":
        csv_path.write_bytes(b"")
    elif kind == "cut":
        csv_path.write_text(text[:spec["cut"] % max(1, len(text))], encoding="utf-8")

    if spec["dangling"]:
        for name in spec["links"]:
            target = outside / f"{name}.dangling"
            absent.append(target)
            os.symlink(target, out / name)
    else:
        targets.update(H.plant_symlinks(out, outside, spec["links"]))
    return out, targets, absent


@pytest.mark.timeout(120)
def test_fuzz_campaign_folders(tmp_path, figures):
    """Campaign folders for ``folder_state`` (``--resume`` with the same plan or another, and a new campaign into
    it) and ``read_trials_csv``; when the folder is accepted, trials.csv and plan.yaml are written back as a run
    would. No planted link's target is ever written, no dangling link's target created."""
    from rollflap_ros.campaign import write_plan_file, write_trials_csv

    tally = Tally("fuzz campaign folders (folder_state + read_trials_csv + writes)")

    @settings(max_examples=150, **FUZZ)
    @given(campaign_folders())
    def run(spec):
        root = Path(tempfile.mkdtemp(dir=tmp_path))
        out, targets, absent = _build_folder(root, spec)
        example = f"{spec}"[:400]
        names = [str(out), out.name, "plan.yaml", "trials.csv", *H.PLANTED]
        plan = PLAN if spec["resume_plan"] == "same" else OTHER_PLAN
        state: list[Any] = []
        attempt(tally, budget, lambda: state.append(folder_state(out=out, plan=plan, resume=True)), names=names,
                example=f"folder_state --resume {example}")
        attempt(tally, budget, lambda: folder_state(out=out, plan=plan, resume=False), names=names,
                example=f"folder_state new {example}")
        if (out / "trials.csv").exists() or os.path.lexists(out / "trials.csv"):
            attempt(tally, budget, lambda: read_trials_csv(path=out / "trials.csv"), names=names,
                    example=f"read_trials_csv {example}")
        if state:
            attempt(tally, budget, lambda: write_trials_csv(path=out / "trials.csv", records=state[0].records),
                    names=names, example=f"write_trials_csv {example}")
            attempt(tally, budget, lambda: write_plan_file(path=out / "plan.yaml", plan=plan, runs=state[0].runs),
                    names=names, example=f"write_plan_file {example}")
        changed = _changed(targets) + [f"{p} was created" for p in absent if os.path.lexists(p)]
        if changed:
            tally.fail("a link's target was written: " + "; ".join(sorted({c.split(":")[0] for c in changed})),
                       f"{example} -> {changed}")

    with memory_budget() as budget:
        run()
    tally.report(budget, figures)
    tally.assert_clean()


# ------------------------------------------------------------------------------------------- fuzz: recordings

BASES = {"zstd": {}, "lz4": {"compression": "lz4"}, "uncompressed": {"compression": ""},
         "unchunked": {"chunked": False}, "unfinished": {"finished": False}}
HUGE = [2**64 - 1, 2**63, 2**62, 2**32 - 16, 2**32 - 1, 2**31, 2**24]


@st.composite
def mutated_recordings(draw) -> tuple[bytes, str]:
    """(MCAP bytes, how they were made): a valid recording, at most one chunk rebuilt (recompressed; declared
    larger, smaller or absurdly; padded with up to 300 MiB of zeros; its compression renamed), then 0 to 3 byte
    mutations (cut at an offset, bits flipped, a length field inflated, bytes spliced in or cut out)."""
    base = draw(st.sampled_from(sorted(BASES)))
    data = H.roll_state_recording(**BASES[base])
    steps = [base]
    chunks = H.chunks_of(data)
    chunk_op = draw(st.sampled_from(["none", "none", "recompress", "declare", "zeros", "compression"]))
    if chunk_op != "none" and chunks:
        index = draw(st.integers(0, len(chunks) - 1))
        chunk = chunks[index]
        if chunk_op == "recompress":
            compression = draw(st.sampled_from(["", "zstd", "lz4"]))
            data = H.rechunk(data, chunk, compression=compression)
            steps.append(f"chunk {index} recompressed as {compression or 'none'}")
        elif chunk_op == "declare":
            declared = draw(st.one_of(st.sampled_from([0, 1, *HUGE]), st.integers(0, 2**64 - 1)))
            factor = draw(st.sampled_from([None, 0.5, 2.0, 1000.0]))
            data = H.rechunk(data, chunk, declared=None if factor else declared, declared_factor=factor)
            steps.append(f"chunk {index} declares {'x%g' % factor if factor else declared}")
        elif chunk_op == "zeros":
            zeros = draw(st.sampled_from([1 << 10, 1 << 20, 16 << 20, 300 << 20]))
            declare = draw(st.sampled_from(["true", "small", "huge"]))
            data = H.rechunk(data, chunk, compression="zstd", extra_zeros=zeros,
                             declared=None if declare == "true" else 4096 if declare == "small" else 2**40)
            steps.append(f"chunk {index} + {zeros} zero bytes (zstd), declared {declare}")
        else:
            compression = draw(st.sampled_from(["", "zstd", "lz4", "brotli", "ZSTD", "x" * 300, "zstd\0"]))
            data = H.with_compression(data, chunk, compression)
            steps.append(f"chunk {index} compression renamed {compression[:12]!r}")
    for _ in range(draw(st.integers(0 if len(steps) > 1 else 1, 3))):
        op = draw(st.sampled_from(["cut", "flip", "flip", "inflate", "inflate", "splice"]))
        if op == "cut":
            at = draw(st.integers(0, len(data)))
            data = data[:at]
            steps.append(f"cut at {at}")
        elif op == "flip" and data:
            buffer = bytearray(data)
            flips = draw(st.lists(st.tuples(st.integers(0, len(data) - 1), st.integers(0, 7)), min_size=1,
                                  max_size=8))
            for at, bit in flips:
                buffer[at] ^= 1 << bit
            data = bytes(buffer)
            steps.append(f"bits flipped at {[at for at, _ in flips]}")
        elif op == "inflate":
            fields = H.length_fields(data)
            if fields:
                at, width = fields[draw(st.integers(0, len(fields) - 1))]
                top = 2 ** (8 * width) - 1
                value = draw(st.one_of(st.sampled_from([v for v in HUGE if v <= top] + [top]),
                                       st.integers(0, top)))
                data = data[:at] + value.to_bytes(width, "little") + data[at + width:]
                steps.append(f"length at {at} ({width} bytes) := {value}")
        elif op == "splice":
            at = draw(st.integers(0, len(data)))
            insert, cut = draw(st.binary(max_size=40)), draw(st.integers(0, 40))
            data = data[:at] + insert + data[at + cut:]
            steps.append(f"{len(insert)} bytes in, {cut} out at {at}")
    return data, "; ".join(steps)


@pytest.mark.timeout(150)
def test_fuzz_recording_readers(tmp_path, figures):
    """Mutated recordings for ``open_mcap``, ``read_messages`` (read through) and ``read_parameters``."""
    tally = Tally("fuzz recordings (open_mcap + read_messages + read_parameters)")
    path = tmp_path / "fuzz.mcap"
    names = [str(path), path.name]

    @settings(max_examples=250, **FUZZ)
    @given(mutated_recordings())
    def run(made):
        data, how = made
        path.write_bytes(data)
        example = f"{how} ({len(data)} bytes)"
        attempt(tally, budget, lambda: open_mcap(path=path).close(), names=names, example=f"open_mcap {example}")
        attempt(tally, budget, lambda: sum(1 for _ in read_messages(path)), names=names,
                example=f"read_messages {example}")
        attempt(tally, budget, lambda: read_parameters(path), names=names, example=f"read_parameters {example}")

    with memory_budget() as budget:
        run()
    tally.report(budget, figures)
    tally.assert_clean()


@pytest.mark.timeout(150)
def test_fuzz_identify_command(tmp_path, figures):
    """Mutated recordings for ``rollflap identify`` (in-process ``main``): exit 0 or 2, no traceback, short stderr."""
    tally = Tally("fuzz recordings (rollflap identify)")
    path = tmp_path / "fuzz.mcap"

    @settings(max_examples=100, **FUZZ)
    @given(mutated_recordings())
    def run(made):
        data, how = made
        path.write_bytes(data)
        attempt_cli(tally, budget, ["identify", str(path)], example=f"identify {how} ({len(data)} bytes)")

    with memory_budget() as budget:
        run()
    tally.report(budget, figures)
    tally.assert_clean()
