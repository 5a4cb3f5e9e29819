"""bench/learner_goals.py: issue 23's goals computed from the benchmarks' medians, each against
its own target; lines the run lacks named, never dropped; Google Benchmark's JSON and
torch_update.py's lines read as they are printed; arguments that cannot run refused by name."""

import json
import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "bench"))
import learner_goals  # noqa: E402


def update(ms, peak_frac=0.5, round_trip=None, cores=2.0):
    line = {"ms_per_update": ms, "peak_frac": peak_frac, "GFLOPs": 100.0}
    if round_trip is not None:
        line.update(core_round_trip_ns=round_trip, cores_available=cores)
    return line


def name(env, precision, threads):
    return f"update/{env}/mas/{precision}/threads:{threads}/real_time"


def medians():
    """Figures on each side of every target: ToyHop misses its fp32 and bf16 goals, the car
    meets them; Reach's 2 threads miss, HalfCheetah's meet; the car is 1 % slower on 2 threads
    in bf16 (within the tolerance), ToyHop 3 % (not). Reach has no bf16 lines."""
    m = {
        name("toyhop", "fp32", 1): update(0.220, peak_frac=0.59),
        name("toyhop", "bf16", 1): update(0.125),  # 1.76x
        name("toyhop", "fp32", 2): update(0.227, round_trip=300),  # 0.97x
        name("car", "fp32", 1): update(0.740, peak_frac=0.70),
        name("car", "bf16", 1): update(0.400),  # 1.85x
        name("car", "fp32", 2): update(0.380, round_trip=300),  # faster than bf16's below
        name("car", "bf16", 2): update(0.404, round_trip=300),  # 0.99x
        name("reach", "fp32", 1): update(2.700, peak_frac=0.81),
        name("reach", "fp32", 2): update(1.510, round_trip=300),  # 1.79x
        name("halfcheetah", "fp32", 1): update(2.800, peak_frac=0.88),
        name("halfcheetah", "bf16", 1): update(1.500),
        # 2 threads at 1/4 of their peak: 0.8 ms at 400 GFLOP/s of a 1600 peak.
        name("halfcheetah", "bf16", 2): {"ms_per_update": 0.800, "peak_frac": 0.25,
                                         "GFLOPs": 400.0, "core_round_trip_ns": 90,
                                         "cores_available": 1.99},
    }
    # 1111.1 transitions and updates a second: 15 minutes for 1M.
    m[learner_goals.TRAINER] = {"ms_per_step": 0.9, "env_steps_per_s": 1e6 / 900,
                                "updates_per_s": 1e6 / 900}
    return m


def rows_by_goal(rows):
    return {goal: (figure, target, verdict) for goal, figure, target, verdict in rows}


def test_each_goal_is_held_against_its_own_target():
    rows = rows_by_goal(learner_goals.goals(medians(), "avx512_bf16",
                                            torch_ms={"car": 4.0, "halfcheetah": 8.8}))
    assert rows["fp32 peak_frac, 1 thread, toyhop (64 wide)"] == ("0.59", ">= 0.6", "not met")
    assert rows["fp32 peak_frac, 1 thread, car (128 wide)"][2] == "met"
    assert rows["fp32 peak_frac, 1 thread, reach (256 wide)"] == ("0.81", ">= 0.8", "met")
    assert rows["bf16 / fp32 (avx512_bf16), 1 thread, toyhop (64 wide)"][1:] == (">= 1.8x",
                                                                                 "not met")
    assert rows["bf16 / fp32 (avx512_bf16), 1 thread, car (128 wide)"][0].startswith("1.85x")
    assert rows["bf16 / fp32 (avx512_bf16), 1 thread, car (128 wide)"][2] == "met"
    assert rows["2 threads / 1, fp32, reach (256 wide)"][1:] == (">= 1.8x", "not met")
    assert rows["2 threads / 1, bf16, halfcheetah (256 wide)"][2] == "met"
    assert "round trip 90 ns" in rows["2 threads / 1, bf16, halfcheetah (256 wide)"][0]
    assert rows["2 threads / 1, bf16, car (128 wide)"][1:] == (">= 0.98x", "met")
    assert rows["2 threads / 1, fp32, toyhop (64 wide)"][2] == "not met"
    # 1M / 1111.1 a second = 15 min; the updates alone, 0.32 GFLOP each at 1600 GFLOP/s, 3.3 min.
    figure, target, verdict = rows["HalfCheetah 1M transitions, bf16, 2 threads"]
    assert figure.startswith("15.0 min") and "3.3 min" in figure
    assert (target, verdict) == ("<= 10 min", "not met")
    # vs_torch against the faster precision's 2-thread update: the car's is fp32's (0.380 ms).
    car = rows["vs_torch, faster precision on 2 threads, car (128 wide)"]
    assert car == ("10.5 (4.000 / 0.380 ms)", ">= 10", "met")
    assert rows["vs_torch, faster precision on 2 threads, halfcheetah (256 wide)"][2] == "met"
    # A goal whose lines the run lacks is named, not dropped; the sweep is named, unmeasured.
    assert rows["bf16 / fp32 (avx512_bf16), 1 thread, reach (256 wide)"] == (
        "-", ">= 1.8x", "not measured: update/reach/mas/bf16/threads:1")
    assert rows["vs_torch, faster precision on 2 threads, toyhop (64 wide)"][2] == (
        "not measured: torch update/toyhop/mas")
    assert rows["the car's Table II sweep in half its wall time"][2] == "see docs/perf.md"


