#!/usr/bin/python3
"""Plots of a run or a sweep directory, written next to the data as PNG files.

    plot.py RUN_DIR     learning_curve.png: regular return against environment steps, one
                        line per evaluated alpha
    plot.py SWEEP_DIR [--reference VALUE[:LABEL]]
                        learning_curves.png: each variant's regular return (MAS at its
                        smallest evaluated alpha, named in the legend; SAC at its own) as
                        mean and spread over seeds, moving average of 5 evaluations, and
                        beside it the success rate where the environment has one. Up to 6
                        variants share one axes per metric; more are drawn in panels, one
                        per family by the variant's name (mas..., sacv0..., sacv1..., the
                        rest as "other"), one row per metric, panels of a row sharing the
                        y axis. --reference draws VALUE (e.g. 3.85:optimum) as a dashed
                        grey line, named LABEL in the legend, on every regular-return
                        panel. final.md: the last evaluation (not smoothed) over seeds as
                        a table; final_by_alpha.md: that of the MAS variants per alpha
    plot.py values EVAL_CSV OUT_PNG
                        regular and entropic value against alpha (paper Fig. 2), from
                        `mas eval --csv`
    plot.py grid SWEEP_DIR NAME
                        NAME.md and NAME.png: regular return (and success rate) against alpha,
                        mean over seeds per variant, from the NAME.csv that
                        `mas eval --run RUN --csv RUN/NAME.csv` wrote into each run
    plot.py visitation TRAJ_CSV OUT_PNG
                        ToyHop states visited by the stochastic and the deterministic
                        policy at each alpha (paper Fig. 1), from `mas eval --trajectories`
    plot.py map DIR NAME
                        DIR/NAME.png: a road map's curbs, lanes, spawn points and routes, from
                        the CSV files `mas map --map NAME --out DIR` wrote
    plot.py car SWEEP_DIR OUT_DIR
                        the car's Table II (table2.md: the paper's average speed next to the
                        sweep's last evaluation, with success, route completion and off-road
                        rates, mean and spread over seeds), curves.png (average speed and
                        success on the evaluation routes against environment steps) and, where
                        the runs hold a family.csv from `mas eval --csv`, family.md/.png (each
                        MAS network's average speed and success across alpha)
    plot.py drive MAP_DIR NAME OUT_PNG CSV:LABEL ...
                        trajectories from `mas drive` drawn on map NAME (the CSV files of
                        `mas map` in MAP_DIR), zoomed to them (paper Fig. 6)

Every series of a figure gets its own colour and line style (series_styles), the same for
a variant in each panel of that figure.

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
        return [{k: float(v) if v != "" else math.nan for k, v in row.items()} for row in csv.DictReader(f)]


def curve_alpha(rows):
    """The alpha curve() evaluates a run at: None for one row per evaluation (SAC, at its own
    alpha), else (MAS, several alphas per evaluation) the smallest evaluated alpha."""
    if len({r["env_steps"] for r in rows}) == len(rows):
        return None
    return min(r["alpha_eval"] for r in rows)


def curve(rows, column="regular_return"):
    """(steps, values of column): SAC's one row per evaluation, or MAS at its smallest alpha."""
    a = curve_alpha(rows)
    sel = rows if a is None else [r for r in rows if r["alpha_eval"] == a]
    return [r["env_steps"] for r in sel], [r.get(column, math.nan) for r in sel]


# Qualitative colours (tab10 without its grey, kept for reference lines) and line styles,
# cycled together: 9 and 4 are coprime, so the first 36 series each get their own pair, and
# neighbours differ in both; further series add a marker.
SERIES_COLOURS = ["tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink",
                  "tab:olive", "tab:cyan"]
SERIES_LINESTYLES = ["-", "--", "-.", ":"]
SERIES_MARKERS = ["o", "s", "^", "v", "D", "x"]


