#!/usr/bin/python3
"""Plots of a run or a sweep directory, written next to the data as PNG files.

    plot.py RUN_DIR     learning_curve.png: regular return against environment steps, one
                        line per evaluated alpha
    plot.py SWEEP_DIR [--reference VALUE[:LABEL]] [--baseline VARIANT] [--out OUT_DIR]
                        learning_curves.png: each variant's regular return of the
                        deterministic and of the stochastic policy (MAS at its smallest
                        evaluated alpha, named in the legend; SAC at its own) as mean and
                        sample std over seeds, moving average of 5 evaluations, and beside
                        them the success rates where the environment has one. Up to 6
                        variants share one axes per metric; more are drawn in panels, one
                        per family by the variant's name (mas..., sacv0..., sacv1..., the
                        rest as "other"), one row per metric, panels of a row sharing the
                        y axis. --reference draws VALUE (e.g. 3.85:optimum) as a dashed
                        grey line, named LABEL in the legend, on every regular-return
                        panel. final.md: per variant over seeds (mean +- sample std) the
                        last evaluation's deterministic and stochastic return and success
                        rates, the best evaluation's deterministic return, with a positive
                        --reference how many seeds end within 1 % of it in each mode,
                        and two-sided
                        Welch and Mann-Whitney p-values of the last deterministic return
                        against --baseline (default: the SAC variant with the highest
                        mean); final_by_alpha.md: the last evaluation of the MAS variants
                        per alpha. The files go to OUT_DIR (default SWEEP_DIR)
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
                        sweep's last evaluation, over all and over successful episodes, with
                        success, route completion and off-road rates, the stochastic
                        policy's speed and success, mean +- sample std over seeds, and the
                        Welch p-value of the average speed against the fastest SACV1, and for
                        variants named <variant>_bf16 beside <variant>_fp32 against those
                        fp32 runs), curves.png (average speed and
                        success on the evaluation routes against environment steps) and, where
                        the runs hold a family.csv from `mas eval --csv`, family.md/.png (each
                        MAS network's average speed and success across alpha)
    plot.py scales ROOT [OUT_DIR]
                        a reward-scale grid (ROOT/scale_<S>/<variant>/seed<N>, from
                        scripts/reward_scale): scales.md (per scale the last and best
                        deterministic return, the stochastic return, success rates, the
                        learned alpha and entropy against SACV1's target, when the target
                        binds and when the return settles) and scales.png (return, entropy
                        and alpha against environment steps)
    plot.py ablations ROOT OUT_MD [VALUE[:LABEL]]
                        an ablation grid (ROOT/<setting>/<variant>/seed<N>, from
                        scripts/ablations) as one table: per setting and variant over seeds
                        the last deterministic return (MAS at its smallest evaluated alpha)
                        with its min and max, the stochastic return, success rates where
                        the environment has them, with a reference the seeds within 1 % of
                        it in each mode, and two-sided Welch and Mann-Whitney p-values of
                        the last deterministic return against the same variant's
                        "default" setting
    plot.py expert CSV OUT_MD
                        the rows of `mas expert --csv` (the car's scripted expert) as a
                        Markdown table
    plot.py nocrash DIR OUT_DIR
                        NoCrash in traffic: OUT_DIR/expert.md (the scripted expert on
                        Town02's 25 test routes per traffic condition, from DIR/expert_<condition>.csv
                        of scripts/nocrash_expert) and OUT_DIR/traffic.md (the scripted traffic
                        alone, the last row of each DIR/traffic_<town>_<condition>.csv of
                        scripts/traffic_check) and OUT_DIR/learned.md (learned policies in
                        each condition, DIR/runs/<variant>/seed<N>/nocrash_<condition>.csv of
                        scripts/nocrash_table)
    plot.py scaling ROOT EXPERT_CSV OUT_DIR
                        the scaling study (ROOT/<env>/<setting>/<variant>/seed<N>, from
                        scripts/scaling_sweep): scaling.md (per setting and variant the last
                        evaluation, the env-steps and training seconds to 95 % success and
                        to the expert's speed, from EXPERT_CSV, on the car and to return 3.8
                        on ToyHop), agents.md (MAS's gain from many agents against SACV1's),
                        cost.md (each stage's cost per unit of work) and curves_<env>.png
    plot.py scene MAP_DIR NAME BOXES_CSV OUT_PNG
                        a traffic scene: the vehicles of `mas traffic --boxes` as boxes
                        coloured by speed on map NAME (the CSV files of `mas map` in MAP_DIR)
    plot.py drive MAP_DIR NAME OUT_PNG CSV:LABEL ...
                        trajectories from `mas drive` drawn on map NAME (the CSV files of
                        `mas map` in MAP_DIR), zoomed to them (paper Fig. 6)

Every series of a figure gets its own colour and line style (series_styles), the same for
a variant in each panel of that figure.

Uses Debian's python3-matplotlib (hence /usr/bin/python3); scripts/install-deps installs it.
"""
import contextlib
import csv
import io
import math
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def write_whole(path, write, suffix=""):
    """write(tmp) fills path.tmp.<pid><suffix>, which then replaces path: the file is written
    whole or not at all. On any error (a full or read-only disk) the temporary file goes, path
    stays as it was, and an OSError names path."""
    tmp = f"{path}.tmp.{os.getpid()}{suffix}"
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException as e:
        with contextlib.suppress(OSError):
            os.remove(tmp)
        if isinstance(e, OSError):
            raise OSError(e.errno, e.strerror or str(e), path) from e
        raise


@contextlib.contextmanager
def atomic_open(path):
    """A text file to write as with open(path, "w"), written whole by write_whole on closing."""
    text = io.StringIO()
    yield text

    def write(tmp):
        with open(tmp, "w") as f:
            f.write(text.getvalue())

    write_whole(path, write)


def save_figure(fig, path, dpi):
    """fig as a PNG at path, written whole (write_whole; the temporary name ends in .png so
    that matplotlib writes a PNG)."""
    write_whole(path, lambda tmp: fig.savefig(tmp, dpi=dpi), ".png")


def read_metrics(path):
    with open(path, newline="") as f:
        return [{k: float(v) if v != "" else math.nan for k, v in row.items()} for row in csv.DictReader(f)]


def curve_alpha(rows):
    """The alpha curve() evaluates a run at: None for one row per evaluation (SAC, at its own
    alpha), else (MAS, several alphas per evaluation) the smallest evaluated alpha."""
    if len({r["env_steps"] for r in rows}) == len(rows):
        return None
    return min(r["alpha_eval"] for r in rows)


def curve_rows(rows):
    """The rows of a run's curve: SAC's one row per evaluation, or MAS's at its smallest alpha."""
    a = curve_alpha(rows)
    return rows if a is None else [r for r in rows if r["alpha_eval"] == a]


def curve(rows, column="regular_return"):
    """(steps, values of column) along curve_rows(rows)."""
    sel = curve_rows(rows)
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


# Statistics. Every spread in the tables and figures is the sample standard deviation over
# seeds (divisor n - 1; 0 for one seed), every test two-sided over the seeds' values.
def mean_std(values):
    """(mean, sample standard deviation) of the finite values; (nan, nan) over none."""
    values = [x for x in values if not math.isnan(x)]
    if not values:
        return math.nan, math.nan
    m = sum(values) / len(values)
    if len(values) < 2:
        return m, 0.0
    return m, math.sqrt(sum((x - m) ** 2 for x in values) / (len(values) - 1))


def welch_p(a, b):
    """Two-sided Welch t-test p-value of a against b (nan with fewer than 2 values in either, or
    none varying)."""
    from scipy import stats
    a = [x for x in a if not math.isnan(x)]
    b = [x for x in b if not math.isnan(x)]
    if len(a) < 2 or len(b) < 2 or (max(a) == min(a) and max(b) == min(b)):
        return math.nan
    return float(stats.ttest_ind(a, b, equal_var=False).pvalue)


