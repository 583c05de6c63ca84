#!/usr/bin/env bash
# Train a suite's next cells on a machine with a GPU in one time-boxed call, in the current folder (its
# results/), and pick up where the last call stopped. Each call starts on a bare machine: the state a call
# leaves (the finished runs as an export, the resume files of the jobs it stopped) is a folder that the next
# call reads back, and the finished runs are what the 2-core machine imports (`harness import`). Nothing in
# the project depends on this script.
#
#   scripts/device_grid.sh --suite kitchen --budget paper --archs transformer --minutes 8 \
#       --state device-state --out "$OUT"
#
# Options (defaults in brackets):
#   --suite S, --budget B [paper]    the grid, as `harness run` takes them
#   --methods M, --archs A, --seed-ids I, --precision P, --set F=V (repeatable): passed to `harness run`
#   --minutes N [8]                  stop training after N minutes (--seconds for shorter), then export
#   --workers W [cores / 2]            processes sharing the GPU, cores / W threads each
#   --device D [auto]                cuda, cpu or auto (the test runs it on the CPU)
#   --state DIR                      the last call's output (its runs.tar.gz and staging.tar), if any
#   --out DIR [device-out]           where this call leaves runs.tar.gz (the export), staging.tar (the
#                                    stopped jobs' resume files), log.txt
#   --wheels DIR                     install these wheels first (no index: for a machine without one)
#
# Then, on the 2-core machine:  tar xzf DIR/runs.tar.gz -C /tmp && harness import /tmp/export
set -euo pipefail

suite="" budget=paper minutes=8 seconds="" workers="" device=auto state="" out=device-out wheels=""
pass=()
while (($#)); do
  case "$1" in
    --suite) suite=$2; shift 2 ;;
    --budget) budget=$2; shift 2 ;;
    --minutes) minutes=$2; shift 2 ;;
    --seconds) seconds=$2; shift 2 ;;
    --workers) workers=$2; shift 2 ;;
    --device) device=$2; shift 2 ;;
    --state) state=$2; shift 2 ;;
    --out) out=$2; shift 2 ;;
    --wheels) wheels=$2; shift 2 ;;
    --methods|--archs|--seed-ids|--set|--precision) pass+=("$1" "$2"); shift 2 ;;
    -h|--help) sed -n '2,22p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    *) echo "device_grid.sh: unknown option $1 (see --help)" >&2; exit 2 ;;
  esac
done
[[ -n $suite ]] || { echo "device_grid.sh: --suite is required (harness list suites)" >&2; exit 2; }
[[ -z $state || -d $state ]] || { echo "device_grid.sh: --state $state is not a folder" >&2; exit 2; }
[[ $minutes =~ ^[0-9]+$ && ( -z $seconds || $seconds =~ ^[0-9]+$ ) ]] \
  || { echo "device_grid.sh: --minutes and --seconds take whole numbers" >&2; exit 2; }
seconds=${seconds:-$((minutes * 60))}

root=$(cd "$(dirname "$0")/.." && pwd)
mkdir -p "$out"
out=$(cd "$out" && pwd)
[[ -z $state ]] || state=$(cd "$state" && pwd)
exec > >(tee "$out/log.txt") 2>&1

if [[ -n $wheels ]]; then
  python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target /tmp/site \
    "$wheels"/*.whl
  export PYTHONPATH=/tmp/site${PYTHONPATH:+:$PYTHONPATH}
fi
# the harness of this checkout (its .venv where there is one), run in the current folder: results/ is here
export PYTHONPATH=$root${PYTHONPATH:+:$PYTHONPATH}
python=python3
[[ -x $root/.venv/bin/python ]] && python=$root/.venv/bin/python
harness=("$python" -m harness.cli)

# a store of this call's own: the last call's finished runs imported, its stopped jobs' resume files in place
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
export MLFLOW_TRACKING_URI="sqlite:///$work/mlflow.db"
mkdir -p results/staging
if [[ -n $state && -f $state/runs.tar.gz ]]; then
  tar xzf "$state/runs.tar.gz" -C "$work"
  "${harness[@]}" import "$work/export"
fi
[[ -n $state && -f $state/staging.tar ]] && tar xf "$state/staging.tar" -C results/staging

cores=$(nproc)
workers=${workers:-$((cores > 1 ? cores / 2 : 1))}  # the harness gives each cores / workers threads
# resume files every minute, so that a stop loses at most a minute of each job's training
export HARNESS_RESUME_EVERY_S=${HARNESS_RESUME_EVERY_S:-60}
start=$(date +%s)
rc=0
timeout --signal=TERM --kill-after=30 "$seconds" "${harness[@]}" run --suite "$suite" --budget "$budget" \
  --workers "$workers" --device "$device" "${pass[@]}" || rc=$?
echo "training stopped after $(( $(date +%s) - start )) s (exit $rc; 124: the time box)"
[[ $rc == 0 || $rc == 124 || $rc == 137 ]] || echo "device_grid.sh: harness run failed (exit $rc)" >&2

"${harness[@]}" export --to "$work/export" --suite "$suite" --budget "$budget"
tar czf "$out/runs.tar.gz" -C "$work" export
mkdir -p results/staging  # (a grid that finished every job leaves none)
tar cf "$out/staging.tar" -C results/staging .
jobs=$("${harness[@]}" run --suite "$suite" --budget "$budget" --dry-run --json "${pass[@]}" | wc -l)
resumes=$(tar tf "$out/staging.tar" | grep -c '_resume/.*\.pt$' || true)
echo "$(wc -l <"$work/export/runs.jsonl") of $jobs jobs finished; $resumes stopped jobs with resume files"
exit $(( rc == 124 || rc == 137 ? 0 : rc ))
