#!/usr/bin/env python3
"""The learner's speed goals (issue 23), each measured in one run on this machine and held
against its target, as a Markdown table.

    bench/learner_goals.py [--bench build/release/bench/bench_mas_core] [--rounds 3]
                           [--min-time 1.0] [--torch] [--json FILE]

Runs bench_mas_core's MAS updates of every network the configs use (ToyHop 64 wide, the car
128, Reach and HalfCheetah 256; fp32 and bf16; 1 and 2 threads) and HalfCheetah's bf16
trainer step on 2 threads, --rounds times in turn, and takes each line's median:

- fp32 on 1 thread: peak_frac >= 0.6 / 0.7 / 0.8 at 64 / 128 / 256 wide;
- bf16 on 1 thread: the fp32 update's time / the bf16 update's >= 1.8 where the learner's bf16
  unit is AVX512_BF16, >= 3 where it is AMX (the CPU's amx_bf16 flag);
- 2 threads: 1 thread's time / 2 threads' >= 1.8 at 256 wide in both precisions, and >= 0.98
  (never slower, within the 2 % the rounds themselves spread) at 64 and 128 wide;
- HalfCheetah's 1M transitions on 2 threads in bf16 <= 10 minutes: the trainer step's time x
  1M, beside the bound of the update alone at the 2-thread vdpbf16ps (or AMX) peak that the
  same benchmark measured;
- with --torch, vs_torch >= 10: eager PyTorch's MAS update of the same shapes on 1 thread
  (bench/torch_update.py, run by /usr/bin/python3, Debian's torch) / the fastest precision's
  2-thread update.

The car's Table II sweep in half its wall time is a sweep of 35 runs, not a benchmark: the table
says so. The 2-thread goals depend on what the host lends the two vCPUs: each 2-thread line gives
its core_round_trip_ns (about 100-150 ns where the two cores share an L3, about 300 ns where they
do not, on the AMD EPYC machines of docs/perf.md) and cores_available (the 2-thread FMA loop
against one thread's); a goal on 2 threads whose lines had under 1.8 cores' worth is "not
judged". A goal's line says "met", "not met" or "not judged" and nothing more: why a figure
falls short is for docs/perf.md.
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

UPDATE_FILTER = "^update/(toyhop|car|reach|halfcheetah)/mas/(fp32|bf16)/threads:[12]/real_time$"
TRAINER = "trainer/halfcheetah/bf16/threads:2/real_time"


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
    """The benchmarks of one run of bench matching pattern, by name: their counters."""
    done = subprocess.run([bench, f"--benchmark_filter={pattern}", "--benchmark_format=json",
                           f"--benchmark_min_time={min_time}"],
                          capture_output=True, text=True, check=True)
    return {b["name"]: b for b in json.loads(done.stdout)["benchmarks"] if "error_message" not in b}


def medians(rounds):
    """{name: {counter: median over rounds}} of the numeric counters every round has."""
    out = {}
    for name in rounds[0]:
        lines = [r[name] for r in rounds if name in r]
        keys = [k for k, v in lines[0].items()
                if isinstance(v, (int, float)) and not isinstance(v, bool)]
        out[name] = {k: statistics.median(line[k] for line in lines if k in line) for k in keys}
    return out


def update(m, env, precision, threads):
    return m.get(f"update/{env}/mas/{precision}/threads:{threads}/real_time")


def goals(m, unit, torch_ms=None):
    """The goals' rows (goal, figure, target, verdict) from the medians m; unit is the learner's
    bf16 unit ('avx512_bf16' or 'amx'); torch_ms maps env -> PyTorch's MAS update in ms."""
    rows = []

    def verdict(ok):
        return "met" if ok else "not met"

    def cores(lines):
        """The fewest cores the 2-thread lines had, and the verdict to give in their place
        where that is less than two (None: judge the figure)."""
        fewest = min(line.get("cores_available", 2.0) for line in lines)
        return fewest, (f"not judged: cores_available {fewest:.2f}" if fewest < TWO_CORES else None)

    for env, width in WIDTHS.items():
        u = update(m, env, "fp32", 1)
        if u:
            need = FP32_PEAK_FRAC[width]
            rows.append((f"fp32 peak_frac, 1 thread, {env} ({width} wide)", f"{u['peak_frac']:.2f}",
                         f">= {need}", verdict(u["peak_frac"] >= need)))
    target = BF16_RATIO[unit]
    for env, width in WIDTHS.items():
        f, b = update(m, env, "fp32", 1), update(m, env, "bf16", 1)
        if f and b:
            ratio = f["ms_per_update"] / b["ms_per_update"]
            rows.append((f"bf16 / fp32 ({unit}), 1 thread, {env} ({width} wide)",
                         f"{ratio:.2f}x ({f['ms_per_update']:.3f} / {b['ms_per_update']:.3f} ms)",
                         f">= {target}x", verdict(ratio >= target)))
    for env, width in WIDTHS.items():
        for precision in ("fp32", "bf16"):
            one, two = update(m, env, precision, 1), update(m, env, precision, 2)
            if one and two:
                ratio = one["ms_per_update"] / two["ms_per_update"]
                need = TWO_THREADS_WIDE if width == 256 else NEVER_SLOWER
                available, not_judged = cores([two])
                rows.append((f"2 threads / 1, {precision}, {env} ({width} wide)",
                             f"{ratio:.2f}x ({two['ms_per_update']:.3f} ms; round trip "
                             f"{two.get('core_round_trip_ns', float('nan')):.0f} ns, "
                             f"cores_available {available:.2f})",
                             f">= {need}x", not_judged or verdict(ratio >= need)))
    trainer, hc = m.get(TRAINER), update(m, "halfcheetah", "bf16", 2)
    if trainer and hc:
        minutes = trainer["ms_per_step"] * TRANSITIONS / 60e3
        # The update's FLOPs and the 2-thread peak, from the same benchmark's counters.
        flops = hc["GFLOPs"] * 1e9 * hc["ms_per_update"] / 1e3
        peak = hc["GFLOPs"] * 1e9 / hc["peak_frac"]
        bound = TRANSITIONS * flops / peak / 60
        _, not_judged = cores([hc])
        rows.append(("HalfCheetah 1M transitions, bf16, 2 threads",
                     f"{minutes:.1f} min ({trainer['ms_per_step']:.3f} ms a step; the update alone "
                     f"at the 2-thread peak {bound:.1f} min)",
                     f"<= {HALFCHEETAH_MINUTES:.0f} min",
                     not_judged or verdict(minutes <= HALFCHEETAH_MINUTES)))
    if torch_ms:
        for env, width in WIDTHS.items():
            twos = [u for u in (update(m, env, p, 2) for p in ("fp32", "bf16")) if u]
            if env in torch_ms and twos:
                fastest = min(u["ms_per_update"] for u in twos)
                ratio = torch_ms[env] / fastest
                _, not_judged = cores(twos)
                rows.append((f"vs_torch, fastest precision on 2 threads, {env} ({width} wide)",
                             f"{ratio:.1f} ({torch_ms[env]:.3f} / {fastest:.3f} ms)",
                             f">= {VS_TORCH:.0f}", not_judged or verdict(ratio >= VS_TORCH)))
    rows.append(("the car's Table II sweep in half its wall time", "a sweep, not measured here",
                 "<= 0.5x", "see docs/perf.md"))
    return rows


def torch_updates(rounds):
    """env -> eager PyTorch's MAS update in ms (bench/torch_update.py on 1 thread)."""
    script = os.path.join(os.path.dirname(os.path.abspath(__file__)), "torch_update.py")
    done = subprocess.run(["/usr/bin/python3", script, "--rounds", str(rounds)],
                          capture_output=True, text=True, check=True)
    print(done.stdout.splitlines()[0])  # torch's version and BLAS
    return {mm.group(1): float(mm.group(2))
            for mm in re.finditer(r"^torch update/(\w+)/mas: ([0-9.]+) ms$", done.stdout, re.M)}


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
    if unit not in flags and "amx_bf16" not in flags:
        print("learner_goals: this CPU has no AVX512_BF16: its bf16 lines are skipped", flush=True)
    rounds = []
    for r in range(args.rounds):
        print(f"round {r + 1} of {args.rounds} ...", file=sys.stderr)
        line = run_bench(args.bench, UPDATE_FILTER, args.min_time)
        line.update(run_bench(args.bench, "^" + TRAINER + "$", args.min_time))
        rounds.append(line)
    m = medians(rounds)
    torch_ms = torch_updates(3) if args.torch else None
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