def mann_whitney_p(a, b):
    """Two-sided Mann-Whitney U test p-value of a against b (nan with fewer than 2 values in
    either)."""
    from scipy import stats
    a = [x for x in a if not math.isnan(x)]
    b = [x for x in b if not math.isnan(x)]
    if len(a) < 2 or len(b) < 2:
        return math.nan
    return float(stats.mannwhitneyu(a, b, alternative="two-sided").pvalue)


def fmt_p(p):
    return "-" if math.isnan(p) else (f"{p:.2g}" if p >= 1e-4 else "< 1e-4")


def smooth(values, window=5):
    out = []
    for i in range(len(values)):
        part = values[max(0, i - window + 1): i + 1]
        out.append(sum(part) / len(part))
    return out


def plot_run(run_dir):
    rows = read_metrics(os.path.join(run_dir, "metrics.csv"))
    if not rows:
        sys.exit(f"plot.py: {run_dir} has no evaluation yet (its metrics.csv holds only the header); plot it after its first one (run.eval_every)")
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
    save_figure(fig, out, dpi=120)
    print(out)


def series_label(name, seed_rows):
    """name, the alpha curve() evaluates its runs at (or their own) and the number of seeds."""
    alphas = sorted({curve_alpha(rows) for rows in seed_rows}, key=lambda a: (a is not None, a))
    if alphas == [None]:
        return f"{name} (own alpha, {len(seed_rows)} seeds)"
    at = " / ".join("own" if a is None else f"{a:g}" for a in alphas)
    return f"{name} at alpha = {at} ({len(seed_rows)} seeds)"


CURVE_LABELS = {"regular_return": "regular return, deterministic policy",
                "stochastic_return": "regular return, stochastic policy",
                "success_rate": "success rate, deterministic policy",
                "stochastic_success_rate": "success rate, stochastic policy"}


