#!/usr/bin/env bash
# `mpirun mas sweep` on a small ToyHop sweep (2 variants x 3 seeds, about a second a run):
#   1. 2 ranks give every run folder what the serial sweep gives (metrics.csv without its
#      timing columns, summary.json without wall_s, config.toml byte for byte);
#   2. 2 ranks with --jobs 2 each, likewise;
#   3. rank 1 killed with SIGKILL mid-sweep: mpirun ends the job, some runs are left
#      incomplete, and the same command rerun finishes every run as the uninterrupted sweep
#      did, keeping the finished ones, and says that all are complete;
#   4. SIGTERM to mpirun: the ranks checkpoint and rank 0's summary names the incomplete runs.
#   mpi_sweep_test.sh MAS_EXECUTABLE MPIEXEC
set -euo pipefail
mas=$(realpath "$1")
mpiexec=$2
work=$(mktemp -d)
trap 'kill -9 $(jobs -p) 2>/dev/null || true; rm -rf "$work"' EXIT
cd "$work"
mkdir variants
for v in a b; do
  cat > variants/$v.toml <<'TOML'
[run]
env = "toyhop"
num_agents = 8
total_steps = 12000
warmup_steps = 400
eval_every = 800
eval_episodes = 8
replay_capacity = 12000
eval_alphas = [0.0, 0.5]
[sac]
algo = "mas"
alpha_dist = "unif(0, 2)"
hidden = [32, 32]
batch = 64
TOML
done
sed -i 's/unif(0, 2)/unif(0, 1)/' variants/b.toml

fail() { echo "FAIL: $*" >&2; exit 1; }
# metrics.csv without its timing columns: wall_s (2), env_steps_per_s, updates_per_s and
# the stage seconds act_s, env_s, replay_s, update_s (15-20)
untimed() { cut -d, -f1,3-14,21- "$1"; }
same_sweep() {
  for run in a/seed1 a/seed2 a/seed3 b/seed1 b/seed2 b/seed3; do
    [ -s "$1/$run/summary.json" ] || fail "$1/$run is not complete"
    diff <(untimed "$1/$run/metrics.csv") <(untimed serial/$run/metrics.csv) > /dev/null || fail "$1/$run: metrics.csv differs from the serial sweep's"
    diff <(grep -v wall_s "$1/$run/summary.json") <(grep -v wall_s serial/$run/summary.json) > /dev/null || fail "$1/$run: summary.json differs"
    cmp -s "$1/$run/config.toml" serial/$run/config.toml || fail "$1/$run: config.toml differs"
  done
}
ranks() { "$mpiexec" --oversubscribe -np 2 "$mas" --threads 1 sweep --config variants --seeds 3 "$@"; }
# Waits until the background sweep (job %1) has finished a first run; fails if it ends
# first or takes more than a minute.
first_run_done() { first_file "$1" summary.json finished; }
# The same for a first checkpoint: a run is then under way (runs of this size take a fraction
# of a second each, so waiting for a finished one can leave nothing to stop).
first_checkpoint() { first_file "$1" checkpoint.bin "wrote a checkpoint"; }
first_file() {  # dir file what
  local deadline=$((SECONDS + 60))
  until compgen -G "$1/*/seed*/$2" > /dev/null; do
    kill -0 %1 2> /dev/null || fail "the sweep into $1 ended before a run $3: $(cat "$1.log")"
    [ $SECONDS -lt $deadline ] || fail "no run of $1 $3 within a minute"
    sleep 0.01
  done
}

"$mas" --threads 1 sweep --config variants --seeds 3 --out serial > serial.log 2>&1 || fail "serial sweep: $(cat serial.log)"

echo "1. 2 ranks"
ranks --out two > two.log 2>&1 || fail "2-rank sweep: $(cat two.log)"
same_sweep two
grep -q "\[rank 1\]" two.log || fail "rank 1 trained nothing: $(cat two.log)"
grep -q "sweep: all 6 runs complete (6 trained now)" two.log || fail "no summary: $(cat two.log)"
grep -q "6/6 runs finished, .* ETA" two.log || fail "no progress line: $(cat two.log)"

echo "2. 2 ranks x --jobs 2"
ranks --jobs 2 --out jobs > jobs.log 2>&1 || fail "2 ranks x 2 jobs: $(cat jobs.log)"
same_sweep jobs

