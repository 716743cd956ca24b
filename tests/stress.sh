#!/usr/bin/env bash
# The standing flake check: run chosen tests N times beside K CPU-bound load processes, and print per test id how
# many of the N runs it failed in. Not part of `make test` (it takes N times as long, and loads the machine).
#
# Usage: tests/stress.sh [-n RUNS] [-k LOAD] [-t TIMEOUT] [-o LOGDIR] [--] TEST...
#
#   TEST      test files, directories or node ids, as pytest takes them (tests/test_driver_node.py,
#             'tests/hil/test_hil_faults.py::test_a_device_restart_mid_stroke_is_reported_interrupted_and_the_next_stroke_flies')
#   -n RUNS   how many times pytest runs them (default 5)
#   -k LOAD   CPU-bound processes (`while True: pass`) beside them the whole time (default 2)
#   -t TIMEOUT  seconds for everything (default 1800): a run still going at the end is stopped, the runs not
#             started are left out, and the counts say how many runs each figure is out of
#   -o LOGDIR where each run's pytest output goes (default: a new temporary directory; printed at the end)
#
# Environment: PYTHON (default .venv/bin/python), PYTEST_ARGS (more pytest options, e.g. "-x" or "-m 'not slow'").
# ROS_AUTOMATIC_DISCOVERY_RANGE is LOCALHOST. A test counts as failed in a run when it failed or errored (in setup,
# call or teardown), when it has no result in that run, or when pytest died while it ran (a segfault in its
# teardown comes after its PASSED; the time running out): the dead run's status is printed beside it.
# Exit status: 0 if no test failed in any run, 1 if some did, 2 on a usage error or if nothing was collected.
#
# Example (the issue 27 check: about 5 x the file's run time):
#   tests/stress.sh -n 5 -k 2 -t 1500 tests/test_driver_node.py
set -u

REPO=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
PY=${PYTHON:-$REPO/.venv/bin/python}
RUNS=5 LOAD=2 TIMEOUT=1800 LOGDIR=""

usage() { sed -n '2,/^set -u/p' "${BASH_SOURCE[0]}" | sed -e '$d' -e 's/^# \{0,1\}//' >&2; exit 2; }
while getopts "n:k:t:o:h" opt; do
    case $opt in
        n) RUNS=$OPTARG ;;
        k) LOAD=$OPTARG ;;
        t) TIMEOUT=$OPTARG ;;
        o) LOGDIR=$OPTARG ;;
        *) usage ;;
    esac
done
shift $((OPTIND - 1))
[ $# -gt 0 ] || usage
for value in "$RUNS" "$LOAD" "$TIMEOUT"; do
    case $value in ''|*[!0-9]*) echo "stress.sh: -n, -k and -t take whole numbers, got '$value'" >&2; exit 2 ;; esac
done
[ "$RUNS" -ge 1 ] && [ "$TIMEOUT" -ge 1 ] || { echo "stress.sh: -n and -t must be at least 1" >&2; exit 2; }

export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
[ -n "$LOGDIR" ] || LOGDIR=$(mktemp -d "${TMPDIR:-/tmp}/rollflap-stress.XXXXXX")
mkdir -p "$LOGDIR"
cd "$REPO" || exit 2

LOAD_PIDS=()
RUN_PID=""
cleanup() {
    [ -n "$RUN_PID" ] && kill -TERM "$RUN_PID" 2>/dev/null
    for pid in "${LOAD_PIDS[@]}"; do kill -TERM "$pid" 2>/dev/null; done
    wait 2>/dev/null
}
trap cleanup EXIT
trap 'exit 130' INT TERM

deadline=$(( $(date +%s) + TIMEOUT ))

# The test ids, collected once without load: a test with no result in a run counts as failed there.
# shellcheck disable=SC2086 # PYTEST_ARGS is a list of options
"$PY" -m pytest --collect-only -q -p no:cacheprovider ${PYTEST_ARGS:-} "$@" > "$LOGDIR/collect.txt" 2>&1
grep '::' "$LOGDIR/collect.txt" > "$LOGDIR/ids.txt"
if [ ! -s "$LOGDIR/ids.txt" ]; then
    echo "stress.sh: no test collected from: $*" >&2
    tail -n 20 "$LOGDIR/collect.txt" >&2
    exit 2
fi
echo "stress.sh: $(wc -l < "$LOGDIR/ids.txt") test(s), $RUNS run(s) beside $LOAD CPU-bound process(es)," \
     "at most ${TIMEOUT} s; logs in $LOGDIR"

for _ in $(seq 1 "$LOAD"); do
    "$PY" -c 'while True: pass' &
    LOAD_PIDS+=($!)
done

done_runs=0
for run in $(seq 1 "$RUNS"); do
    left=$(( deadline - $(date +%s) ))
    if [ "$left" -le 0 ]; then
        echo "stress.sh: out of time after $done_runs run(s)"
        break
    fi
    started=$(date +%s)
    # -v: one result line per test as it ends, so a run that dies part way still says which tests passed.
    # shellcheck disable=SC2086
    timeout --kill-after=10 "$left" "$PY" -m pytest -v -p no:cacheprovider ${PYTEST_ARGS:-} "$@" \
        > "$LOGDIR/run$run.txt" 2>&1 &
    RUN_PID=$!
    wait "$RUN_PID"
    status=$?
    RUN_PID=""
    echo "$status" > "$LOGDIR/run$run.status"
    done_runs=$run
    echo "stress.sh: run $run of $RUNS: pytest exit $status in $(( $(date +%s) - started )) s"
done

"$PY" - "$LOGDIR" "$done_runs" <<'EOF'
import re
import sys
from pathlib import Path

logdir, runs = Path(sys.argv[1]), int(sys.argv[2])

ids = [line.strip() for line in (logdir / "ids.txt").read_text().splitlines() if line.strip()]
result = re.compile(r"^(\S+::\S.*?) (PASSED|FAILED|ERROR|SKIPPED|XFAIL|XPASS)\b")
failed = {test: 0 for test in ids}
skipped = {test: 0 for test in ids}
died = {test: [] for test in ids}  # pytest exit statuses of the runs that died while the test ran
for run in range(1, runs + 1):
    outcomes: dict[str, set[str]] = {}
    running = None  # with -v, pytest writes a test's id when it starts: the last one written was running at the end
    for line in (logdir / f"run{run}.txt").read_text(errors="replace").splitlines():
        match = result.match(line)
        if match:
            outcomes.setdefault(match.group(1), set()).add(match.group(2))
        running = next((test for test in ids if line.startswith(test + " ")), running)
    status = int((logdir / f"run{run}.status").read_text())
    if status not in (0, 1) and running is not None:  # 1: tests failed; anything else: pytest did not finish
        died[running].append(status)
    for test in ids:
        seen = outcomes.get(test, set())
        died_here = status not in (0, 1) and test == running  # its result line may say PASSED all the same
        if seen & {"FAILED", "ERROR"} or not seen & {"PASSED", "SKIPPED", "XFAIL", "XPASS"} or died_here:
            failed[test] += 1
        elif "SKIPPED" in seen:
            skipped[test] += 1
print(f"\nfailures out of {runs} run(s), per test:")
for test in ids:
    notes = ([f"{skipped[test]} skipped"] if skipped[test] else []) + [
        f"pytest died (exit {status}) while it ran" for status in died[test]]
    print(f"{failed[test]:3d}/{runs}  {test}" + (f"  ({'; '.join(notes)})" if notes else ""))
sys.exit(1 if any(failed.values()) or runs == 0 else 0)
EOF
