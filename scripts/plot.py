#!/usr/bin/python3
"""Plots of a run or a sweep directory, written next to the data as PNG files.

    plot.py RUN_DIR     learning_curve.png: regular return against environment steps, one
                        line per evaluated alpha
    plot.py SWEEP_DIR   learning_curves.png: each variant's regular return (MAS at its
                        smallest evaluated alpha) as mean and spread over seeds, moving
                        average of 5 evaluations; final.md: the last evaluation (not
                        smoothed) over seeds as a table
    plot.py values EVAL_CSV OUT_PNG
                        regular and entropic value against alpha (paper Fig. 2), from
                        `mas eval --csv`
    plot.py visitation TRAJ_CSV OUT_PNG
                        ToyHop states visited by the stochastic and the deterministic
                        policy at each alpha (paper Fig. 1), from `mas eval --trajectories`

Uses Debian's python3-matplotlib (hence /usr/bin/python3); scripts/install-deps installs it.
"""
import csv
import math
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def read_metrics(path):
    with open(path, newline="") as f:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]


def curve(rows):
    """(steps, regular returns): SAC's one row per evaluation, or MAS at its smallest alpha."""
    if len({r["env_steps"] for r in rows}) == len(rows):
        sel = rows
    else:
        a = min(r["alpha_eval"] for r in rows)
        sel = [r for r in rows if r["alpha_eval"] == a]
    return [r["env_steps"] for r in sel], [r["regular_return"] for r in sel]


def smooth(values, window=5):
    out = []
    for i in range(len(values)):
        part = values[max(0, i - window + 1): i + 1]
        out.append(sum(part) / len(part))
    return out


def plot_run(run_dir):
    rows = read_metrics(os.path.join(run_dir, "metrics.csv"))
    fig, ax = plt.subplots(figsize=(7, 4.5))
    alphas = sorted({r["alpha_eval"] for r in rows})
    per_eval = len({r["env_steps"] for r in rows}) == len(rows)
    if per_eval:
        ax.plot([r["env_steps"] for r in rows], [r["regular_return"] for r in rows], label="own alpha")
    else:
        for a in alphas:
            sel = [r for r in rows if r["alpha_eval"] == a]
            ax.plot([r["env_steps"] for r in sel], [r["regular_return"] for r in sel], label=f"alpha = {a:g}")
    ax.set_xlabel("environment steps")
    ax.set_ylabel("regular return (deterministic policy)")
    ax.set_title(os.path.basename(os.path.normpath(run_dir)))
    ax.legend()
    ax.grid(alpha=0.3)
    out = os.path.join(run_dir, "learning_curve.png")
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    print(out)


