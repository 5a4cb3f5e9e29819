#!/usr/bin/env python3
"""The learner's speed goals (issue 23), each measured in one run on this machine and held
against its target, as a Markdown table.

    bench/learner_goals.py [--bench build/release/bench/bench_mas_core] [--rounds 3]
                           [--min-time 1.0] [--torch] [--json FILE]

Runs bench_mas_core's MAS updates of every network the configs use (ToyHop 64 wide, the car
128, Reach and HalfCheetah 256; fp32 and bf16; 1 and 2 threads) and HalfCheetah's bf16
trainer step on 2 threads, --rounds times in turn, and takes each line's median over the rounds
that have it:

- fp32 on 1 thread: peak_frac >= 0.6 / 0.7 / 0.8 at 64 / 128 / 256 wide;
- bf16 on 1 thread: the fp32 update's time / the bf16 update's >= 1.8 on a CPU without AMX, >= 3
  on one with it (the CPU's amx_bf16 flag, which is what bench_mas_core's bf16 lines then run
  on);
- 2 threads: 1 thread's time / 2 threads' >= 1.8 at 256 wide in both precisions, and >= 0.98
  (never slower, within the 2 % the rounds themselves spread) at 64 and 128 wide;
- HalfCheetah's 1M transitions on 2 threads in bf16 <= 10 minutes: 1M / the trainer's
  env_steps_per_s (configs/halfcheetah/mas1.toml's agents and replay ratio; warm-up and
  evaluation excluded),
  beside the bound of its updates alone at the 2-thread vdpbf16ps (or AMX) peak that the same
  update line measured;
- with --torch, vs_torch >= 10: eager PyTorch's MAS update of the same shapes on 1 thread
  (bench/torch_update.py, run by /usr/bin/python3, Debian's torch) / the faster precision's
  2-thread update.

The car's Table II sweep in half its wall time is a sweep of 35 runs, not a benchmark: the table
says so. The 2-thread goals depend on what the host lends the two vCPUs: each 2-thread line gives
its core_round_trip_ns (on the AMD EPYC machines of docs/perf.md about 80-170 ns where the two
cores share an L3, 300 ns and more where they do not) and cores_available (the 2-thread FMA loop
against one thread's). A goal's verdict is "met", "not met", "not judged: cores_available X"
(a 2-thread line had under 1.8 cores' worth, or no such counter), "not measured: <line>" (the
binary skipped or lacks the line) or, for the sweep, "see docs/perf.md". Why a figure falls
short is for docs/perf.md.
"""

import argparse
import json
import os
import re
import statistics
import subprocess
import sys

# env -> hidden width of its networks (configs/<env>/mas1.toml)
WIDTHS = {"toyhop": 64, "car": 128, "reach": 256, "halfcheetah": 256}
FP32_PEAK_FRAC = {64: 0.6, 128: 0.7, 256: 0.8}
BF16_RATIO = {"avx512_bf16": 1.8, "amx": 3.0}
TWO_THREADS_WIDE = 1.8
NEVER_SLOWER = 0.98
# A 2-thread line whose threads had less than this many cores' worth of FMA throughput
# (cores_available: the host ran the two vCPUs on one core's resources) says nothing of the
# learner's scaling: its goals are not judged.
TWO_CORES = 1.8
HALFCHEETAH_MINUTES = 10.0
VS_TORCH = 10.0
TRANSITIONS = 1_000_000
TORCH_ROUNDS = 3  # bench/torch_update.py's rounds per shape

UPDATE_FILTER = "^update/(toyhop|car|reach|halfcheetah)/mas/(fp32|bf16)/threads:[12]/real_time$"
TRAINER = "trainer/halfcheetah/bf16/threads:2/real_time"
UPDATE_COUNTERS = ("ms_per_update", "peak_frac", "GFLOPs")
TRAINER_COUNTERS = ("env_steps_per_s", "updates_per_s", "ms_per_step")


def cpu():
    """(model name, set of flags) of the first CPU in /proc/cpuinfo."""
    model, flags = "unknown CPU", set()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                key, _, value = line.partition(":")
                key = key.strip()
                if key == "model name" and model == "unknown CPU":
                    model = value.strip()
                elif key == "flags" and not flags:
                    flags = set(value.split())
    except OSError:
        pass
    return model, flags


def run_bench(bench, pattern, min_time):
    """{name: line} of one run of bench over the benchmarks matching pattern, skipped ones
    (error_message) left out; exits naming the binary, the filter and its stderr where it fails
    or prints no JSON."""
    try:
        done = subprocess.run([bench, f"--benchmark_filter={pattern}", "--benchmark_format=json",
                               f"--benchmark_min_time={min_time}"],
                              capture_output=True, text=True, check=True)
        lines = json.loads(done.stdout)["benchmarks"]
    except subprocess.CalledProcessError as e:
        sys.exit(f"learner_goals: {bench} --benchmark_filter='{pattern}' exited with "
                 f"{e.returncode}: {e.stderr.strip()[-500:]}")
    except (json.JSONDecodeError, KeyError):
        sys.exit(f"learner_goals: {bench} --benchmark_filter='{pattern}' printed no benchmark "
                 "JSON (no benchmark matches the filter?)")
    return {b["name"]: b for b in lines if "error_message" not in b}


