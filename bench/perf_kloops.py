#!/usr/bin/env python3
"""How much of a bf16 update's products runs inside the kernels' k loops.

    perf record -F 2000 -g -o update.data build/release/bench/bench_mas_core \\
        --benchmark_filter='update/car/mas/bf16/threads:1' --benchmark_min_time=4
    bench/perf_kloops.py update.data [--min-dots 24]

From `perf report` and `perf annotate` of the record: the products' share of the update's
samples (the binary's peak loop and setup memsets left out, as docs/perf.md counts them), and
per product symbol the fraction of its samples inside innermost loops (conditional jumps
back that hold no other) with at least --min-dots `vdpbf16ps` (24: a whole 6 x 4 block's k
step). The rest of a product's samples
are its epilogues, block setup and narrower blocks. The kernel for products of a few terms
(`thin_panel` and `thin_gemm`, nn/bf16_thin.cpp) has no k loop (its steps are unrolled inside its loop over
rows, with the epilogue): it counts among the products, with none of it inside k loops.
"""

import argparse
import re
import subprocess
import sys

PRODUCTS = ("mas::nn::gemm_bf16", "delta_kernel", "micro_kernel", "for_each_block",
            "avx512_blocks<", "avx512_delta_blocks<")
NO_K_LOOP = ("thin_panel", "thin_gemm")
LEFT_OUT = ("work_balance", "register_loop_flops", "memset")


def perf(*args):
    try:
        done = subprocess.run(["perf", *args], capture_output=True, text=True)
    except FileNotFoundError:
        sys.exit("perf_kloops: no `perf` on PATH (Debian's linux-perf)")
    if done.returncode != 0:
        sys.exit(f"perf_kloops: perf {args[0]} failed: {done.stderr.strip()}")
    return done.stdout


def symbol_shares(data):
    """[(percent, symbol)] of the record's flat profile."""
    shares = []
    for line in perf("report", "-i", data, "--no-children", "--sort", "symbol", "-g",
                     "none").splitlines():
        m = re.match(r"\s*([\d.]+)%\s+\[.\]\s+(.*\S)", line)
        if m:
            shares.append((float(m.group(1)), re.sub(r"\s+-\s+-$", "", m.group(2))))
    return shares


def inner_fraction(data, symbol, min_dots):
    """The fraction of symbol's samples inside innermost loops of >= min_dots vdpbf16ps."""
    rows = []
    for line in perf("annotate", "-i", data, "--stdio", "-s", symbol).splitlines():
        m = re.match(r"\s*([\d.]+) :\s+([0-9a-f]+):\s+(.*)", line)
        if m:
            rows.append((float(m.group(1)), int(m.group(2), 16), m.group(3)))
    # Loops: conditional jumps back; innermost: holding no other. k loops: innermost ones
    # with at least min_dots products.
    loops = []
    for _, address, text in rows:
        jump = re.match(r"j(?!mp)\w+\s+([0-9a-f]+)", text)
        if jump and int(jump.group(1), 16) < address:
            loops.append((int(jump.group(1), 16), address))
    innermost = [l for l in loops
                 if not any(o != l and l[0] <= o[0] and o[1] <= l[1] for o in loops)]
    k_loops = [(lo, hi) for lo, hi in innermost
               if sum(1 for _, a, t in rows if lo <= a <= hi and t.startswith("vdpbf16ps")) >= min_dots]
    total = sum(p for p, _, _ in rows)
    inside = sum(p for p, a, _ in rows if any(lo <= a <= hi for lo, hi in k_loops))
    return inside / total if total else 0.0


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("data", help="a perf.data of one bf16 update benchmark")
    parser.add_argument("--min-dots", type=int, default=24)
    args = parser.parse_args()
    shares = symbol_shares(args.data)
    update = sum(p for p, s in shares if not any(k in s for k in LEFT_OUT))
    if update == 0:
        sys.exit(f"{args.data}: no samples outside the peak loop and setup")
    products = inside = 0.0
    for percent, symbol in shares:
        if any(k in symbol for k in NO_K_LOOP):
            products += percent
            print(f"{percent / update:7.1%}  no k loop            {symbol[:90]}")
            continue
        if not any(k in symbol for k in PRODUCTS) or any(k in symbol for k in LEFT_OUT):
            continue
        fraction = inner_fraction(args.data, symbol, args.min_dots)
        products += percent
        inside += percent * fraction
        print(f"{percent / update:7.1%}  inside k loops {fraction:4.0%}  {symbol[:90]}")
    print(f"products {products / update:.1%} of the update; inside the k loops "
          f"{inside / update:.1%} of the update, {inside / products:.1%} of the products")


if __name__ == "__main__":
    main()
