"""scripts/plot.py's statistics and tables, and scripts/check_results, on small run folders
made here. ctest runs them with Debian's python3 (matplotlib, scipy)."""

import importlib.util
import math
import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
spec = importlib.util.spec_from_file_location("plot", ROOT / "scripts" / "plot.py")
plot = importlib.util.module_from_spec(spec)
spec.loader.exec_module(plot)

HEADER = ("env_steps,wall_s,alpha_eval,regular_return,stochastic_return,entropic_value,critic_loss,actor_loss,"
          "alpha_loss,train_alpha,minibatch_alpha,entropy,q,updates,env_steps_per_s,updates_per_s,faults,"
          "success_rate,stochastic_success_rate")


def write_run(path, returns, stochastic=None, entropy=None, env="reach", offset=0.0, total=None, summary=True):
    """A run folder: one SAC evaluation row per entry of returns, every 1000 steps."""
    path.mkdir(parents=True)
    lines = [HEADER]
    for k, r in enumerate(returns):
        s = stochastic[k] if stochastic else r - 1
        h = entropy[k] if entropy else 0.0
        lines.append(f"{1000 * (k + 1)},1.0,0.5,{r},{s},-1,0,0,0,0.5,0.5,{h},0,{k},1,1,0,1,0.5")
    (path / "metrics.csv").write_text("\n".join(lines) + "\n")
    (path / "config.toml").write_text(
        f'[run]\nenv = "{env}"\ntotal_steps = {total or 1000 * len(returns)}\n[sac]\ntarget_entropy_offset = {offset}\n')
    if summary:
        (path / "summary.json").write_text("{}\n")


def test_mean_and_sample_std_divide_by_n_minus_1():
    assert plot.mean_std([1.0, 2.0, 3.0, 4.0]) == (2.5, pytest.approx(math.sqrt(5.0 / 3.0)))
    assert plot.mean_std([7.0]) == (7.0, 0.0)
    m, sd = plot.mean_std([math.nan])
    assert math.isnan(m) and math.isnan(sd)
    assert plot.mean_std([1.0, math.nan, 3.0]) == (2.0, pytest.approx(math.sqrt(2.0)))


def test_a_statistic_says_how_many_seeds_it_stands_on():
    assert plot.fmt_stat([1.0, 3.0]) == "2.00 +- 1.41"
    assert plot.fmt_stat([2.0]) == "2.00"
    assert plot.fmt_stat([1.0, math.nan, 3.0]) == "2.00 +- 1.41 (2 of 3)"
    assert plot.fmt_stat([math.nan, math.nan]) == "-"


def test_welch_matches_its_formula_and_mann_whitney_its_exact_value():
    a, b = [1.0, 2.0, 3.0, 4.0], [2.0, 4.0, 6.0, 8.0, 10.0]
    ma, va = sum(a) / 4, sum((x - 2.5) ** 2 for x in a) / 3
    mb, vb = sum(b) / 5, sum((x - 6.0) ** 2 for x in b) / 4
    t = (ma - mb) / math.sqrt(va / 4 + vb / 5)
    dof = (va / 4 + vb / 5) ** 2 / ((va / 4) ** 2 / 3 + (vb / 5) ** 2 / 4)
    from scipy import stats
    assert plot.welch_p(a, b) == pytest.approx(2 * stats.t.sf(abs(t), dof), rel=1e-12)
    # Every value of one sample below every value of the other: U = 0, p = 2 / C(6, 3).
    assert plot.mann_whitney_p([1.0, 2.0, 3.0], [4.0, 5.0, 6.0]) == pytest.approx(0.1)
    assert math.isnan(plot.welch_p([1.0], [2.0, 3.0]))
    assert math.isnan(plot.mann_whitney_p([1.0, 2.0], [3.0]))
    assert math.isnan(plot.welch_p([1.0, 1.0], [2.0, 2.0]))
    assert plot.fmt_p(math.nan) == "-" and plot.fmt_p(1e-9) == "< 1e-4" and plot.fmt_p(0.0123) == "0.012"