def medians(rounds):
    """{name: {counter: median}} over the rounds that have each line, of its numeric counters."""
    out = {}
    for name in sorted({name for r in rounds for name in r}):
        lines = [r[name] for r in rounds if name in r]
        keys = {k for line in lines for k, v in line.items()
                if isinstance(v, (int, float)) and not isinstance(v, bool)}
        out[name] = {k: statistics.median(line[k] for line in lines if k in line) for k in keys}
    return out


def update_line(m, env, precision, threads):
    """The medians of update/<env>/mas/<precision>/threads:<threads>, or its name where the run
    has no such line or the line lacks a counter the goals read."""
    name = f"update/{env}/mas/{precision}/threads:{threads}"
    line = m.get(name + "/real_time")
    return line if line and all(k in line for k in UPDATE_COUNTERS) else name


def goals(m, unit, torch_ms=None):
    """The goals' rows (goal, figure, target, verdict) from the medians m; unit ('avx512_bf16'
    or 'amx') sets bf16's target; torch_ms maps env -> PyTorch's MAS update in ms (no vs_torch
    rows without it)."""
    rows = []

    def verdict(ok):
        return "met" if ok else "not met"

    def missing(*lines):
        """A row's figure and verdict where one of its lines is a name, not a line."""
        names = [line for line in lines if isinstance(line, str)]
        return ("-", "not measured: " + ", ".join(names)) if names else None

    def two_cores(lines):
        """The fewest cores' worth the 2-thread lines had (None where one lacks the counter),
        and the verdict that replaces the figure's where that is under TWO_CORES."""
        counts = [line.get("cores_available") for line in lines]
        if any(c is None for c in counts):
            return None, "not judged: no cores_available"
        fewest = min(counts)
        return fewest, (f"not judged: cores_available {fewest:.2f}" if fewest < TWO_CORES else None)

    for env, width in WIDTHS.items():
        goal, need = f"fp32 peak_frac, 1 thread, {env} ({width} wide)", FP32_PEAK_FRAC[width]
        fp32 = update_line(m, env, "fp32", 1)
        if (gap := missing(fp32)):
            rows.append((goal, gap[0], f">= {need}", gap[1]))
            continue
        rows.append((goal, f"{fp32['peak_frac']:.2f}", f">= {need}",
                     verdict(fp32["peak_frac"] >= need)))
    need = BF16_RATIO[unit]
    for env, width in WIDTHS.items():
        goal = f"bf16 / fp32 ({unit}), 1 thread, {env} ({width} wide)"
        fp32, bf16 = update_line(m, env, "fp32", 1), update_line(m, env, "bf16", 1)
        if (gap := missing(fp32, bf16)):
            rows.append((goal, gap[0], f">= {need}x", gap[1]))
            continue
        ratio = fp32["ms_per_update"] / bf16["ms_per_update"]
        figure = f"{ratio:.2f}x ({fp32['ms_per_update']:.3f} / {bf16['ms_per_update']:.3f} ms)"
        rows.append((goal, figure, f">= {need}x", verdict(ratio >= need)))
    for env, width in WIDTHS.items():
        for precision in ("fp32", "bf16"):
            goal = f"2 threads / 1, {precision}, {env} ({width} wide)"
            need = TWO_THREADS_WIDE if width == 256 else NEVER_SLOWER
            one, two = update_line(m, env, precision, 1), update_line(m, env, precision, 2)
            if (gap := missing(one, two)):
                rows.append((goal, gap[0], f">= {need}x", gap[1]))
                continue
            ratio = one["ms_per_update"] / two["ms_per_update"]
            cores, not_judged = two_cores([two])
            cores_text = "none" if cores is None else f"{cores:.2f}"
            rows.append((goal, f"{ratio:.2f}x ({two['ms_per_update']:.3f} ms; round trip "
                               f"{two.get('core_round_trip_ns', float('nan')):.0f} ns, "
                               f"cores_available {cores_text})",
                         f">= {need}x", not_judged or verdict(ratio >= need)))
    goal = "HalfCheetah 1M transitions, bf16, 2 threads"
    target = f"<= {HALFCHEETAH_MINUTES:.0f} min"
    trainer = m.get(TRAINER)
    if not (trainer and all(k in trainer for k in TRAINER_COUNTERS)):
        trainer = TRAINER.removesuffix("/real_time")
    hc = update_line(m, "halfcheetah", "bf16", 2)
    if (gap := missing(trainer, hc)):
        rows.append((goal, gap[0], target, gap[1]))
    else:
        minutes = TRANSITIONS / trainer["env_steps_per_s"] / 60
        # The updates 1M transitions pay for, each at the 2-thread peak of the update line
        # (its FLOPs and peak from the same benchmark's counters).
        flops_per_update = hc["GFLOPs"] * 1e9 * hc["ms_per_update"] / 1e3
        peak_flop_per_s = hc["GFLOPs"] * 1e9 / hc["peak_frac"]
        updates = TRANSITIONS * trainer["updates_per_s"] / trainer["env_steps_per_s"]
        bound_minutes = updates * flops_per_update / peak_flop_per_s / 60
        _, not_judged = two_cores([hc])
        rows.append((goal, f"{minutes:.1f} min ({trainer['ms_per_step']:.3f} ms a trainer "
                           f"step; the updates alone at the 2-thread peak {bound_minutes:.1f} "
                           "min)",
                     target, not_judged or verdict(minutes <= HALFCHEETAH_MINUTES)))
    if torch_ms is not None:
        for env, width in WIDTHS.items():
            goal = f"vs_torch, faster precision on 2 threads, {env} ({width} wide)"
            twos = [update_line(m, env, p, 2) for p in ("fp32", "bf16")]
            measured = [u for u in twos if not isinstance(u, str)]
            if env not in torch_ms or not measured:
                names = [f"torch update/{env}/mas"] if env not in torch_ms else []
                names += [] if measured else twos
                rows.append((goal, "-", f">= {VS_TORCH:.0f}", "not measured: " + ", ".join(names)))
                continue
            fastest = min(u["ms_per_update"] for u in measured)
            ratio = torch_ms[env] / fastest
            _, not_judged = two_cores(measured)
            rows.append((goal, f"{ratio:.1f} ({torch_ms[env]:.3f} / {fastest:.3f} ms)",
                         f">= {VS_TORCH:.0f}", not_judged or verdict(ratio >= VS_TORCH)))
    rows.append(("the car's Table II sweep in half its wall time", "a sweep, not measured here",
                 "<= 0.5x", "see docs/perf.md"))
    return rows


