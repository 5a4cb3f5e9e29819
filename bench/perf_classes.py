#!/usr/bin/env python3
"""Where an update's time goes, by kind of work, in one or more perf records side by side.

    perf record -F 4000 -o fp32.data build/release/bench/bench_mas_core \\
        --benchmark_filter='^update/toyhop/mas/fp32/hidden_layers:1/threads:1/real_time$' \\
        --benchmark_min_time=4
    (the same for bf16)
    bench/perf_classes.py fp32=fp32.data:52.5 bf16=bf16.data:42.6

Each argument is LABEL=RECORD:US, US the update's time in microseconds measured without perf
(sampling makes the recorded run slower; its shares are what this uses). Prints a Markdown
table: per kind of work (CLASSES, matched on symbol names), its share of the record's update
samples times US. The binary's peak loop and setup memsets are left out, as bench/perf_kloops.py
leaves them.
"""

import argparse
import sys

from perf_kloops import LEFT_OUT, symbol_shares

# (kind of work, substrings of the names of the functions that do it); the first match counts,
# and functions matching none are the learner's own code and what it inlined.
CLASSES = (
    ("products", ("gemm_blocks", "micro_kernel", "delta_kernel", "for_each_block", "thin_panel",
                  "thin_gemm",
                  "thin_delta", "narrow_gemm", "narrow_block", "avx512_gemm", "avx512_blocks",
                  "avx512_delta", "amx_", "gemm_bias_act", "gemm_bf16")),
    ("transposes, packing, activation passes", ("transpose", "pack_", "activation_backward")),
    ("Gaussian and RNG", ("SquashedGaussian", "fill_normal", "fill_uniform", "draw_block")),
    ("replay gather", ("ReplayBuffer",)),
    ("Adam and Polyak", ("adam", "polyak")),
)
OTHER = "learner and the rest"


def classify(symbol):
    """The class of a symbol, matched on its name before its argument list: a function that
    takes a ReplayBuffer is not the replay gather. What comes before the list counts, a
    template's arguments included (parallel_chunks<mas::nn::SquashedGaussian::sample...)."""
    name = symbol.replace("(anonymous namespace)", "{anonymous}").split("(", 1)[0]
    for cls, keys in CLASSES:
        if any(k in name for k in keys):
            return cls
    return OTHER


def parse_record(arg):
    """(label, record, us) of LABEL=RECORD:US."""
    label, _, rest = arg.partition("=")
    record, _, us = rest.rpartition(":")
    try:
        if label and record:
            return label, record, float(us)
    except ValueError:
        pass
    sys.exit(f"perf_classes: '{arg}' is not LABEL=RECORD:US (US the update's microseconds)")


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("records", nargs="+", help="LABEL=RECORD:US")
    args = parser.parse_args()
    columns = []
    for label, record, us in map(parse_record, args.records):
        per_class = {}
        for percent, symbol in symbol_shares(record):
            if not any(k in symbol for k in LEFT_OUT):
                name = classify(symbol)
                per_class[name] = per_class.get(name, 0.0) + percent
        total = sum(per_class.values())
        if total == 0:
            sys.exit(f"perf_classes: {record}: no samples outside the peak loop and setup")
        columns.append((label, {name: share / total * us for name, share in per_class.items()}))
    names = [name for name, _ in CLASSES] + [OTHER]
    print("| us per update | " + " | ".join(label for label, _ in columns) + " |")
    print("|---|" + "---|" * len(columns))
    for name in names:
        print(f"| {name} | " + " | ".join(f"{c.get(name, 0.0):.1f}" for _, c in columns) + " |")


if __name__ == "__main__":
    main()