def test_final_table_has_both_policies_the_best_evaluation_and_p_values(tmp_path):
    for seed, (last, best) in enumerate([(-1.0, -0.5), (-2.0, -1.0), (-1.5, -1.5)], start=1):
        write_run(tmp_path / "mas1" / f"seed{seed}", [-3.0, best, last])
        write_run(tmp_path / "sacv1_reg" / f"seed{seed}", [-3.0, -0.2, -0.1 * seed])
    runs = {v: [plot.read_metrics(tmp_path / v / f"seed{k}" / "metrics.csv") for k in (1, 2, 3)]
            for v in ("mas1", "sacv1_reg")}
    plot.write_final(str(tmp_path), runs, has_success=True)
    table = (tmp_path / "final.md").read_text()
    assert "p vs sacv1_reg (Welch)" in table
    mas = next(line for line in table.splitlines() if line.startswith("| mas1 "))
    cells = [c.strip() for c in mas.strip("|").split("|")]
    assert cells[:6] == ["mas1", "3", "3000", "-1.500 +- 0.500", "-1.000 +- 0.500", "-2.500 +- 0.500"]
    assert cells[6:8] == ["1.00 +- 0.00", "0.50 +- 0.00"]
    assert cells[8] == plot.fmt_p(plot.welch_p([-1.0, -2.0, -1.5], [-0.1, -0.2, -0.3]))
    sac = next(line for line in table.splitlines() if line.startswith("| sacv1_reg "))
    assert sac.rstrip().endswith("| - | - |")
    with pytest.raises(SystemExit):
        plot.write_final(str(tmp_path), runs, has_success=True, baseline="sacv1_high")


def test_with_a_reference_the_final_table_counts_the_seeds_within_one_percent_of_it(tmp_path):
    # Deterministic last returns 3.85, 3.82 (within 1 % of 3.85, i.e. >= 3.8115) and 3.70;
    # stochastic ones 1 lower, none near; written to another folder than the runs'.
    for seed, last in enumerate([3.85, 3.82, 3.70], start=1):
        write_run(tmp_path / "runs" / "mas5" / f"seed{seed}", [0.0, last])
    plot.plot_sweep(str(tmp_path / "runs"), reference=(3.85, "optimum"), out_dir=str(tmp_path / "page"))
    assert not (tmp_path / "runs" / "final.md").exists()
    table = (tmp_path / "page" / "final.md").read_text()
    assert "within 1 % of optimum, deterministic" in table
    mas = next(line for line in table.splitlines() if line.startswith("| mas5 "))
    cells = [c.strip() for c in mas.strip("|").split("|")]
    assert cells[6:8] == ["2 of 3", "0 of 3"]
    assert (tmp_path / "page" / "learning_curves.png").exists()


def test_entropy_target_binding_and_settling_are_read_off_the_curves():
    steps = [1000, 2000, 3000, 4000, 5000]
    assert plot.binds_at(steps, [2.0, 0.0, -2.9, -3.1, -3.0], -3.0) == 3000
    assert math.isnan(plot.binds_at(steps, [2.0, 1.0, 0.0, -1.0, -2.0], -3.0))
    assert plot.settles_at(steps, [0.0, 5.0, 9.5, 10.0, 10.0]) == 3000


def test_scales_table_lists_each_scale_with_its_target(tmp_path):
    for scale, h in (("0.1", -3.0), ("10", 1.0)):
        for seed in (1, 2):
            write_run(tmp_path / f"scale_{scale}" / "sacv1_reg" / f"seed{seed}", [-5.0, -1.0, -0.5],
                      entropy=[2.0, h, h])
    plot.plot_scales(str(tmp_path), str(tmp_path / "out"))
    rows = [line for line in (tmp_path / "out" / "scales.md").read_text().splitlines() if line.startswith("| sacv1")]
    assert [r.split("|")[2].strip() for r in rows] == ["0.1", "10"]
    assert "| -3 | 2000 (2 of 2) |" in rows[0]
    assert "| -3 | never (0 of 2) |" in rows[1]