def series_styles(names):
    """name -> dict(color=..., linestyle=...[, marker=...]) for plot's keywords, one distinct
    style per name, in the order given; build it once per figure so that a name looks the
    same in each of its panels."""
    styles = {}
    for k, name in enumerate(dict.fromkeys(names)):
        style = dict(color=SERIES_COLOURS[k % len(SERIES_COLOURS)], linestyle=SERIES_LINESTYLES[k % len(SERIES_LINESTYLES)])
        period = len(SERIES_COLOURS) * len(SERIES_LINESTYLES)
        if k >= period:
            style["marker"] = SERIES_MARKERS[(k // period - 1) % len(SERIES_MARKERS)]
        styles[name] = style
    return styles


def draw_reference(ax, reference):
    """reference: None or (value, label), a dashed grey horizontal line named in the legend."""
    if reference is not None:
        value, label = reference
        ax.axhline(value, color="tab:gray", linestyle="--", linewidth=1.2, zorder=1.5,
                   label=f"{label} = {value:g}" if label else f"reference = {value:g}")


# Panels of a large sweep, one per family, by the variant folder's name: (prefix, title).
FAMILIES = [("mas", "MAS"), ("sacv0", "SACV0"), ("sacv1", "SACV1")]
LARGE_SWEEP = 6  # more variants than this are drawn in panels


def family(name):
    for prefix, title in FAMILIES:
        if name.lower().startswith(prefix):
            return title
    return "other"


def mean_std(values):
    m = sum(values) / len(values)
    return m, math.sqrt(sum((x - m) ** 2 for x in values) / len(values))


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
        styles = series_styles(["own alpha"])
        ax.plot([r["env_steps"] for r in rows], [r["regular_return"] for r in rows], label="own alpha", **styles["own alpha"])
    else:
        styles = series_styles(alphas)
        for a in alphas:
            sel = [r for r in rows if r["alpha_eval"] == a]
            ax.plot([r["env_steps"] for r in sel], [r["regular_return"] for r in sel], label=f"alpha = {a:g}", **styles[a])
    ax.set_xlabel("environment steps")
    ax.set_ylabel("regular return (deterministic policy)")
    ax.set_title(os.path.basename(os.path.normpath(run_dir)))
    ax.legend()
    ax.grid(alpha=0.3)
    out = os.path.join(run_dir, "learning_curve.png")
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    print(out)


def series_label(name, seed_rows):
    """name, the alpha curve() evaluates its runs at (or their own) and the number of seeds."""
    alphas = sorted({curve_alpha(rows) for rows in seed_rows}, key=lambda a: (a is not None, a))
    if alphas == [None]:
        return f"{name} (own alpha, {len(seed_rows)} seeds)"
    at = " / ".join("own" if a is None else f"{a:g}" for a in alphas)
    return f"{name} at alpha = {at} ({len(seed_rows)} seeds)"


def plot_sweep(sweep_dir, reference=None):
    variants = sorted(d for d in os.listdir(sweep_dir) if os.path.isdir(os.path.join(sweep_dir, d)))
    runs = {}
    for v in variants:
        for seed in sorted(os.listdir(os.path.join(sweep_dir, v))):
            path = os.path.join(sweep_dir, v, seed, "metrics.csv")
            if os.path.exists(path):
                rows = read_metrics(path)
                if rows:
                    runs.setdefault(v, []).append(rows)
    has_success = any(not math.isnan(r.get("success_rate", math.nan)) for rs in runs.values() for rows in rs for r in rows)
    columns = ["regular_return"] + (["success_rate"] if has_success else [])
    # Panels: (title, variants). Up to LARGE_SWEEP variants share one axes per metric, side by
    # side; more get one panel per family, one row per metric, sharing y along a row.
    if len(runs) <= LARGE_SWEEP:
        panels = [("", list(runs))]
        fig, grid = plt.subplots(1, len(columns), figsize=(8 * len(columns), 5), squeeze=False)
        axes = {(column, ""): grid[0][i] for i, column in enumerate(columns)}
    else:
        titles = [t for _, t in FAMILIES] + ["other"]
        panels = [(t, [v for v in runs if family(v) == t]) for t in titles]
        panels = [(t, vs) for t, vs in panels if vs]
        fig, grid = plt.subplots(len(columns), len(panels), figsize=(6.5 * len(panels), 5 * len(columns)),
                                 squeeze=False, sharex=True, sharey="row")
        axes = {(column, t): grid[i][j] for i, column in enumerate(columns) for j, (t, _) in enumerate(panels)}
    styles = series_styles(runs)
    table = []
    for v, seed_rows in runs.items():
        finals = {}
        title = next(t for t, vs in panels if v in vs)
        for column in columns:
            ax = axes[(column, title)]
            curves = [curve(rows, column) for rows in seed_rows]
            n = min(len(c[1]) for c in curves)
            steps = curves[0][0][:n]
            smoothed = [smooth(c[1][:n]) for c in curves]
            stats = [mean_std([c[i] for c in smoothed]) for i in range(n)]
            ax.plot(steps, [m for m, _ in stats], label=series_label(v, seed_rows), **styles[v])
            ax.fill_between(steps, [m - s for m, s in stats], [m + s for m, s in stats], color=styles[v]["color"], alpha=0.15)
            finals[column] = [c[1][n - 1] for c in curves]  # the last evaluation itself, not smoothed
            finals["steps"] = steps[-1]
        table.append((v, finals))
    for i, column in enumerate(columns):
        for j, (title, vs) in enumerate(panels):
            ax = axes[(column, title)]
            if column == "regular_return":
                draw_reference(ax, reference)
            if title:
                mas = any(curve_alpha(rows) is not None for v in vs for rows in runs[v])
                ax.set_title(title + (" (at its smallest evaluated alpha)" if mas and title == "MAS" else ""))
            if i == len(columns) - 1 or len(panels) == 1:
                ax.set_xlabel("environment steps")
            if j == 0:
                ax.set_ylabel(("regular return" if column == "regular_return" else "success rate (deterministic policy)")
                              + " (moving average of 5 evaluations)")
            ax.grid(alpha=0.3)
            if i == 0 or len(panels) == 1:  # in panels, the rows below draw the same series
                ax.legend(fontsize=8)
    fig.tight_layout()
    out = os.path.join(sweep_dir, "learning_curves.png")
    fig.savefig(out, dpi=120)
    print(out)
    with open(os.path.join(sweep_dir, "final.md"), "w") as f:
        f.write("| variant | seeds | final regular return, mean | std | min | max |" + (" success rate, mean |" if has_success else "") + " at steps |\n")
        f.write("|---|---|---|---|---|---|" + ("---|" if has_success else "") + "---|\n")
        for v, finals in table:
            regular = finals["regular_return"]
            m, sd = mean_std(regular)
            cells = [v, str(len(regular)), f"{m:.3f}", f"{sd:.3f}", f"{min(regular):.3f}", f"{max(regular):.3f}"]
            if has_success:
                cells.append(f"{mean_std(finals['success_rate'])[0]:.2f}")
            cells.append(f"{finals['steps']:.0f}")
            f.write("| " + " | ".join(cells) + " |\n")
    print(os.path.join(sweep_dir, "final.md"))
    write_final_by_alpha(sweep_dir, runs, has_success)


def write_final_by_alpha(sweep_dir, runs, has_success):
    """final_by_alpha.md: the last evaluation of each variant evaluated at several alphas
    (MAS), per alpha, mean over seeds."""
    lines = []
    for v, seed_rows in runs.items():
        last = [[r for r in rows if r["env_steps"] == rows[-1]["env_steps"]] for rows in seed_rows]
        if all(len(rows) < 2 for rows in last):
            continue  # one alpha per evaluation (SAC; SACV1's changes between seeds)
        alphas = sorted({r["alpha_eval"] for rows in last for r in rows})
        # Alphas every seed evaluated get a row each; the rest (Proj's mean, which differs
        # between seeds) share one row.
        common = [a for a in alphas if all(any(r["alpha_eval"] == a for r in rows) for rows in last)]
        groups = [(f"{a:g}", lambda r, a=a: r["alpha_eval"] == a) for a in common]
        if len(common) < len(alphas):
            groups.append(("mean of P (per seed)", lambda r: r["alpha_eval"] not in common))
        for label, pick in groups:
            sel = [r for rows in last for r in rows if pick(r)]
            m, sd = mean_std([r["regular_return"] for r in sel])
            cells = [v, label, str(len(sel)), f"{m:.3f}", f"{sd:.3f}"]
            if has_success:
                cells.append(f"{mean_std([r['success_rate'] for r in sel])[0]:.2f}")
            lines.append("| " + " | ".join(cells) + " |\n")
    if not lines:
        return
    out = os.path.join(sweep_dir, "final_by_alpha.md")
    with open(out, "w") as f:
        f.write("| variant | alpha | seeds | final regular return, mean | std |" + (" success rate, mean |" if has_success else "") + "\n")
        f.write("|---|---|---|---|---|" + ("---|" if has_success else "") + "\n")
        f.writelines(lines)
    print(out)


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


def plot_grid(sweep_dir, name):
    by_variant = {}
    for v in sorted(os.listdir(sweep_dir)):
        vdir = os.path.join(sweep_dir, v)
        if not os.path.isdir(vdir):
            continue
        for seed in sorted(os.listdir(vdir)):
            path = os.path.join(vdir, seed, name + ".csv")
            if os.path.exists(path):
                by_variant.setdefault(v, []).append(read_metrics(path))
    if not by_variant:
        sys.exit(f"plot.py: no {name}.csv in the runs of {sweep_dir}")
    has_success = any(not math.isnan(r.get("success_rate", math.nan)) for rs in by_variant.values() for rows in rs for r in rows)
    columns = ["regular_return"] + (["success_rate"] if has_success else [])
    fig, axes = plt.subplots(1, len(columns), figsize=(7 * len(columns), 4.5), squeeze=False)
    lines = []
    styles = series_styles(by_variant)
    for v, seed_rows in by_variant.items():
        alphas = sorted({r["alpha"] for rows in seed_rows for r in rows})
        stats = {c: [mean_std([r[c] for rows in seed_rows for r in rows if r["alpha"] == a]) for a in alphas] for c in columns}
        for ax, c in zip(axes[0], columns):
            ax.errorbar(alphas, [m for m, _ in stats[c]], yerr=[s for _, s in stats[c]], capsize=3,
                        label=f"{v} ({len(seed_rows)} seeds)", **{"marker": "o", **styles[v]})
        for k, a in enumerate(alphas):
            m, sd = stats["regular_return"][k]
            cells = [v, f"{a:g}", str(len(seed_rows)), f"{m:.3f}", f"{sd:.3f}"]
            if has_success:
                cells.append(f"{stats['success_rate'][k][0]:.2f}")
            lines.append("| " + " | ".join(cells) + " |\n")
    for ax, c in zip(axes[0], columns):
        ax.set_xscale("symlog", linthresh=0.01)
        ax.set_xlabel("alpha the policy is conditioned on")
        ax.set_ylabel("regular return (deterministic policy)" if c == "regular_return" else "success rate (deterministic policy)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(os.path.join(sweep_dir, name + ".png"), dpi=120)
    with open(os.path.join(sweep_dir, name + ".md"), "w") as f:
        f.write("| variant | alpha | seeds | regular return, mean | std |" + (" success rate, mean |" if has_success else "") + "\n")
        f.write("|---|---|---|---|---|" + ("---|" if has_success else "") + "\n")
        f.writelines(lines)
    print(os.path.join(sweep_dir, name + ".md"))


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


def read_rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def plot_map(d, name):
    """Curbs in black, lane centres and junction movements in grey, spawn points as dots,
    each route in its own colour, with its start (circle) and goal (cross)."""
    curbs = read_rows(os.path.join(d, f"{name}_curbs.csv"))
    lanes = read_rows(os.path.join(d, f"{name}_lanes.csv"))
    spawns = read_rows(os.path.join(d, f"{name}_spawns.csv"))
    routes = read_rows(os.path.join(d, f"{name}_routes.csv"))
    xs = [float(c["x0"]) for c in curbs] + [float(c["x1"]) for c in curbs]
    ys = [float(c["y0"]) for c in curbs] + [float(c["y1"]) for c in curbs]
    width = max(xs) - min(xs)
    fig, ax = plt.subplots(figsize=(10, 10 * (max(ys) - min(ys)) / width + 0.5))
    for c in curbs:
        ax.plot([float(c["x0"]), float(c["x1"])], [float(c["y0"]), float(c["y1"])], color="black", lw=0.8)
    pieces = {}
    for r in lanes:
        pieces.setdefault(r["piece"], []).append((float(r["x"]), float(r["y"])))
    for pts in pieces.values():
        ax.plot([p[0] for p in pts], [p[1] for p in pts], color="0.7", lw=0.5)
    ax.scatter([float(s["x"]) for s in spawns], [float(s["y"]) for s in spawns], s=4, color="0.4", zorder=3)
    by_route = {}
    for r in routes:
        by_route.setdefault(r["route"], []).append((float(r["x"]), float(r["y"])))
    cmap = plt.get_cmap("tab20")
    for k, (route, pts) in enumerate(sorted(by_route.items())):
        colour = cmap(k % 20)
        ax.plot([p[0] for p in pts], [p[1] for p in pts], color=colour, lw=1.2, alpha=0.8)
        ax.plot(*pts[0], "o", color=colour, ms=4)
        ax.plot(*pts[-1], "x", color=colour, ms=6)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"{name}: {len(by_route)} routes, {len(spawns)} spawn points")
    fig.tight_layout()
    out = os.path.join(d, f"{name}.png")
    fig.savefig(out, dpi=130)
    print(out)


# Table II of the paper: average speed (m/s) and its standard deviation over 25 Town02
# routes x 5 seeds.
PAPER_TABLE2 = {"sacv1_high": (3.01, 0.85), "sacv1_reg": (3.34, 1.34), "sacv1_low": (4.70, 1.36),
                "mas1": (6.30, 1.32), "mas5": (3.74, 1.56), "mas6": (2.82, 1.54), "mas7": (3.19, 1.23)}
CAR_COLUMNS = ["avg_speed", "speed_std", "success_rate", "route_completion", "off_road"]


def sweep_runs(sweep_dir):
    runs = {}
    for v in sorted(os.listdir(sweep_dir)):
        vdir = os.path.join(sweep_dir, v)
        if not os.path.isdir(vdir):
            continue
        for seed in sorted(os.listdir(vdir)):
            path = os.path.join(vdir, seed, "metrics.csv")
            if os.path.exists(path) and os.path.exists(os.path.join(vdir, seed, "summary.json")):
                runs.setdefault(v, []).append((os.path.join(vdir, seed), read_metrics(path)))
    return runs


def fmt_stat(values, digits=2):
    m, sd = mean_std(values)
    return f"{m:.{digits}f} +- {sd:.{digits}f}"


def plot_car(sweep_dir, out_dir):
    runs = sweep_runs(sweep_dir)
    if not runs:
        sys.exit(f"plot.py: no finished runs in {sweep_dir}")
    os.makedirs(out_dir, exist_ok=True)
    order = [v for v in PAPER_TABLE2 if v in runs] + [v for v in runs if v not in PAPER_TABLE2]
    with open(os.path.join(out_dir, "table2.md"), "w") as f:
        f.write("| variant | paper avg speed | paper std | avg speed (m/s) | speed std (m/s) | success | route completion | off-road | seeds | env-steps |\n")
        f.write("|---|---|---|---|---|---|---|---|---|---|\n")
        for v in order:
            finals = []
            for _, rows in runs[v]:
                steps, _ = curve(rows)
                last = [r for r in rows if r["env_steps"] == steps[-1]]
                finals.append(min(last, key=lambda r: r["alpha_eval"]))  # MAS at alpha 0
            paper = PAPER_TABLE2.get(v)
            cells = [v, f"{paper[0]:.2f}" if paper else "", f"{paper[1]:.2f}" if paper else ""]
            cells += [fmt_stat([r[c] for r in finals]) for c in CAR_COLUMNS]
            cells += [str(len(finals)), f"{finals[0]['env_steps']:.0f}"]
            f.write("| " + " | ".join(cells) + " |\n")
    print(os.path.join(out_dir, "table2.md"))

    fig, axes = plt.subplots(1, 2, figsize=(15, 5))
    styles = series_styles(order)
    for v in order:
        for ax, column in zip(axes, ["avg_speed", "success_rate"]):
            curves = [curve(rows, column) for _, rows in runs[v]]
            n = min(len(c[1]) for c in curves)
            steps = curves[0][0][:n]
            stats = [mean_std([c[1][i] for c in curves]) for i in range(n)]
            ax.plot(steps, [m for m, _ in stats], label=f"{v} ({len(curves)} seeds)", **styles[v])
            ax.fill_between(steps, [m - sd for m, sd in stats], [m + sd for m, sd in stats], color=styles[v]["color"], alpha=0.12)
    axes[0].set_ylabel("average speed on the Town02 test routes (m/s)")
    axes[1].set_ylabel("success rate on the Town02 test routes")
    for ax in axes:
        ax.set_xlabel("environment steps (all cars)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("deterministic policy (MAS at alpha 0), mean and standard deviation over seeds")
    fig.tight_layout()
    fig.savefig(os.path.join(out_dir, "curves.png"), dpi=120)
    print(os.path.join(out_dir, "curves.png"))

    family = {}
    for v in order:
        for run_dir, _ in runs[v]:
            path = os.path.join(run_dir, "family.csv")
            if os.path.exists(path):
                family.setdefault(v, []).append(read_metrics(path))
    if not family:
        return
    fig, axes = plt.subplots(1, 2, figsize=(13, 4.5))
    with open(os.path.join(out_dir, "family.md"), "w") as f:
        f.write("| variant | alpha | seeds | avg speed (m/s) | success | route completion | off-road |\n|---|---|---|---|---|---|---|\n")
        for v, seed_rows in family.items():
            alphas = sorted({r["alpha"] for rows in seed_rows for r in rows})
            for ax, column in zip(axes, ["avg_speed", "success_rate"]):
                stats = [mean_std([r[column] for rows in seed_rows for r in rows if r["alpha"] == a]) for a in alphas]
                ax.errorbar(alphas, [m for m, _ in stats], yerr=[sd for _, sd in stats], capsize=3,
                            label=f"{v} ({len(seed_rows)} seeds)", **{"marker": "o", **styles[v]})
            for a in alphas:
                at = [r for rows in seed_rows for r in rows if r["alpha"] == a]
                cells = [v, f"{a:g}", str(len(at))] + [fmt_stat([r[c] for r in at]) for c in ["avg_speed", "success_rate", "route_completion", "off_road"]]
                f.write("| " + " | ".join(cells) + " |\n")
    for ax, label in zip(axes, ["average speed (m/s)", "success rate"]):
        ax.set_xscale("symlog", linthresh=0.05)
        ax.set_xlabel("alpha the deterministic policy is conditioned on")
        ax.set_ylabel(label + " on the Town02 test routes")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(os.path.join(out_dir, "family.png"), dpi=120)
    print(os.path.join(out_dir, "family.md"))


def plot_drive(map_dir, name, out, traces):
    curbs = read_rows(os.path.join(map_dir, f"{name}_curbs.csv"))
    lanes = read_rows(os.path.join(map_dir, f"{name}_lanes.csv"))
    fig, ax = plt.subplots(figsize=(8, 8))
    xs, ys = [], []
    for spec in traces:
        path, label = spec.split(":", 1)
        rows = [r for r in read_rows(path) if r["x"] != ""]
        x = [float(r["x"]) for r in rows]
        y = [float(r["y"]) for r in rows]
        xs += x
        ys += y
        line, = ax.plot(x, y, "o-", ms=3, lw=1.5, label=f"{label}: {len(rows) - 1} steps, "
                        f"{sum(math.hypot(x[i + 1] - x[i], y[i + 1] - y[i]) for i in range(len(x) - 1)):.1f} m")
        ax.plot(x[-1], y[-1], "s", color=line.get_color(), ms=7)
    pad = 10
    x0, x1, y0, y1 = min(xs) - pad, max(xs) + pad, min(ys) - pad, max(ys) + pad
    for c in curbs:
        ax.plot([float(c["x0"]), float(c["x1"])], [float(c["y0"]), float(c["y1"])], color="black", lw=1)
    pieces = {}
    for r in lanes:
        pieces.setdefault(r["piece"], []).append((float(r["x"]), float(r["y"])))
    for pts in pieces.values():
        ax.plot([p[0] for p in pts], [p[1] for p in pts], color="0.75", lw=0.6, zorder=0)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(fontsize=8, loc="best")
    ax.set_title("from a common state: deterministic policies, 0.1 s per dot")
    fig.tight_layout()
    fig.savefig(out, dpi=130)
    print(out)


def main():
    if len(sys.argv) == 4 and sys.argv[1] == "values":
        return plot_values(sys.argv[2], sys.argv[3])
    if len(sys.argv) == 4 and sys.argv[1] == "grid":
        return plot_grid(sys.argv[2], sys.argv[3])
    if len(sys.argv) == 4 and sys.argv[1] == "car":
        return plot_car(sys.argv[2], sys.argv[3])
    if len(sys.argv) >= 6 and sys.argv[1] == "drive":
        return plot_drive(sys.argv[2], sys.argv[3], sys.argv[4], sys.argv[5:])
    if len(sys.argv) == 4 and sys.argv[1] == "map":
        return plot_map(sys.argv[2], sys.argv[3])
    if len(sys.argv) == 4 and sys.argv[1] == "visitation":
        return plot_visitation(sys.argv[2], sys.argv[3])
    usage = ("usage: plot.py RUN_DIR | SWEEP_DIR [--reference VALUE[:LABEL]] | values EVAL_CSV OUT_PNG | grid SWEEP_DIR NAME"
             " | visitation TRAJ_CSV OUT_PNG | map DIR NAME | car SWEEP_DIR OUT_DIR | drive MAP_DIR NAME OUT_PNG CSV:LABEL ...")
    args = sys.argv[1:]
    reference = None
    if len(args) == 3 and args[1] == "--reference":
        spec = args[2]
    elif len(args) == 2 and args[1].startswith("--reference="):
        spec = args[1][len("--reference="):]
    elif len(args) == 1:
        spec = None
    else:
        sys.exit(usage)
    if spec is not None:
        value, _, label = spec.partition(":")
        try:
            reference = (float(value), label)
            if not math.isfinite(reference[0]):
                raise ValueError
        except ValueError:
            sys.exit(f"plot.py: --reference {spec}: VALUE[:LABEL] with a number VALUE, e.g. 3.85:optimum")
    d = args[0]
    if os.path.exists(os.path.join(d, "metrics.csv")):
        if reference is not None:
            sys.exit("plot.py: --reference is for a sweep directory, and " + d + " is a run")
        plot_run(d)
    elif os.path.isdir(d):
        plot_sweep(d, reference)
    else:
        sys.exit(f"plot.py: {d} is neither a run nor a sweep directory")


if __name__ == "__main__":
    main()