def plot_sweep(sweep_dir):
    variants = sorted(d for d in os.listdir(sweep_dir) if os.path.isdir(os.path.join(sweep_dir, d)))
    fig, ax = plt.subplots(figsize=(8, 5))
    table = []
    for v in variants:
        curves = []
        for seed in sorted(os.listdir(os.path.join(sweep_dir, v))):
            path = os.path.join(sweep_dir, v, seed, "metrics.csv")
            if os.path.exists(path):
                steps, values = curve(read_metrics(path))
                if values:
                    curves.append((steps, smooth(values), values))
        if not curves:
            continue
        n = min(len(c[1]) for c in curves)
        steps = curves[0][0][:n]
        mean = [sum(c[1][i] for c in curves) / len(curves) for i in range(n)]
        std = [math.sqrt(sum((c[1][i] - mean[i]) ** 2 for c in curves) / len(curves)) for i in range(n)]
        line, = ax.plot(steps, mean, label=f"{v} ({len(curves)} seeds)")
        ax.fill_between(steps, [m - s for m, s in zip(mean, std)], [m + s for m, s in zip(mean, std)],
                        color=line.get_color(), alpha=0.15)
        finals = [c[2][n - 1] for c in curves]  # the last evaluation itself, not smoothed
        f_mean = sum(finals) / len(finals)
        f_std = math.sqrt(sum((x - f_mean) ** 2 for x in finals) / len(finals))
        table.append((v, len(curves), f_mean, f_std, min(finals), max(finals), steps[-1]))
    ax.set_xlabel("environment steps")
    ax.set_ylabel("regular return (moving average of 5 evaluations)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    out = os.path.join(sweep_dir, "learning_curves.png")
    fig.savefig(out, dpi=120)
    print(out)
    with open(os.path.join(sweep_dir, "final.md"), "w") as f:
        f.write("| variant | seeds | final regular return, mean | std | min | max | at steps |\n")
        f.write("|---|---|---|---|---|---|---|\n")
        for v, n, m, s, lo, hi, st in table:
            f.write(f"| {v} | {n} | {m:.3f} | {s:.3f} | {lo:.3f} | {hi:.3f} | {st:.0f} |\n")
    print(os.path.join(sweep_dir, "final.md"))


def plot_values(eval_csv, out):
    rows = read_metrics(eval_csv)
    alphas = [r["alpha"] for r in rows]
    fig, ax = plt.subplots(figsize=(7, 4.5))
    ax.plot(alphas, [r["regular_return"] for r in rows], "o-", color="tab:red", label="regular value (deterministic)")
    ax.set_xlabel("alpha")
    ax.set_ylabel("regular return", color="tab:red")
    ax2 = ax.twinx()
    ax2.plot(alphas, [r["entropic_value"] for r in rows], "s-", color="tab:blue", label="entropic value (stochastic)")
    ax2.set_ylabel("entropic value  sum gamma^t H_t", color="tab:blue")
    ax.grid(alpha=0.3)
    fig.legend(loc="center right", bbox_to_anchor=(0.85, 0.45))
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    print(out)


def plot_visitation(traj_csv, out):
    with open(traj_csv, newline="") as f:
        reader = csv.reader(f)
        next(reader)
        rows = [(float(r[0]), r[1], float(r[4]), float(r[5])) for r in reader if int(r[3]) > 0]
    alphas = sorted({r[0] for r in rows})
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5), sharex=True, sharey=True)
    xs = [r[2] for r in rows]
    ys = [r[3] for r in rows]
    lim_x = (min(xs + [0]) - 0.05, max(xs + [0]) + 0.05)
    lim_y = max(abs(y) for y in ys + [0.1]) + 0.05
    import numpy as np
    gx, gy = np.meshgrid(np.linspace(*lim_x, 200), np.linspace(-lim_y, lim_y, 200))
    for ax, policy in zip(axes, ["stochastic", "deterministic"]):
        ax.contourf(gx, gy, gx ** 2 - gy ** 2, levels=20, cmap="Blues_r", alpha=0.5)
        for a in alphas:
            sel = [r for r in rows if r[0] == a and r[1] == policy]
            ax.scatter([r[2] for r in sel], [r[3] for r in sel], s=6, label=f"alpha = {a:g}")
        ax.set_title(f"{policy} policy" if policy == "stochastic" else "MakeDeterministic(policy)")
        ax.set_xlabel("x")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("y")
    axes[1].legend(markerscale=3)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    print(out)


def main():
    if len(sys.argv) == 4 and sys.argv[1] == "values":
        return plot_values(sys.argv[2], sys.argv[3])
    if len(sys.argv) == 4 and sys.argv[1] == "visitation":
        return plot_visitation(sys.argv[2], sys.argv[3])
    if len(sys.argv) != 2:
        sys.exit("usage: plot.py RUN_OR_SWEEP_DIR | values EVAL_CSV OUT_PNG | visitation TRAJ_CSV OUT_PNG")
    d = sys.argv[1]
    if os.path.exists(os.path.join(d, "metrics.csv")):
        plot_run(d)
    elif os.path.isdir(d):
        plot_sweep(d)
    else:
        sys.exit(f"plot.py: {d} is neither a run nor a sweep directory")


if __name__ == "__main__":
    main()
