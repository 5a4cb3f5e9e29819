#!/usr/bin/env bash
# The mas command under signals and crashes, on a ToyHop run of 8000 transitions (0.6 s on Zen 5)
# with a checkpoint every 400:
#   1. Ctrl-C (SIGINT) mid-run: exit 130, a checkpoint and the resume hint; resumed, the
#      run's metrics.csv equals an uninterrupted run's (timing columns aside);
#   2. SIGKILL at random moments, and at moments a checkpoint is being written: each run,
#      resumed to the end, equals the uninterrupted one;
#   3. a 2-job sweep killed with SIGKILL and rerun: every run equals the uninterrupted sweep's;
#   4. the command's own errors: an unknown command, a bad --threads, a run folder another
#      process holds (flock(1) here).
#   crash_test.sh MAS_EXECUTABLE [KILL_TRIALS]
set -euo pipefail
mas=$(realpath "$1")
trials=${2:-5}
work=$(mktemp -d)
trap 'kill -9 $(jobs -p) 2>/dev/null || true; rm -rf "$work"' EXIT
cd "$work"
cat > run.toml <<'TOML'
[run]
env = "toyhop"
num_agents = 8
total_steps = 8000
warmup_steps = 400
eval_every = 400
eval_episodes = 8
replay_capacity = 8000
eval_alphas = [0.0, 0.5]
[sac]
algo = "mas"
alpha_dist = "unif(0, 2)"
hidden = [64, 64]
batch = 64
TOML
mkdir -p variants && cp run.toml variants/tiny.toml

fail() { echo "FAIL: $*" >&2; exit 1; }
# metrics.csv without its timing columns: wall_s (2), env_steps_per_s, updates_per_s and
# the stage seconds act_s, env_s, replay_s, update_s (15-20)
untimed() { cut -d, -f1,3-14,21- "$1"; }
same_as_reference() { diff <(untimed "$1/metrics.csv") <(untimed reference/metrics.csv) > /dev/null || fail "$1 differs from the uninterrupted run"; }
# Waits until FILE (a run's metrics.csv) holds N lines, its header and N - 1 evaluation rows (two
# every 400 of the run's 8000 transitions, one per eval_alphas), or until process PID has ended:
# a signal sent then lands mid-run however fast the build and the machine (fixed sleeps did
# not: a whole 2-job sweep took 1.1 s, less than the 1.5 s its kill waited).
until_rows() {
  until { [ -f "$1" ] && [ "$(wc -l < "$1")" -ge "$2" ]; } || ! kill -0 "$3" 2>/dev/null; do
    sleep 0.005
  done
}

"$mas" --threads 1 train --config run.toml --out reference > /dev/null 2>&1
[ -s reference/summary.json ] || fail "the reference run did not finish"

echo "1. SIGINT"
# A shell without job control starts background commands with SIGINT ignored, which mas
# respects; job control gives this one SIGINT as a terminal's Ctrl-C would.
set -m
"$mas" --threads 1 train --config run.toml --out interrupted > /dev/null 2> interrupted.err &
pid=$!
set +m
until_rows interrupted/metrics.csv 2 $pid
kill -INT $pid || fail "the run ended before SIGINT"
set +e; wait $pid; rc=$?; set -e
[ $rc -eq 130 ] || fail "SIGINT gave exit status $rc, expected 130"
grep -q "stopped by SIGINT" interrupted.err || fail "no stop message: $(cat interrupted.err)"
grep -q "mas train --resume interrupted" interrupted.err || fail "no resume hint"
[ -f interrupted/checkpoint.bin ] || fail "no checkpoint after SIGINT"
"$mas" --threads 1 train --resume interrupted > /dev/null 2>&1
same_as_reference interrupted

echo "2. SIGKILL at $trials random moments and during 2 checkpoint writes"
mid_write=0 not_started=0
for k in $(seq 1 $((trials + 2))); do
  dir=killed$k
  "$mas" --threads 1 train --config run.toml --out $dir > /dev/null 2>&1 &
  pid=$!
  if [ $k -le $trials ]; then  # after one of the first 38 rows of 40, and up to 20 ms more
    until_rows $dir/metrics.csv $((RANDOM % 38 + 2)) $pid
    sleep "0.0$((RANDOM % 3))"
  else  # as soon as a checkpoint's temporary file appears
    until compgen -G "$dir/checkpoint.bin.tmp.*" > /dev/null || ! kill -0 $pid 2>/dev/null; do :; done
  fi
  kill -9 $pid 2>/dev/null || true
  wait $pid 2>/dev/null || true
  if compgen -G "$dir/*.tmp.*" > /dev/null; then mid_write=$((mid_write + 1)); fi
  # Killed before its config.toml was in place (a loaded machine can take longer than the
  # shortest sleep to start), the run does not exist yet: it is started again, as a user
  # would, in the same folder (which create() accepts with only a .lock or temporary files).
  if [ -f $dir/config.toml ]; then
    "$mas" --threads 1 train --resume $dir > /dev/null 2>&1
  else
    not_started=$((not_started + 1))
    "$mas" --threads 1 train --config run.toml --out $dir > /dev/null 2>&1
  fi
  compgen -G "$dir/*.tmp.*" > /dev/null && fail "$dir: a temporary file outlived the resume"
  same_as_reference $dir
done
echo "   $mid_write of $((trials + 2)) kills left a checkpoint half-written, $not_started came before the run existed; every run resumed to the reference"

echo "3. a 2-job sweep, killed and rerun"
"$mas" --threads 2 sweep --config variants --seeds 3 --jobs 2 --out sweep_reference > /dev/null 2>&1
"$mas" --threads 2 sweep --config variants --seeds 3 --jobs 2 --out sweep > /dev/null 2>&1 &
pid=$!
until_rows sweep/tiny/seed1/metrics.csv 2 $pid
kill -9 $pid || fail "the sweep ended before SIGKILL"
wait $pid 2>/dev/null || true
"$mas" --threads 2 sweep --config variants --seeds 3 --jobs 2 --out sweep > /dev/null 2>&1
for seed in 1 2 3; do
  diff <(untimed sweep/tiny/seed$seed/metrics.csv) <(untimed sweep_reference/tiny/seed$seed/metrics.csv) > /dev/null \
    || fail "sweep seed $seed differs after the kill"
done

echo "4. errors"
set +e
out=$("$mas" frobnicate 2>&1); rc=$?
[ $rc -eq 2 ] && [[ $out == *"unknown command 'frobnicate'"* ]] || fail "unknown command: rc $rc, '$out'"
out=$("$mas" --threads -1 keys 2>&1); rc=$?
[ $rc -ne 0 ] && [[ $out == *"--threads"* ]] || fail "--threads -1: rc $rc, '$out'"
flock reference/.lock sleep 3 &
sleep 0.5
out=$("$mas" --threads 1 train --resume reference 2>&1); rc=$?
[ $rc -eq 1 ] && [[ $out == *"is in use by"* ]] || fail "a locked run folder: rc $rc, '$out'"
set -e
wait
echo "crash_test: all passed"