def test_ablations_table_tests_every_setting_against_the_variants_default(tmp_path):
    finals = {"default": [3.85, 3.0, 3.84], "input_linear": [3.85, 3.85, 3.849]}
    for setting, values in finals.items():
        for seed, last in enumerate(values, start=1):
            write_run(tmp_path / "grid" / setting / "mas1" / f"seed{seed}", [0.0, last])
    write_run(tmp_path / "grid" / "alpha_lr" / "sacv1_reg" / "seed1", [0.0, 2.0])
    out = tmp_path / "table.md"
    plot.ablations_table(str(tmp_path / "grid"), str(out), reference=(3.85, "optimum"))
    rows = [[c.strip() for c in line.strip("|").split("|")] for line in out.read_text().splitlines()
            if line.startswith("| ") and not line.startswith("| setting")]
    assert [r[:3] for r in rows] == [["default", "mas1", "3"], ["input_linear", "mas1", "3"], ["alpha_lr", "sacv1_reg", "1"]]
    assert rows[0][3:6] == [plot.fmt_stat(finals["default"], 3), "3.000", "3.850"]
    assert rows[0][7:] == ["2 of 3", "0 of 3", "1.00 +- 0.00", "0.50 +- 0.00", "-", "-"]
    assert rows[1][11] == plot.fmt_p(plot.welch_p(finals["input_linear"], finals["default"]))
    assert rows[1][12] == plot.fmt_p(plot.mann_whitney_p(finals["input_linear"], finals["default"]))
    assert rows[2][11:] == ["-", "-"]  # no default setting of sacv1_reg to test against


def test_a_committed_run_without_summary_counts_when_it_reached_its_total_steps(tmp_path):
    write_run(tmp_path / "v" / "seed1", [1.0, 2.0], summary=False)
    write_run(tmp_path / "v" / "seed2", [1.0, 2.0], summary=False, total=5000)
    runs = plot.sweep_runs(str(tmp_path))
    assert [pathlib.Path(d).name for d, _ in runs["v"]] == ["seed1"]


def check_results(results, *args):
    return subprocess.run([sys.executable, str(ROOT / "scripts" / "check_results"), "--results", str(results),
                           "--tables-only", *args], capture_output=True, text=True)


def test_check_results_fails_on_a_table_its_runs_do_not_give_or_a_page_that_does_not_show_it(tmp_path):
    for seed in (1, 2):
        write_run(tmp_path / "grid" / "scale_1" / "sacv1_reg" / f"seed{seed}", [-5.0, -1.0, -0.5 * seed],
                  entropy=[2.0, -3.0, -3.0])
    plot.plot_scales(str(tmp_path / "grid"))
    table = (tmp_path / "grid" / "scales.md").read_text()
    (tmp_path / "page.md").write_text("# A page\n\nRuns of commit abc1234.\n\n" + table)
    (tmp_path / "checks.toml").write_text(
        '[[page]]\npage = "page.md"\ncommit = "abc1234"\n'
        '[[page.table]]\nmake = ["scales", "grid", "{out}"]\ndir = "grid"\nfiles = ["scales.md"]\n')
    done = check_results(tmp_path)
    assert done.returncode == 0, done.stderr
    assert "0 problems" in done.stdout

    (tmp_path / "page.md").write_text("# A page\n\nRuns of commit abc1234.\n\n" + table.replace("-0.750", "-0.700"))
    done = check_results(tmp_path)
    assert done.returncode == 1 and "does not show" in done.stderr

    (tmp_path / "page.md").write_text("# A page\n\n" + table)
    done = check_results(tmp_path)
    assert done.returncode == 1 and "does not name the commit" in done.stderr

    (tmp_path / "page.md").write_text("# A page\n\nRuns of commit abc1234.\n\n" + table)
    write_run(tmp_path / "grid" / "scale_1" / "sacv1_reg" / "seed3", [-5.0, -1.0, -9.0], entropy=[2.0, -3.0, -3.0])
    done = check_results(tmp_path)
    assert done.returncode == 1 and "differs from what its runs give" in done.stderr
    assert check_results(tmp_path, "nopage.md").returncode != 0


