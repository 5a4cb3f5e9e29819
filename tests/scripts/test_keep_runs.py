"""scripts/keep_runs, which the sweep scripts use to put each run's small files beside a
results page: it copies config.toml, metrics.csv and summary.json of every run that has a
metrics.csv, leaves checkpoints and runs without metrics behind, and refuses a missing
run folder by name."""

import pathlib
import subprocess

ROOT = pathlib.Path(__file__).resolve().parents[2]
KEEP = ROOT / "scripts" / "keep_runs"


def make_run(folder, files):
    folder.mkdir(parents=True)
    for name in files:
        (folder / name).write_text(f"{name} of {folder.name}\n")


def test_small_files_of_runs_with_metrics_are_copied(tmp_path):
    runs, page = tmp_path / "runs", tmp_path / "page"
    make_run(runs / "mas1" / "seed1", ["config.toml", "metrics.csv", "summary.json", "checkpoint.bin"])
    make_run(runs / "mas1" / "seed2", ["config.toml", "metrics.csv"])  # stopped before its summary
    make_run(runs / "sacv1_reg" / "seed1", ["config.toml"])  # stopped before its first evaluation
    subprocess.run([KEEP, runs, page], check=True)
    kept = sorted(str(p.relative_to(page)) for p in page.rglob("*") if p.is_file())
    assert kept == [
        "runs/mas1/seed1/config.toml",
        "runs/mas1/seed1/metrics.csv",
        "runs/mas1/seed1/summary.json",
        "runs/mas1/seed2/config.toml",
        "runs/mas1/seed2/metrics.csv",
    ]
    assert (page / "runs/mas1/seed2/metrics.csv").read_text() == "metrics.csv of seed2\n"


def test_a_missing_run_folder_is_named(tmp_path):
    done = subprocess.run([KEEP, tmp_path / "nothing", tmp_path / "page"], capture_output=True, text=True)
    assert done.returncode == 2 and "nothing" in done.stderr
    assert not (tmp_path / "page").exists()