def parse_torch_updates(text):
    """env -> ms of the 'torch update/<env>/mas: X ms' lines of bench/torch_update.py."""
    return {mm.group(1): float(mm.group(2))
            for mm in re.finditer(r"^torch update/(\w+)/mas: ([0-9.]+) ms$", text, re.M)}


def torch_updates(rounds):
    """env -> eager PyTorch's MAS update in ms (bench/torch_update.py on 1 thread); prints the
    line naming torch's version and BLAS; exits where the script fails or prints no update."""
    script = os.path.join(os.path.dirname(os.path.abspath(__file__)), "torch_update.py")
    try:
        done = subprocess.run(["/usr/bin/python3", script, "--rounds", str(rounds)],
                              capture_output=True, text=True, check=True)
    except (OSError, subprocess.CalledProcessError) as e:
        sys.exit(f"learner_goals: {script} failed: {getattr(e, 'stderr', None) or e}")
    updates = parse_torch_updates(done.stdout)
    if not updates:
        sys.exit(f"learner_goals: {script} printed no 'torch update/<env>/mas' line: "
                 f"{done.stdout[:200]!r}")
    print(done.stdout.splitlines()[0])  # torch's version and BLAS
    return updates


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bench", default="build/release/bench/bench_mas_core")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--min-time", type=float, default=1.0)
    parser.add_argument("--torch", action="store_true", help="measure vs_torch too (2-3 minutes)")
    parser.add_argument("--json", help="write the medians and the rows here")
    args = parser.parse_args()
    if args.rounds < 1:
        sys.exit(f"learner_goals: --rounds must be >= 1, got {args.rounds}")
    if not os.access(args.bench, os.X_OK):
        sys.exit(f"learner_goals: {args.bench} is not an executable (build the release preset)")
    model, flags = cpu()
    unit = "amx" if "amx_bf16" in flags else "avx512_bf16"
    print(f"{model}; bf16 unit {unit}; medians of {args.rounds} rounds", flush=True)
    if not flags & {"avx512_bf16", "amx_bf16"}:
        print("learner_goals: this CPU has no AVX512_BF16: its bf16 lines are skipped", flush=True)
    rounds = []
    for r in range(args.rounds):
        print(f"round {r + 1} of {args.rounds} ...", file=sys.stderr)
        line = run_bench(args.bench, UPDATE_FILTER, args.min_time)
        line.update(run_bench(args.bench, "^" + TRAINER + "$", args.min_time))
        rounds.append(line)
    m = medians(rounds)
    torch_ms = torch_updates(TORCH_ROUNDS) if args.torch else None
    rows = goals(m, unit, torch_ms)
    print()
    print("| goal | figure | target | |")
    print("|---|---|---|---|")
    for row in rows:
        print("| " + " | ".join(row) + " |")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"cpu": model, "unit": unit, "medians": m, "torch_ms": torch_ms,
                       "rows": rows}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