echo "3. rank 1 killed with SIGKILL, then the command rerun"
ranks --out killed > killed.log 2>&1 &
first_run_done killed
rank1=""
for pid in $(pgrep -f -- "--out killed"); do
  tr '\0' '\n' < /proc/$pid/environ 2>/dev/null | grep -qx "OMPI_COMM_WORLD_RANK=1" && rank1=$pid
done
[ -n "$rank1" ] || fail "no rank 1 to kill"
kill -9 "$rank1"
wait %1 && fail "mpirun exited 0 after a rank was killed"
finished=$(compgen -G "killed/*/seed*/summary.json" | wc -l)
[ "$finished" -lt 6 ] || fail "every run had finished before the kill: the test tested nothing"
declare -A before
for f in killed/*/seed*/summary.json; do before[$f]=$(md5sum < "$f"); done
ranks --out killed > rerun.log 2>&1 || fail "rerun: $(cat rerun.log)"
same_sweep killed
for f in "${!before[@]}"; do
  [ "$(md5sum < "$f")" = "${before[$f]}" ] || fail "$f: a finished run was trained again"
done
grep -q "already complete" rerun.log || fail "the rerun did not skip the finished runs: $(cat rerun.log)"
# A run killed between its final checkpoint and its summary.json is complete: the rerun
# rebuilds the summary and reports it as complete, not trained. Every run is reported once.
trained=$(sed -n 's/^sweep: all 6 runs complete (\([0-9]*\) trained now).*/\1/p' rerun.log)
complete=$(grep -c "already complete" rerun.log || true)
[ -n "$trained" ] && [ $((trained + complete)) -eq 6 ] && [ "$complete" -ge "$finished" ] ||
  fail "rerun summary ($finished finished before): $(cat rerun.log)"
echo "   $finished of 6 runs had finished when rank 1 was killed; the rerun finished the rest"

echo "4. SIGTERM to mpirun"
ranks --out stopped > stopped.log 2>&1 &
first_checkpoint stopped
# The ranks are frozen until mpirun's SIGTERM is pending in both, so that the sweep cannot
# finish in the time mpirun takes to pass the signal on (a run here takes a fraction of a
# second; a fast machine once finished all six first).
rank_pids=()
for pid in $(pgrep -f -- "--out stopped"); do
  tr '\0' '\n' < /proc/$pid/environ 2>/dev/null | grep -q "^OMPI_COMM_WORLD_RANK=" && rank_pids+=("$pid")
done
[ ${#rank_pids[@]} -eq 2 ] || fail "found ${#rank_pids[@]} ranks to stop, not 2"
kill -STOP "${rank_pids[@]}"
kill -TERM "$(pgrep -f -- "--oversubscribe -np 2 .*--out stopped")"
sigterm_pending() {  # pid: SIGTERM (15) pending for the process or one of its threads
  local masks
  masks=$(grep -h '^\(ShdPnd\|SigPnd\):' /proc/"$1"/status /proc/"$1"/task/*/status 2>/dev/null | awk '{print $2}')
  [ -z "$masks" ] && return 0  # the process is gone
  for m in $masks; do (( (16#$m >> 14) & 1 )) && return 0; done
  return 1
}
deadline=$((SECONDS + 30))
for pid in "${rank_pids[@]}"; do
  until sigterm_pending "$pid"; do
    [ $SECONDS -lt $deadline ] || { kill -CONT "${rank_pids[@]}"; fail "mpirun did not pass SIGTERM on to rank pid $pid within 30 s"; }
    sleep 0.01
  done
done
kill -CONT "${rank_pids[@]}" 2> /dev/null || true
wait %1 && fail "mpirun exited 0 after SIGTERM"
grep -q "runs incomplete: " stopped.log || fail "no summary of the incomplete runs: $(cat stopped.log)"
[ "$(compgen -G "stopped/*/seed*/summary.json" | wc -l)" -lt 6 ] || fail "every run had finished before SIGTERM: the test tested nothing"
# every run that was stopped wrote a checkpoint to resume from
for dir in stopped/*/seed*; do
  [ -f "$dir/summary.json" ] || [ -f "$dir/checkpoint.bin" ] || fail "$dir stopped without a checkpoint"
done
ranks --out stopped > stopped_rerun.log 2>&1 || fail "rerun after SIGTERM: $(cat stopped_rerun.log)"
same_sweep stopped
echo "mpi_sweep_test: all passed"