def test_updates_per_transition_scale_the_halfcheetah_bound():
    m = medians()
    m[learner_goals.TRAINER]["updates_per_s"] = 2e6 / 900  # two updates a transition
    figure = rows_by_goal(learner_goals.goals(m, "avx512_bf16"))[
        "HalfCheetah 1M transitions, bf16, 2 threads"][0]
    assert figure.startswith("15.0 min") and "6.7 min" in figure


def test_two_threads_on_one_core_are_not_judged():
    m = medians()
    m[name("halfcheetah", "bf16", 2)]["cores_available"] = 1.0
    m[name("car", "bf16", 2)]["cores_available"] = 1.97
    del m[name("toyhop", "fp32", 2)]["cores_available"]
    rows = rows_by_goal(learner_goals.goals(m, "avx512_bf16", torch_ms={"halfcheetah": 8.8}))
    for goal in ("2 threads / 1, bf16, halfcheetah (256 wide)",
                 "HalfCheetah 1M transitions, bf16, 2 threads",
                 "vs_torch, faster precision on 2 threads, halfcheetah (256 wide)"):
        assert rows[goal][2] == "not judged: cores_available 1.00", goal
    assert "cores_available 1.97" in rows["2 threads / 1, bf16, car (128 wide)"][0]
    assert rows["2 threads / 1, bf16, car (128 wide)"][2] == "met"
    assert rows["2 threads / 1, fp32, toyhop (64 wide)"][2] == "not judged: no cores_available"


def test_amx_holds_bf16_to_three_times_fp32():
    rows = rows_by_goal(learner_goals.goals(medians(), "amx"))
    assert rows["bf16 / fp32 (amx), 1 thread, car (128 wide)"][1:] == (">= 3.0x", "not met")
    assert not any(goal.startswith("vs_torch") for goal in rows)


def test_a_run_without_the_trainer_line_names_it():
    m = medians()
    del m[learner_goals.TRAINER]
    rows = rows_by_goal(learner_goals.goals(m, "avx512_bf16"))
    assert rows["HalfCheetah 1M transitions, bf16, 2 threads"][2] == (
        "not measured: trainer/halfcheetah/bf16/threads:2")


def test_medians_take_each_counter_over_the_rounds_that_have_it():
    rounds = [{"a": {"ms_per_update": x, "run_name": "a", "threads": 1, "ok": True}}
              for x in (3.0, 1.0, 2.0)]
    rounds[0]["b"] = {"ms_per_update": 5.0}  # skipped in the later rounds
    assert learner_goals.medians(rounds) == {"a": {"ms_per_update": 2.0, "threads": 1},
                                             "b": {"ms_per_update": 5.0}}


def test_benchmark_json_is_read_without_the_skipped_lines(monkeypatch):
    printed = json.dumps({"context": {}, "benchmarks": [
        {"name": "update/car/mas/bf16/threads:1/real_time", "ms_per_update": 0.4},
        {"name": "update/car/mas/bf16/threads:2/real_time", "error_occurred": True,
         "error_message": "bf16 is not available on this build or CPU"}]})
    monkeypatch.setattr(learner_goals.subprocess, "run",
                        lambda *a, **k: subprocess.CompletedProcess(a, 0, printed, ""))
    assert list(learner_goals.run_bench("bench", "^update/", 1.0)) == [
        "update/car/mas/bf16/threads:1/real_time"]


@pytest.mark.parametrize("stdout", ["", "{}"])
def test_a_run_that_prints_no_benchmarks_is_refused_with_its_filter(stdout, monkeypatch):
    monkeypatch.setattr(learner_goals.subprocess, "run",
                        lambda *a, **k: subprocess.CompletedProcess(a, 0, stdout, ""))
    with pytest.raises(SystemExit) as exit_:
        learner_goals.run_bench("bench", "^nothing$", 1.0)
    assert "^nothing$" in str(exit_.value)


def test_torch_updates_are_read_from_the_mas_lines():
    text = ("torch 1.13.0a0, 1 thread(s), BLAS: libopenblas.so\n"
            "torch update/toyhop/mas: 2.104 ms\ntorch update/toyhop/sacv1: 2.269 ms\n"
            "torch update/halfcheetah/mas: 9.299 ms\n")
    assert learner_goals.parse_torch_updates(text) == {"toyhop": 2.104, "halfcheetah": 9.299}


@pytest.mark.parametrize("argv, named", [
    (["--rounds", "0"], "--rounds"),
    (["--bench", "/nonexistent/bench"], "/nonexistent/bench"),
])
def test_arguments_that_cannot_run_are_refused_by_name(argv, named, monkeypatch):
    monkeypatch.setattr(sys, "argv", ["learner_goals.py", *argv])
    with pytest.raises(SystemExit) as exit_:
        learner_goals.main()
    assert named in str(exit_.value)