def run_plot(*args, **kwargs):
    return subprocess.run([sys.executable, str(ROOT / "scripts" / "plot.py"), *map(str, args)], capture_output=True, text=True, **kwargs)


def test_a_run_without_evaluations_is_refused_with_a_message_not_an_empty_figure(tmp_path):
    write_run(tmp_path / "run", [])
    out = run_plot(tmp_path / "run")
    assert out.returncode == 1
    assert "has no evaluation yet" in out.stderr and "Traceback" not in out.stderr
    assert not (tmp_path / "run" / "learning_curve.png").exists()


def test_a_figure_the_disk_cannot_take_is_named_and_leaves_no_partial_file(tmp_path):
    """A write that fails part-way (RLIMIT_FSIZE, as a full disk) exits 1 naming the file,
    without a traceback, and leaves neither a cut PNG nor a temporary file; an earlier figure
    stays as it was."""
    import resource
    import signal

    write_run(tmp_path / "run", [-1.0, -0.5, -0.2])
    assert run_plot(tmp_path / "run").returncode == 0
    figure = tmp_path / "run" / "learning_curve.png"
    before = figure.read_bytes()

    def small_files():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (2000, 2000))

    out = run_plot(tmp_path / "run", preexec_fn=small_files)
    assert out.returncode == 1 and "Traceback" not in out.stderr
    assert "learning_curve.png" in out.stderr and "File too large" in out.stderr
    assert figure.read_bytes() == before
    assert sorted(p.name for p in (tmp_path / "run").iterdir()) == ["config.toml", "learning_curve.png", "metrics.csv", "summary.json"]


def test_scaling_settings_parse_and_refuse_other_names():
    assert plot.scaling_setting("n1024_b8192_rr1-128") == (1024, 8192, 1 / 128)
    assert plot.scaling_setting("n16_b256_rr1") == (16, 256, 1.0)
    assert plot.scaling_ratio_text(1 / 64) == "1/64" and plot.scaling_ratio_text(1.0) == "1"
    with pytest.raises(SystemExit, match="n1024_b256"):
        plot.scaling_setting("n1024_b256")


def test_scaling_targets_count_the_first_evaluation_meeting_every_test():
    curve = [dict(env_steps=1000, success_rate=0.96, avg_speed=9.0),
             dict(env_steps=2000, success_rate=0.90, avg_speed=9.6),
             dict(env_steps=3000, success_rate=0.96, avg_speed=9.5)]
    assert plot.first_reaching(curve, [("success_rate", 0.95)])["env_steps"] == 1000
    # The expert's speed counts only with the success target met too.
    assert plot.first_reaching(curve, [("avg_speed", 9.47), ("success_rate", 0.95)])["env_steps"] == 3000
    assert plot.first_reaching(curve, [("avg_speed", 10.0)]) is None
    # Training seconds add the stages of every evaluation so far.
    rows = [dict(env_steps=1000.0 * k, alpha_eval=0.5, act_s=0.5, env_s=0.25, replay_s=0.25, update_s=1.0)
            for k in (1, 2)]
    assert [r["train_s"] for r in plot.scaling_curve(rows)] == [2.0, 4.0]


def test_difference_of_gains_is_welch_with_satterthwaite_degrees_of_freedom():
    from scipy import stats
    a0, a1, b0, b1 = [1.0, 2.0, 3.0], [2.0, 4.0, 5.0], [1.0, 1.5, 2.5], [1.0, 2.0, 2.2]
    v = [plot.mean_std(g)[1] ** 2 / 3 for g in (a0, a1, b0, b1)]
    gain = (sum(a1) - sum(a0)) / 3 - (sum(b1) - sum(b0)) / 3
    t = gain / math.sqrt(sum(v))
    df = sum(v) ** 2 / sum(x * x / 2 for x in v)
    assert plot.difference_of_gains_p(a0, a1, b0, b1) == pytest.approx(2 * stats.t.sf(abs(t), df))
    # Equal gains: nothing to tell apart.
    assert plot.difference_of_gains_p(a0, a1, a0, a1) == pytest.approx(1.0)
    assert math.isnan(plot.difference_of_gains_p([1.0], a1, b0, b1))