def plot_sweep(sweep_dir, reference=None, baseline=None, out_dir=None):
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
    columns = ["regular_return", "stochastic_return"] + (["success_rate", "stochastic_success_rate"] if has_success else [])
    # Panels: (title, variants). Up to LARGE_SWEEP variants share one axes per metric, side by
    # side; more get one panel per family, one row per metric, sharing y along a row.
    if len(runs) <= LARGE_SWEEP:
        # The deterministic policy above, the stochastic one below; return, then success.
        panels = [("", list(runs))]
        fig, grid = plt.subplots(2, len(columns) // 2, figsize=(8 * len(columns) // 2, 9), squeeze=False, sharex=True)
        axes = {(column, ""): grid[k % 2][k // 2] for k, column in enumerate(columns)}
    else:
        titles = [t for _, t in FAMILIES] + ["other"]
        panels = [(t, [v for v in runs if family(v) == t]) for t in titles]
        panels = [(t, vs) for t, vs in panels if vs]
        fig, grid = plt.subplots(len(columns), len(panels), figsize=(6.5 * len(panels), 5 * len(columns)),
                                 squeeze=False, sharex=True, sharey="row")
        axes = {(column, t): grid[i][j] for i, column in enumerate(columns) for j, (t, _) in enumerate(panels)}
    styles = series_styles(runs)
    for v, seed_rows in runs.items():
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
    for i, column in enumerate(columns):
        for j, (title, vs) in enumerate(panels):
            ax = axes[(column, title)]
            if column in ("regular_return", "stochastic_return"):
                draw_reference(ax, reference)
            if title:
                mas = any(curve_alpha(rows) is not None for v in vs for rows in runs[v])
                ax.set_title(title + (" (at its smallest evaluated alpha)" if mas and title == "MAS" else ""))
            if i == len(columns) - 1 or len(panels) == 1:
                ax.set_xlabel("environment steps")
            if j == 0:
                ax.set_ylabel(CURVE_LABELS[column] + " (moving average of 5 evaluations)")
            ax.grid(alpha=0.3)
            if i == 0 or len(panels) == 1:  # in panels, the rows below draw the same series
                ax.legend(fontsize=8)
    fig.tight_layout()
    out_dir = out_dir or sweep_dir
    os.makedirs(out_dir, exist_ok=True)
    out = os.path.join(out_dir, "learning_curves.png")
    save_figure(fig, out, dpi=120)
    print(out)
    write_final(out_dir, runs, has_success, baseline, reference)
    write_final_by_alpha(out_dir, runs, has_success)


def is_sac(variant):
    return family(variant) in ("SACV0", "SACV1")


def final_values(rows, column):
    """(last, best) of a run's curve in column: its last evaluation and its best one (MAS at its
    smallest evaluated alpha, SAC at its own); nan where the column is missing."""
    _, values = curve(rows, column)
    finite = [v for v in values if not math.isnan(v)]
    return (values[-1] if values else math.nan), (max(finite) if finite else math.nan)


def near_reference(values, reference):
    """'k of n': how many of values lie within 1 % of a positive reference value (below it or
    above)."""
    near = sum(1 for v in values if abs(v - reference) <= 0.01 * reference)
    return f"{near} of {len(values)}"


def mode_cells(seed_rows, reference, has_success):
    """The per-mode cells final.md and the ablations table share: with a positive reference,
    the seeds whose last return lies within 1 % of it in each mode; with success, the last
    success rate in each mode (mean +- sample std)."""
    cells = []
    if reference:
        cells += [near_reference([final_values(rows, c)[0] for rows in seed_rows], reference[0])
                  for c in ("regular_return", "stochastic_return")]
    if has_success:
        cells += [fmt_stat([final_values(rows, c)[0] for rows in seed_rows])
                  for c in ("success_rate", "stochastic_success_rate")]
    return cells


def write_final(sweep_dir, runs, has_success, baseline=None, reference=None):
    """final.md: per variant over seeds, the deterministic and the stochastic policy's return
    (and success rate) at the last evaluation, the deterministic policy's best evaluation,
    with a positive reference (value, label) the seeds whose last return lies within 1 % of
    it in each mode, and two-sided tests of the last deterministic return against the
    baseline variant's (by default the SAC variant with the highest mean)."""
    last = {v: [final_values(rows, "regular_return")[0] for rows in rs] for v, rs in runs.items()}
    if baseline is None:
        sac = [v for v in runs if is_sac(v)]
        baseline = max(sac, key=lambda v: mean_std(last[v])[0]) if sac else None
    elif baseline not in runs:
        sys.exit(f"plot.py: --baseline {baseline} is not a variant of {sweep_dir} ({', '.join(runs)})")
    head = ["variant", "seeds", "at steps", "deterministic return, last", "best", "stochastic return, last"]
    near = reference is not None and reference[0] > 0
    if near:
        name = reference[1] or f"{reference[0]:g}"
        head += [f"within 1 % of {name}, deterministic", "stochastic"]
    if has_success:
        head += ["success, deterministic", "success, stochastic"]
    if baseline:
        head += [f"p vs {baseline} (Welch)", "p (Mann-Whitney)"]
    out = os.path.join(sweep_dir, "final.md")
    with atomic_open(out) as f:
        f.write("Mean +- sample std (divisor n - 1) over seeds; MAS at its smallest evaluated alpha, SAC at its own; "
                "p: two-sided tests of the last deterministic return against the baseline's.\n\n")
        f.write("| " + " | ".join(head) + " |\n")
        f.write("|" + "---|" * len(head) + "\n")
        for v, seed_rows in runs.items():
            steps = min(curve(rows)[0][-1] for rows in seed_rows)
            cells = [v, str(len(seed_rows)), f"{steps:.0f}", fmt_stat(last[v], 3),
                     fmt_stat([final_values(rows, "regular_return")[1] for rows in seed_rows], 3),
                     fmt_stat([final_values(rows, "stochastic_return")[0] for rows in seed_rows], 3)]
            cells += mode_cells(seed_rows, reference if near else None, has_success)
            if baseline:
                cells += ["-", "-"] if v == baseline else [fmt_p(welch_p(last[v], last[baseline])),
                                                            fmt_p(mann_whitney_p(last[v], last[baseline]))]
            f.write("| " + " | ".join(cells) + " |\n")
    print(out)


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
    with atomic_open(out) as f:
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
    save_figure(fig, out, dpi=120)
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
    save_figure(fig, os.path.join(sweep_dir, name + ".png"), dpi=120)
    with atomic_open(os.path.join(sweep_dir, name + ".md")) as f:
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
    save_figure(fig, out, dpi=120)
    print(out)


def read_rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def read_road(map_dir, name):
    """The curbs and the lane centres of map NAME, as `mas map` wrote them into map_dir."""
    return (read_rows(os.path.join(map_dir, f"{name}_curbs.csv")),
            read_rows(os.path.join(map_dir, f"{name}_lanes.csv")))


def road_figure(curbs):
    """A figure 10 inches wide, as tall as the curbs' extent asks for."""
    xs = [float(c["x0"]) for c in curbs] + [float(c["x1"]) for c in curbs]
    ys = [float(c["y0"]) for c in curbs] + [float(c["y1"]) for c in curbs]
    return plt.subplots(figsize=(10, 10 * (max(ys) - min(ys)) / (max(xs) - min(xs)) + 0.5))


def draw_road(ax, curbs, lanes, curb_width=0.8, lane_colour="0.7", lane_width=0.5):
    """Curbs in black, lane centres and junction movements in grey, below everything else."""
    for c in curbs:
        ax.plot([float(c["x0"]), float(c["x1"])], [float(c["y0"]), float(c["y1"])], color="black", lw=curb_width)
    pieces = {}
    for r in lanes:
        pieces.setdefault(r["piece"], []).append((float(r["x"]), float(r["y"])))
    for pts in pieces.values():
        ax.plot([p[0] for p in pts], [p[1] for p in pts], color=lane_colour, lw=lane_width, zorder=0)


def plot_map(d, name):
    """Curbs in black, lane centres and junction movements in grey, spawn points as dots,
    each route in its own colour, with its start (circle) and goal (cross)."""
    curbs, lanes = read_road(d, name)
    spawns = read_rows(os.path.join(d, f"{name}_spawns.csv"))
    routes = read_rows(os.path.join(d, f"{name}_routes.csv"))
    fig, ax = road_figure(curbs)
    draw_road(ax, curbs, lanes)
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
    save_figure(fig, out, dpi=130)
    print(out)


# Table II of the paper: average speed (m/s) and its standard deviation over 25 Town02
# routes x 5 seeds.
PAPER_TABLE2 = {"sacv1_high": (3.01, 0.85), "sacv1_reg": (3.34, 1.34), "sacv1_low": (4.70, 1.36),
                "mas1": (6.30, 1.32), "mas5": (3.74, 1.56), "mas6": (2.82, 1.54), "mas7": (3.19, 1.23)}
# Table II's columns: (metrics.csv column, header). The deterministic policy's (MAS at alpha 0),
# then the stochastic policy's; "-" where the runs predate a column.
CAR_TABLE_COLUMNS = [("avg_speed", "avg speed (m/s)"), ("avg_speed_successful", "avg speed, successful episodes"),
                     ("speed_std", "speed std (m/s)"), ("success_rate", "success"),
                     ("route_completion", "route completion"), ("off_road", "off-road"),
                     ("stochastic_avg_speed", "stochastic: avg speed"),
                     ("stochastic_success_rate", "stochastic: success")]


def finished(run_dir, rows):
    """Whether a run is complete: it wrote its summary.json, or (a page's committed copy
    without one) its metrics reach the config's run.total_steps."""
    if os.path.exists(os.path.join(run_dir, "summary.json")):
        return True
    total = read_config_value(run_dir, "run", "total_steps") if os.path.exists(os.path.join(run_dir, "config.toml")) else None
    return bool(rows) and total is not None and rows[-1]["env_steps"] >= float(total)


def sweep_runs(sweep_dir):
    """variant -> [(run_dir, metrics rows)] of the finished runs of DIR/<variant>/<seed>/."""
    runs = {}
    for v in sorted(os.listdir(sweep_dir)):
        vdir = os.path.join(sweep_dir, v)
        if not os.path.isdir(vdir):
            continue
        for seed in sorted(os.listdir(vdir), key=lambda d: (len(d), d)):
            path = os.path.join(vdir, seed, "metrics.csv")
            if os.path.exists(path):
                rows = read_metrics(path)
                if finished(os.path.join(vdir, seed), rows):
                    runs.setdefault(v, []).append((os.path.join(vdir, seed), rows))
    return runs


def fmt_stat(values, digits=2):
    """mean +- sample std; a single value alone; "(k of n)" after it where only k of the n
    values are numbers (a seed without a successful episode, say); "-" where none is."""
    finite = [x for x in values if not math.isnan(x)]
    if not finite:
        return "-"
    m, sd = mean_std(finite)
    text = f"{m:.{digits}f}" if len(finite) == 1 else f"{m:.{digits}f} +- {sd:.{digits}f}"
    return text if len(finite) == len(values) else f"{text} ({len(finite)} of {len(values)})"


FAMILY_COLUMNS = ["avg_speed", "success_rate", "route_completion", "off_road", "stochastic_avg_speed",
                  "stochastic_success_rate"]


PRECISIONS = ("_fp32", "_bf16")


def paper_variant(v):
    """The paper's variant a folder name stands for: <variant>_fp32 and <variant>_bf16 (a
    precision comparison's runs) are <variant>."""
    for suffix in PRECISIONS:
        if v.endswith(suffix):
            return v[: -len(suffix)]
    return v


def plot_car(sweep_dir, out_dir):
    runs = sweep_runs(sweep_dir)
    if not runs:
        sys.exit(f"plot.py: no finished runs in {sweep_dir}")
    os.makedirs(out_dir, exist_ok=True)
    paper_order = list(PAPER_TABLE2)
    order = sorted(runs, key=lambda v: (paper_order.index(paper_variant(v)) if paper_variant(v) in PAPER_TABLE2
                                        else len(paper_order), paper_variant(v), v))
    # A precision comparison (<variant>_fp32 beside <variant>_bf16) tests each bf16 variant
    # against its fp32 runs as well.
    fp32_of = {v: paper_variant(v) + "_fp32" for v in order
               if v.endswith("_bf16") and paper_variant(v) + "_fp32" in runs}
    finals = {}
    for v in order:
        finals[v] = []
        for _, rows in runs[v]:
            steps, _ = curve(rows)
            last = [r for r in rows if r["env_steps"] == steps[-1]]
            finals[v].append(min(last, key=lambda r: r["alpha_eval"]))  # MAS at alpha 0
    speeds = {v: [r["avg_speed"] for r in finals[v]] for v in order}
    sacv1 = [v for v in order if v.startswith("sacv1")]
    baseline = max(sacv1, key=lambda v: mean_std(speeds[v])[0]) if sacv1 else None
    with atomic_open(os.path.join(out_dir, "table2.md")) as f:
        head = ["variant", "paper avg speed", "paper std"] + [label for _, label in CAR_TABLE_COLUMNS]
        if baseline:
            head += [f"p avg speed vs {baseline} (Welch)"]
        if fp32_of:
            head += ["p avg speed vs the variant's fp32 (Welch)"]
        head += ["seeds", "env-steps"]
        f.write("| " + " | ".join(head) + " |\n")
        f.write("|" + "---|" * len(head) + "\n")
        for v in order:
            paper = PAPER_TABLE2.get(paper_variant(v))
            cells = [v, f"{paper[0]:.2f}" if paper else "", f"{paper[1]:.2f}" if paper else ""]
            cells += [fmt_stat([r.get(c, math.nan) for r in finals[v]]) for c, _ in CAR_TABLE_COLUMNS]
            if baseline:
                cells.append("-" if v == baseline else fmt_p(welch_p(speeds[v], speeds[baseline])))
            if fp32_of:
                cells.append(fmt_p(welch_p(speeds[v], speeds[fp32_of[v]])) if v in fp32_of else "-")
            cells += [str(len(finals[v])), f"{finals[v][0]['env_steps']:.0f}"]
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
    save_figure(fig, os.path.join(out_dir, "curves.png"), dpi=120)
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
    with atomic_open(os.path.join(out_dir, "family.md")) as f:
        f.write("| variant | alpha | seeds | avg speed (m/s) | success | route completion | off-road | stochastic: avg speed | stochastic: success |\n"
                "|---|---|---|---|---|---|---|---|---|\n")
        for v, seed_rows in family.items():
            alphas = sorted({r["alpha"] for rows in seed_rows for r in rows})
            for ax, column in zip(axes, ["avg_speed", "success_rate"]):
                stats = [mean_std([r[column] for rows in seed_rows for r in rows if r["alpha"] == a]) for a in alphas]
                ax.errorbar(alphas, [m for m, _ in stats], yerr=[sd for _, sd in stats], capsize=3,
                            label=f"{v} ({len(seed_rows)} seeds)", **{"marker": "o", **styles[v]})
            for a in alphas:
                at = [r for rows in seed_rows for r in rows if r["alpha"] == a]
                cells = [v, f"{a:g}", str(len(at))] + [fmt_stat([r.get(c, math.nan) for r in at]) for c in FAMILY_COLUMNS]
                f.write("| " + " | ".join(cells) + " |\n")
    for ax, label in zip(axes, ["average speed (m/s)", "success rate"]):
        ax.set_xscale("symlog", linthresh=0.05)
        ax.set_xlabel("alpha the deterministic policy is conditioned on")
        ax.set_ylabel(label + " on the Town02 test routes")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, os.path.join(out_dir, "family.png"), dpi=120)
    print(os.path.join(out_dir, "family.md"))


# Action dimensions of the environments (SACV1's target entropy is -dim(A) + offset).
ACT_DIM = {"toyhop": 2, "halfcheetah": 6, "reach": 3, "car": 2}


def read_config_value(run_dir, section, key):
    """A value of a run's config.toml, as text with quotes stripped (None if absent)."""
    current = None
    with open(os.path.join(run_dir, "config.toml")) as f:
        for line in f:
            line = line.strip()
            if line.startswith("["):
                current = line.strip("[]")
            elif current == section and line.split("=")[0].strip() == key:
                return line.split("=", 1)[1].strip().strip('"')
    return None


def settles_at(steps, values, fraction=0.1):
    """The first step from which values stay within fraction of their range of the last value
    (nan for fewer than 2 values)."""
    if len(values) < 2:
        return math.nan
    tol = fraction * (max(values) - min(values))
    at = steps[-1]
    for t, v in zip(reversed(steps), reversed(values)):
        if abs(v - values[-1]) > tol:
            break
        at = t
    return at


def binds_at(steps, entropy, target, tol=0.25):
    """The first step from which the entropy stays within tol nats of the target (nan if its
    last value is not)."""
    at = math.nan
    for t, h in zip(reversed(steps), reversed(entropy)):
        if math.isnan(h) or abs(h - target) > tol:
            break
        at = t
    return at


def plot_scales(root, out_dir=None):
    """OUT_DIR (default ROOT)/scales.md and scales.png: SACV1-RegEnt's reward-scale grid
    (ROOT/scale_<S>/<variant>/seed<N>):
    per scale the last and best deterministic return, the stochastic return and success rates,
    the learned alpha and entropy at the end, when the entropy target binds and when the
    deterministic return settles."""
    grid = []
    for d in os.listdir(root):
        if d.startswith("scale_") and os.path.isdir(os.path.join(root, d)):
            runs = sweep_runs(os.path.join(root, d))
            for v, seed_runs in runs.items():
                grid.append((float(d[len("scale_"):]), v, seed_runs))
    if not grid:
        sys.exit(f"plot.py: no finished runs under {root}/scale_*/")
    grid.sort(key=lambda g: (g[1], g[0]))
    fig, axes = plt.subplots(1, 3, figsize=(20, 5))
    styles = series_styles([f"{v} x{scale:g}" for scale, v, _ in grid])
    has_success = any(not math.isnan(r.get("success_rate", math.nan)) for _, _, rs in grid for _, rows in rs for r in rows)
    head = ["variant", "reward scale", "seeds", "at steps", "deterministic return, last", "best", "stochastic return, last"]
    if has_success:
        head += ["success, deterministic", "success, stochastic"]
    # The car's speeds, where the runs have them.
    speeds = [(c, label) for c, label in (("avg_speed", "avg speed"), ("avg_speed_successful", "avg speed, successful"),
                                          ("stochastic_avg_speed", "stochastic: avg speed"))
              if any(c in rows[-1] for _, _, rs in grid for _, rows in rs)]
    head += [label for _, label in speeds]
    head += ["alpha, last", "entropy, last", "target", "target binds at (seeds)", "return settles at"]
    # Tests against the scale with the highest mean last deterministic return, per variant.
    last = {(scale, v): [rows[-1]["regular_return"] for _, rows in seed_runs] for scale, v, seed_runs in grid}
    best = {}
    for (scale, v), values in last.items():
        if v not in best or mean_std(values)[0] > mean_std(last[(best[v], v)])[0]:
            best[v] = scale
    head += ["p vs the best scale (Welch)"]
    lines = []
    for scale, v, seed_runs in grid:
        rows_of = [rows for _, rows in seed_runs]
        env = read_config_value(seed_runs[0][0], "run", "env")
        offset = float(read_config_value(seed_runs[0][0], "sac", "target_entropy_offset") or 0)
        target = -ACT_DIM[env] + offset
        n = min(len(rows) for rows in rows_of)
        steps = [r["env_steps"] for r in rows_of[0][:n]]
        mean_curve = {c: [mean_std([rows[i][c] for rows in rows_of])[0] for i in range(n)]
                      for c in ("regular_return", "entropy", "train_alpha")}
        label = f"{v} x{scale:g}"
        axes[0].plot(steps, smooth(mean_curve["regular_return"]), label=label, **styles[label])
        axes[1].plot(steps, mean_curve["entropy"], label=label, **styles[label])
        axes[2].plot(steps, mean_curve["train_alpha"], label=label, **styles[label])
        binds = [binds_at([r["env_steps"] for r in rows], [r["entropy"] for r in rows], target) for rows in rows_of]
        bound = [b for b in binds if not math.isnan(b)]
        cells = [v, f"{scale:g}", str(len(rows_of)), f"{min(rows[-1]['env_steps'] for rows in rows_of):.0f}",
                 fmt_stat([rows[-1]["regular_return"] for rows in rows_of], 3),
                 fmt_stat([max(r["regular_return"] for r in rows) for rows in rows_of], 3),
                 fmt_stat([rows[-1]["stochastic_return"] for rows in rows_of], 3)]
        if has_success:
            cells += [fmt_stat([rows[-1].get(c, math.nan) for rows in rows_of]) for c in ("success_rate", "stochastic_success_rate")]
        cells += [fmt_stat([rows[-1].get(c, math.nan) for rows in rows_of]) for c, _ in speeds]
        cells += [fmt_stat([rows[-1]["train_alpha"] for rows in rows_of], 4),
                  fmt_stat([rows[-1]["entropy"] for rows in rows_of]), f"{target:g}",
                  (f"{mean_std(bound)[0]:.0f} ({len(bound)} of {len(binds)})" if bound else f"never (0 of {len(binds)})"),
                  f"{settles_at(steps, smooth(mean_curve['regular_return'])):.0f}",
                  "best" if scale == best[v] else fmt_p(welch_p(last[(scale, v)], last[(best[v], v)]))]
        lines.append("| " + " | ".join(cells) + " |\n")
        axes[1].axhline(target, color="tab:gray", linestyle="--", linewidth=1)
    axes[0].set_ylabel("deterministic return (seed mean, moving average of 5)")
    axes[1].set_ylabel("policy entropy in training (nats; dashed: the target)")
    axes[2].set_ylabel("learned alpha")
    axes[2].set_yscale("log")
    for ax in axes:
        ax.set_xlabel("environment steps")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    out_dir = out_dir or root
    os.makedirs(out_dir, exist_ok=True)
    save_figure(fig, os.path.join(out_dir, "scales.png"), dpi=110)
    print(os.path.join(out_dir, "scales.png"))
    out = os.path.join(out_dir, "scales.md")
    with atomic_open(out) as f:
        f.write("Mean +- sample std (divisor n - 1) over seeds. Target binds at: the first evaluation from which "
                "the training entropy stays within 0.25 nats of the target, mean over the seeds where it does. "
                "Return settles at: the first evaluation from which the seed-mean deterministic return "
                "(moving average of 5) stays within 10 % of its range of its last value. p: Welch's two-sided test of "
                "the last deterministic return against the best scale's.\n\n")
        f.write("| " + " | ".join(head) + " |\n")
        f.write("|" + "---|" * len(head) + "\n")
        f.writelines(lines)
    print(out)


def ablations_table(root, out, reference=None):
    """OUT (Markdown): every setting x variant of an ablation grid, against the variant's
    "default" setting (plot.py's docstring)."""
    grid = {}
    for setting in sorted(os.listdir(root)):
        if os.path.isdir(os.path.join(root, setting)):
            for v, seed_runs in sweep_runs(os.path.join(root, setting)).items():
                grid[(setting, v)] = [rows for _, rows in seed_runs]
    if not grid:
        sys.exit(f"plot.py: no finished runs under {root}/<setting>/<variant>/")
    has_success = any(not math.isnan(rows[-1].get("success_rate", math.nan)) for rs in grid.values() for rows in rs)
    head = ["setting", "variant", "seeds", "deterministic return, last", "min", "max", "stochastic return, last"]
    if reference:
        name = reference[1] or f"{reference[0]:g}"
        head += [f"within 1 % of {name}, deterministic", "stochastic"]
    if has_success:
        head += ["success, deterministic", "success, stochastic"]
    head += ["p vs default (Welch)", "p (Mann-Whitney)"]
    last = {k: [final_values(rows, "regular_return")[0] for rows in rs] for k, rs in grid.items()}
    lines = []
    for (setting, v), rows_of in sorted(grid.items(), key=lambda kv: (kv[0][1], kv[0][0] != "default", kv[0][0])):
        values = last[(setting, v)]
        cells = [setting, v, str(len(rows_of)), fmt_stat(values, 3), f"{min(values):.3f}", f"{max(values):.3f}",
                 fmt_stat([final_values(rows, "stochastic_return")[0] for rows in rows_of], 3)]
        cells += mode_cells(rows_of, reference, has_success)
        base = last.get(("default", v))
        if setting == "default" or base is None:
            cells += ["-", "-"]
        else:
            cells += [fmt_p(welch_p(values, base)), fmt_p(mann_whitney_p(values, base))]
        lines.append("| " + " | ".join(cells) + " |\n")
    with atomic_open(out) as f:
        f.write("Mean +- sample std (divisor n - 1) over seeds; MAS at its smallest evaluated alpha, SAC at its own; "
                "p: two-sided tests of the last deterministic return against the same variant's default setting.\n\n")
        f.write("| " + " | ".join(head) + " |\n")
        f.write("|" + "---|" * len(head) + "\n")
        f.writelines(lines)
    print(out)


def expert_table(csv_path, out):
    """OUT (Markdown): the rows of `mas expert --csv` files (CSV_PATH), one per setting."""
    rows = read_metrics(csv_path)
    columns = [("avg_speed", "avg speed (m/s)"), ("avg_speed_successful", "avg speed, successful episodes"),
               ("speed_std", "speed std (m/s)"), ("success_rate", "success"), ("route_completion", "route completion"),
               ("off_road", "off-road")]
    with atomic_open(out) as f:
        f.write("| lateral accel (m/s^2) | decel (m/s^2) | lookahead | speed lead (s) | episodes | "
                + " | ".join(label for _, label in columns) + " |\n")
        f.write("|" + "---|" * (5 + len(columns)) + "\n")
        for r in rows:
            cells = [f"{r['lateral_accel']:g}", f"{r['decel']:g}",
                     f"max({r['lookahead_min']:g} m, {r['lookahead_time']:g} s)", f"{r['speed_lead']:g}",
                     f"{r['episodes']:.0f}"]
            cells += ["-" if math.isnan(r[c]) else f"{r[c]:.2f}" for c, _ in columns]
            f.write("| " + " | ".join(cells) + " |\n")
    print(out)


NOCRASH_CONDITIONS = ("empty", "regular", "dense")
NOCRASH_COLUMNS = [("success_rate", "success"), ("vehicle_collision", "vehicle collision"), ("off_road", "off-road (curb)"),
                   ("off_route", "off-route"), ("timeout", "timeout"), ("route_completion", "route completion"),
                   ("avg_speed", "avg speed (m/s)"), ("avg_speed_successful", "avg speed, successful (m/s)")]


def nocrash_learned_table(runs_dir, out):
    """learned.md: each variant's runs (RUNS/<variant>/seed<N>/nocrash_<condition>.csv, the
    run's final policy evaluated in that traffic, MAS at alpha 0), mean +- std over seeds per
    condition, both modes' success, and Welch's p on the success rate against SACV1-LowEnt."""
    results = {}  # variant -> condition -> [row per seed]
    for v in sorted(os.listdir(runs_dir)):
        for seed in sorted(os.listdir(os.path.join(runs_dir, v)), key=lambda d: (len(d), d)):
            for condition in NOCRASH_CONDITIONS:
                path = os.path.join(runs_dir, v, seed, f"nocrash_{condition}.csv")
                if os.path.exists(path):
                    row = min(read_metrics(path), key=lambda r: r["alpha"])
                    results.setdefault(v, {}).setdefault(condition, []).append(row)
    if not results:
        sys.exit(f"plot.py: no <variant>/seed<N>/nocrash_<condition>.csv in {runs_dir}")
    order = [v for v in PAPER_TABLE2 if v in results] + [v for v in results if v not in PAPER_TABLE2]
    baseline = "sacv1_low" if "sacv1_low" in results else None
    columns = NOCRASH_COLUMNS + [("stochastic_success_rate", "stochastic: success"),
                                 ("stochastic_avg_speed", "stochastic: avg speed (m/s)")]
    with atomic_open(out) as f:
        head = ["traffic", "variant", "seeds"] + [label for _, label in columns]
        if baseline:
            head.append(f"p success vs {baseline} (Welch)")
        f.write("| " + " | ".join(head) + " |\n|" + "---|" * len(head) + "\n")
        for condition in NOCRASH_CONDITIONS:
            for v in order:
                rows = results[v].get(condition, [])
                if not rows:
                    continue
                cells = [condition, v, str(len(rows))]
                cells += [fmt_stat([r.get(c, math.nan) for r in rows]) for c, _ in columns]
                if baseline:
                    base = [r["success_rate"] for r in results[baseline].get(condition, [])]
                    cells.append("-" if v == baseline else fmt_p(welch_p([r["success_rate"] for r in rows], base)))
                f.write("| " + " | ".join(cells) + " |\n")
    print(out)


def nocrash_tables(d, out_dir):
    """docs/results/nocrash.md's tables from the files in d, each where its files are:
    expert.md (expert_<condition>.csv), traffic.md (traffic_<town>_<condition>.csv) and
    learned.md (runs/, nocrash_learned_table)."""
    os.makedirs(out_dir, exist_ok=True)
    expert = [(c, os.path.join(d, f"expert_{c}.csv")) for c in NOCRASH_CONDITIONS]
    expert = [(c, r) for c, path in expert if os.path.exists(path) for r in read_metrics(path)]
    traffic = [(town, c, os.path.join(d, f"traffic_{town}_{c}.csv")) for town in ("town01", "town02")
               for c in NOCRASH_CONDITIONS]
    traffic = [(town, c, read_metrics(path)[-1]) for town, c, path in traffic if os.path.exists(path)]
    runs = os.path.join(d, "runs")
    if not expert and not traffic and not os.path.isdir(runs):
        sys.exit(f"plot.py: no expert_<condition>.csv, traffic_<town>_<condition>.csv or runs/ in {d}")
    if expert:
        out = os.path.join(out_dir, "expert.md")
        with atomic_open(out) as f:
            f.write("| traffic | episodes | " + " | ".join(label for _, label in NOCRASH_COLUMNS) + " |\n")
            f.write("|" + "---|" * (2 + len(NOCRASH_COLUMNS)) + "\n")
            for condition, r in expert:
                cells = [condition, f"{r['episodes']:.0f}"]
                cells += ["0.00" if c == "vehicle_collision" and c not in r else
                          "-" if math.isnan(r.get(c, math.nan)) else f"{r[c]:.2f}" for c, _ in NOCRASH_COLUMNS]
                f.write("| " + " | ".join(cells) + " |\n")
        print(out)
    if traffic:
        out = os.path.join(out_dir, "traffic.md")
        with atomic_open(out) as f:
            f.write("| town | traffic | steps | simulated hours | vehicle collisions | watchdog respawns | routes finished "
                    "| mean speed (m/s) | longest stop (s) |\n|" + "---|" * 9 + "\n")
            for town, condition, r in traffic:
                f.write(f"| {town} | {condition} | {r['step']:.0f} | {r['step'] * 0.1 / 3600:.2f} | {r['collisions']:.0f} "
                        f"| {r['respawns']:.0f} | {r['goals']:.0f} | {r['mean_speed']:.2f} | {r['longest_stop_s']:.1f} |\n")
        print(out)
    if os.path.isdir(runs):
        nocrash_learned_table(runs, os.path.join(out_dir, "learned.md"))


def plot_scene(map_dir, name, boxes_csv, out):
    from matplotlib.patches import Polygon
    curbs, lanes = read_road(map_dir, name)
    boxes = read_metrics(boxes_csv)
    fig, ax = road_figure(curbs)
    draw_road(ax, curbs, lanes, lane_colour="0.8")
    cmap = plt.get_cmap("viridis")
    top = 40.0 / 3.6
    for b in boxes:
        cx, cy, hx, hy = b["cx"], b["cy"], b["hx"], b["hy"]
        l, w = b["half_length"], b["half_width"]
        corners = [(cx + sl * l * hx - sw * w * hy, cy + sl * l * hy + sw * w * hx)
                   for sl, sw in ((1, 1), (1, -1), (-1, -1), (-1, 1))]
        ax.add_patch(Polygon(corners, closed=True, facecolor=cmap(min(b["speed"] / top, 1.0)),
                             edgecolor="black", lw=0.4, zorder=3))
    mappable = plt.cm.ScalarMappable(cmap=cmap, norm=plt.Normalize(0, top))
    fig.colorbar(mappable, ax=ax, shrink=0.6, label="speed (m/s)")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"{name}: {len(boxes)} vehicles")
    fig.tight_layout()
    save_figure(fig, out, dpi=130)
    print(out)


def plot_drive(map_dir, name, out, traces):
    curbs, lanes = read_road(map_dir, name)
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
    draw_road(ax, curbs, lanes, curb_width=1, lane_colour="0.75", lane_width=0.6)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(fontsize=8, loc="best")
    ax.set_title("from a common state: deterministic policies, 0.1 s per dot")
    fig.tight_layout()
    save_figure(fig, out, dpi=130)
    print(out)


# The scaling study (scripts/scaling_sweep): ROOT/<env>/<setting>/<variant>/seed<N>. A target
# is (label, tests): reached at the first evaluation meeting every (column, threshold); the
# car's expert-speed target (added from EXPERT_CSV) also asks for the success target.
SCALING_SUCCESS = ("success_rate", 0.95)
SCALING_TARGETS = {"car": [("95 % success", [SCALING_SUCCESS])],
                   "toyhop": [("return 3.8", [("regular_return", 3.8)])]}
SCALING_STAGES = ("act_s", "env_s", "replay_s", "update_s")


def scaling_setting(name):
    """(agents, batch, updates per transition) of a setting named n<agents>_b<batch>_rr<a>[-<b>]."""
    import re
    m = re.fullmatch(r"n(\d+)_b(\d+)_rr(\d+)(?:-(\d+))?", name)
    if not m:
        sys.exit(f"plot.py: scaling setting '{name}' is not n<agents>_b<batch>_rr<ratio>")
    return int(m[1]), int(m[2]), int(m[3]) / int(m[4] or 1)


def scaling_ratio_text(ratio):
    return f"{ratio:g}" if ratio >= 1 else f"1/{1 / ratio:g}"


def scaling_curve(rows):
    """The run's evaluations (MAS at its smallest evaluated alpha), each with train_s: the
    training seconds so far (acting, environment, replay and updates; evaluations and
    checkpoints left out)."""
    out, total = [], 0.0
    for r in curve_rows(rows):
        total += sum(r[k] for k in SCALING_STAGES)
        out.append(dict(r, train_s=total))
    return out


def first_reaching(curve, tests):
    """The first evaluation meeting every (column, threshold) of tests, or None."""
    return next((r for r in curve if all(r[c] >= t for c, t in tests)), None)


def scaling_runs(root):
    """env -> setting -> variant -> [evaluations of each finished seed]."""
    out = {}
    for env in sorted(os.listdir(root)):
        edir = os.path.join(root, env)
        if not os.path.isdir(edir):
            continue
        for setting in sorted(os.listdir(edir)):
            for v, seed_runs in sweep_runs(os.path.join(edir, setting)).items():
                out.setdefault(env, {}).setdefault(setting, {})[v] = [scaling_curve(rows) for _, rows in seed_runs]
    return out


def scaling_arms(settings):
    """The star design's arms: (title, [settings]) for agents (batch 256 at the largest replay
    ratio run at batch 256), batch (the centre's agents, gradient samples per transition as
    the agents arm's) and replay ratio (the centre's agents at batch 1024), the centre's agents
    being the count most of the other settings share; then any settings outside the arms."""
    from collections import Counter
    parsed = {s: scaling_setting(s) for s in settings}
    ratios_256 = [r for _, b, r in parsed.values() if b == 256]
    agents_arm = [s for s, (_, b, r) in parsed.items() if b == 256 and r == max(ratios_256)] if ratios_256 else []
    rest = [s for s in settings if s not in agents_arm]
    n0 = Counter(parsed[s][0] for s in rest).most_common(1)[0][0] if rest else None
    samples0 = {parsed[s][1] * parsed[s][2] for s in agents_arm}
    batch_arm = [s for s in settings if parsed[s][0] == n0 and parsed[s][1] * parsed[s][2] in samples0]
    ratio_arm = [s for s in settings if parsed[s][0] == n0 and parsed[s][1] == 1024]
    others = [s for s in settings if s not in agents_arm + batch_arm + ratio_arm]
    arms = [("agents", sorted(agents_arm, key=parsed.get)), ("batch", sorted(batch_arm, key=parsed.get)),
            ("replay ratio", sorted(ratio_arm, key=lambda s: -parsed[s][2]))]
    return arms + ([("outside the arms", sorted(others, key=parsed.get))] if others else [])


def plot_scaling(root, expert_csv, out_dir):
    """scaling.md (per environment, setting and variant over seeds: the last evaluation, the
    env-steps and training seconds to each target, the whole run's training seconds and where
    they went), agents.md (MAS against SACV1 from the fewest to the most agents: Welch p of
    each, and of the difference of their gains), cost.md (each stage's cost per unit of its
    work) and curves_<env>.png (each arm's curves against env-steps and training seconds)."""
    runs = scaling_runs(root)
    if not runs:
        sys.exit(f"plot.py: no finished runs in {root}/<env>/<setting>/<variant>/seed<N>")
    os.makedirs(out_dir, exist_ok=True)
    expert = read_metrics(expert_csv)[0]["avg_speed"] if "car" in runs else math.nan
    targets = dict(SCALING_TARGETS)
    targets["car"] = targets["car"] + [(f"expert's {expert:.2f} m/s", [("avg_speed", expert), SCALING_SUCCESS])]
    finals = {"car": [("avg_speed", "avg speed (m/s)"), ("success_rate", "success")],
              "toyhop": [("regular_return", "return")]}
    with atomic_open(os.path.join(out_dir, "scaling.md")) as f:
        for env in sorted(runs):
            head = ["setting", "variant", "agents", "batch", "updates per transition", "samples per transition",
                    "seeds", "env-steps", "updates"] + [label for _, label in finals[env]]
            for label, _ in targets[env]:
                head += [f"env-steps to {label}", f"train s to {label}"]
            head += ["train s", "update share", "env-steps per s"]
            f.write(f"**{env}**\n\n| " + " | ".join(head) + " |\n|" + "---|" * len(head) + "\n")
            for setting in sorted(runs[env], key=scaling_setting):
                n, b, r = scaling_setting(setting)
                for v in sorted(runs[env][setting]):
                    curves = runs[env][setting][v]
                    last = [c[-1] for c in curves]
                    cells = [setting, v, str(n), str(b), scaling_ratio_text(r), f"{r * b:g}", str(len(curves)),
                             f"{last[0]['env_steps']:.0f}", f"{last[0]['updates']:.0f}"]
                    cells += [fmt_stat([x[c] for x in last]) for c, _ in finals[env]]
                    for _, tests in targets[env]:
                        hits = [first_reaching(c, tests) for c in curves]
                        cells.append(fmt_stat([h["env_steps"] if h else math.nan for h in hits], 0))
                        cells.append(fmt_stat([h["train_s"] if h else math.nan for h in hits], 1))
                    cells.append(fmt_stat([x["train_s"] for x in last], 1))
                    cells.append(fmt_stat([sum(e["update_s"] for e in c) / x["train_s"] for c, x in zip(curves, last)]))
                    cells.append(fmt_stat([x["env_steps"] / x["train_s"] for x in last], 0))
                    f.write("| " + " | ".join(cells) + " |\n")
            f.write("\n")
    write_scaling_cost(runs, os.path.join(out_dir, "cost.md"))
    if any(scaling_agents_arm(runs[env]) for env in runs):  # a star design's runs
        write_scaling_agents(runs, finals, os.path.join(out_dir, "agents.md"))
        for env in runs:
            column = finals[env][0][0]
            # The dotted line: the threshold of the target whose first test is on that column.
            line = next((tests[0][1] for _, tests in targets[env] if tests[0][0] == column), None)
            plot_scaling_curves(env, runs[env], finals[env][0], line, os.path.join(out_dir, f"curves_{env}.png"))
    print(os.path.join(out_dir, "scaling.md"))


def difference_of_gains_p(a0, a1, b0, b1):
    """Two-sided p of (mean a1 - mean a0) = (mean b1 - mean b0): Welch's t on the four groups'
    variances with Satterthwaite's degrees of freedom (nan with fewer than 2 values in any)."""
    from scipy import stats
    groups = [[x for x in g if not math.isnan(x)] for g in (a0, a1, b0, b1)]
    if any(len(g) < 2 for g in groups):
        return math.nan
    stats_ = [mean_std(g) + (len(g),) for g in groups]
    var = [sd * sd / k for _, sd, k in stats_]
    if sum(var) == 0:
        return math.nan
    gain = (stats_[1][0] - stats_[0][0]) - (stats_[3][0] - stats_[2][0])
    t = gain / math.sqrt(sum(var))
    df = sum(var) ** 2 / sum(v * v / (k - 1) for v, (_, _, k) in zip(var, stats_))
    return float(2 * stats.t.sf(abs(t), df))


def scaling_agents_arm(settings):
    """(arm, MAS variant, SACV1 variant) where the agents arm has 2 settings or more that all
    ran a MAS and a SACV1 variant, else None."""
    arm = scaling_arms(list(settings))[0][1]
    if len(arm) < 2:
        return None
    variants = sorted(set.intersection(*(set(settings[s]) for s in arm)))
    mas = next((v for v in variants if v.startswith("mas")), None)
    sac = next((v for v in variants if v.startswith("sacv1")), None)
    return (arm, mas, sac) if mas and sac else None


def write_scaling_agents(runs, finals, out):
    """agents.md: along the agents arm, per environment, agent count and final metric, MAS's
    and SACV1's last evaluation and Welch's p of one against the other; then each variant's
    gain from the fewest to the most agents, its Welch p, and the p of MAS's gain against
    SACV1's (difference_of_gains_p)."""
    with atomic_open(out) as f:
        head = ["env", "metric", "agents", "setting", "MAS", "SACV1", "p MAS vs SACV1 (Welch)"]
        f.write("| " + " | ".join(head) + " |\n|" + "---|" * len(head) + "\n")
        gains = []
        for env in sorted(runs):
            found = scaling_agents_arm(runs[env])
            if found is None:
                continue
            arm, mas, sac = found
            for column, label in finals[env]:
                last = {(s, v): [c[-1][column] for c in runs[env][s][v]] for s in arm for v in (mas, sac)}
                for s in arm:
                    a, b = last[(s, mas)], last[(s, sac)]
                    f.write("| " + " | ".join([env, label, str(scaling_setting(s)[0]), s, f"{fmt_stat(a)} ({mas})",
                                               f"{fmt_stat(b)} ({sac})", fmt_p(welch_p(a, b))]) + " |\n")
                lo, hi = arm[0], arm[-1]
                for v in (mas, sac):
                    a0, a1 = last[(lo, v)], last[(hi, v)]
                    p_diff = difference_of_gains_p(a0, a1, last[(lo, sac)], last[(hi, sac)]) if v == mas else math.nan
                    gains.append([env, label, v, f"{scaling_setting(lo)[0]} -> {scaling_setting(hi)[0]}",
                                  f"{mean_std(a1)[0] - mean_std(a0)[0]:+.2f}", fmt_p(welch_p(a1, a0)),
                                  f"{fmt_p(p_diff)} (vs {sac})" if v == mas else "-"])
        head = ["env", "metric", "variant", "agents", "gain", "p gain (Welch)", "p MAS gain = SACV1 gain"]
        f.write("\n| " + " | ".join(head) + " |\n|" + "---|" * len(head) + "\n")
        for cells in gains:
            f.write("| " + " | ".join(cells) + " |\n")
    print(out)


def write_scaling_cost(runs, out):
    """cost.md: per environment and setting, over every run of it, each stage's seconds per
    unit of its work: acting and the environment per agent-step, replay per transition added
    and per gradient sample (its adds and its minibatch gathers together), the update per
    gradient sample and per update."""
    with atomic_open(out) as f:
        head = ["env", "setting", "runs", "act (us per agent-step)", "env (us per agent-step)",
                "replay (us per transition)", "replay (ns per sample)", "update (us per sample)",
                "update (ms per update)"]
        f.write("| " + " | ".join(head) + " |\n|" + "---|" * len(head) + "\n")
        for env in sorted(runs):
            for setting in sorted(runs[env], key=scaling_setting):
                _, b, _ = scaling_setting(setting)
                curves = [c for v in runs[env][setting].values() for c in v]
                steps = [c[-1]["env_steps"] for c in curves]
                updates = [c[-1]["updates"] for c in curves]
                total = {k: [sum(e[k] for e in c) for c in curves] for k in SCALING_STAGES}
                per = lambda k, units, scale: fmt_stat([t / u * scale for t, u in zip(total[k], units)], 3)  # noqa: E731
                cells = [env, setting, str(len(curves)), per("act_s", steps, 1e6), per("env_s", steps, 1e6),
                         per("replay_s", steps, 1e6), per("replay_s", [u * b for u in updates], 1e9),
                         per("update_s", [u * b for u in updates], 1e6),
                         per("update_s", updates, 1e3)]
                f.write("| " + " | ".join(cells) + " |\n")
    print(out)


def plot_scaling_curves(env, settings, final, line, out):
    """Each arm's mean curve over seeds of the first final metric, against env-steps (top row)
    and training seconds (bottom row); MAS solid, SACV1 dashed, a colour per setting; a
    target's threshold on that metric (line, or None) dotted."""
    column, label = final
    arms = scaling_arms(list(settings))
    fig, axes = plt.subplots(2, len(arms), figsize=(5.2 * len(arms), 7.6), squeeze=False)
    for j, (title, arm) in enumerate(arms):
        if not arm:
            continue
        colours = {s: SERIES_COLOURS[k % len(SERIES_COLOURS)] for k, s in enumerate(arm)}
        for s in arm:
            n, b, r = scaling_setting(s)
            for v, curves in sorted(settings[s].items()):
                k = min(len(c) for c in curves)
                mean = lambda key: [sum(c[i][key] for c in curves) / len(curves) for i in range(k)]  # noqa: E731
                style = dict(color=colours[s], linestyle="-" if v.startswith("mas") else "--", linewidth=1.4)
                name = f"{v} N={n} B={b} rr={scaling_ratio_text(r)}"
                axes[0][j].plot(mean("env_steps"), mean(column), label=name, **style)
                axes[1][j].plot(mean("train_s"), mean(column), **style)
        for i, xlabel in enumerate(["env-steps", "training seconds (one core)"]):
            ax = axes[i][j]
            ax.set_xscale("log")
            if line is not None:
                ax.axhline(line, color="tab:gray", linestyle=":", linewidth=1)
            ax.set_xlabel(xlabel)
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
        axes[0][j].set_title(f"{env}: {title}")
        axes[0][j].legend(fontsize=6.5)
    fig.tight_layout()
    save_figure(fig, out, 110)


def parse_reference(spec):
    """"3.85:optimum" -> (3.85, "optimum"); exits naming a VALUE that is not a finite number."""
    value, _, label = spec.partition(":")
    try:
        reference = (float(value), label)
        if not math.isfinite(reference[0]):
            raise ValueError
    except ValueError:
        sys.exit(f"plot.py: --reference {spec}: VALUE[:LABEL] with a number VALUE, e.g. 3.85:optimum")
    return reference


def main():
    if len(sys.argv) == 4 and sys.argv[1] == "values":
        return plot_values(sys.argv[2], sys.argv[3])
    if len(sys.argv) == 4 and sys.argv[1] == "grid":
        return plot_grid(sys.argv[2], sys.argv[3])
    if len(sys.argv) == 4 and sys.argv[1] == "expert":
        return expert_table(sys.argv[2], sys.argv[3])
    if len(sys.argv) in (3, 4) and sys.argv[1] == "scales":
        return plot_scales(*sys.argv[2:])
    if len(sys.argv) in (4, 5) and sys.argv[1] == "ablations":
        return ablations_table(sys.argv[2], sys.argv[3], parse_reference(sys.argv[4]) if len(sys.argv) == 5 else None)
    if len(sys.argv) == 4 and sys.argv[1] == "car":
        return plot_car(sys.argv[2], sys.argv[3])
    if len(sys.argv) >= 6 and sys.argv[1] == "drive":
        return plot_drive(sys.argv[2], sys.argv[3], sys.argv[4], sys.argv[5:])
    if len(sys.argv) == 4 and sys.argv[1] == "map":
        return plot_map(sys.argv[2], sys.argv[3])
    if len(sys.argv) == 4 and sys.argv[1] == "nocrash":
        return nocrash_tables(sys.argv[2], sys.argv[3])
    if len(sys.argv) == 6 and sys.argv[1] == "scene":
        return plot_scene(*sys.argv[2:])
    if len(sys.argv) == 5 and sys.argv[1] == "scaling":
        return plot_scaling(*sys.argv[2:])
    if len(sys.argv) == 4 and sys.argv[1] == "visitation":
        return plot_visitation(sys.argv[2], sys.argv[3])
    usage = ("usage: plot.py RUN_DIR | SWEEP_DIR [--reference VALUE[:LABEL]] [--baseline VARIANT] [--out OUT_DIR] | values EVAL_CSV OUT_PNG | grid SWEEP_DIR NAME"
             " | visitation TRAJ_CSV OUT_PNG | map DIR NAME | car SWEEP_DIR OUT_DIR | scales ROOT [OUT_DIR] | ablations ROOT OUT_MD [VALUE[:LABEL]] | expert CSV OUT_MD | nocrash DIR OUT_DIR | scaling ROOT EXPERT_CSV OUT_DIR | scene MAP_DIR NAME BOXES_CSV OUT_PNG | drive MAP_DIR NAME OUT_PNG CSV:LABEL ...")
    args = sys.argv[1:]
    reference = baseline = None
    options = {}
    rest = []
    while args:
        a = args.pop(0)
        name, eq, value = a.partition("=")
        if name in ("--reference", "--baseline", "--out"):
            if not eq:
                if not args:
                    sys.exit(usage)
                value = args.pop(0)
            options[name] = value
        else:
            rest.append(a)
    if len(rest) != 1:
        sys.exit(usage)
    spec = options.get("--reference")
    baseline = options.get("--baseline")
    if spec is not None:
        reference = parse_reference(spec)
    d = rest[0]
    if os.path.exists(os.path.join(d, "metrics.csv")):
        if options:
            sys.exit("plot.py: --reference, --baseline and --out are for a sweep directory, and " + d + " is a run")
        plot_run(d)
    elif os.path.isdir(d):
        plot_sweep(d, reference, baseline, options.get("--out"))
    else:
        sys.exit(f"plot.py: {d} is neither a run nor a sweep directory")


if __name__ == "__main__":
    try:
        main()
    except OSError as e:  # a full or read-only disk, a file that went: named, no traceback
        sys.exit(f"plot.py: {e.filename or ''}: {e.strerror or e}")
