"""bench/learner_goals.py: issue 23's goals computed from the benchmarks' medians, each against
its own target, and its arguments refused by name when they cannot run."""

import pathlib
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "bench"))
import learner_goals  # noqa: E402


def update(ms, peak_frac=0.5, round_trip=None):
    line = {"ms_per_update": ms, "peak_frac": peak_frac, "GFLOPs": 100.0}
    if round_trip is not None:
        line["core_round_trip_ns"] = round_trip
    return line


def medians():
    """Figures on each side of every target: ToyHop misses its fp32 and bf16 goals, the car
    meets them; Reach's 2 threads miss, HalfCheetah's meet; the car is 1 % slower on 2 threads
    (within the tolerance), ToyHop 3 % (not)."""
    m = {}

    def put(env, precision, threads, line):
        m[f"update/{env}/mas/{precision}/threads:{threads}/real_time"] = line

    put("toyhop", "fp32", 1, update(0.220, peak_frac=0.59))
    put("toyhop", "bf16", 1, update(0.125))  # 1.76x
    put("toyhop", "fp32", 2, update(0.227, round_trip=300))  # 0.97x
    put("car", "fp32", 1, update(0.740, peak_frac=0.70))
    put("car", "bf16", 1, update(0.400))  # 1.85x
    put("car", "bf16", 2, update(0.404, round_trip=300))  # 0.99x
    put("reach", "fp32", 1, update(2.700, peak_frac=0.81))
    put("reach", "fp32", 2, update(1.510, round_trip=300))  # 1.79x
    put("halfcheetah", "fp32", 1, update(2.800, peak_frac=0.88))
    put("halfcheetah", "bf16", 1, update(1.500))
    # 2 threads at 1/4 of their peak: 0.8 ms at 400 GFLOP/s of a 1600 peak.
    put("halfcheetah", "bf16", 2, {"ms_per_update": 0.800, "peak_frac": 0.25, "GFLOPs": 400.0,
                                   "core_round_trip_ns": 90})
    m[learner_goals.TRAINER] = {"ms_per_step": 0.9}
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
    # 0.9 ms a step x 1M = 15 min; the update alone, 0.32 GFLOP at 1600 GFLOP/s, 3.3 min.
    figure, target, verdict = rows["HalfCheetah 1M transitions, bf16, 2 threads"]
    assert figure.startswith("15.0 min") and "3.3 min" in figure
    assert (target, verdict) == ("<= 10 min", "not met")
    # vs_torch against the fastest precision's 2-thread update: the car's is bf16's.
    assert rows["vs_torch, fastest precision on 2 threads, car (128 wide)"][0].startswith("9.9 ")
    assert rows["vs_torch, fastest precision on 2 threads, car (128 wide)"][2] == "not met"
    assert rows["vs_torch, fastest precision on 2 threads, halfcheetah (256 wide)"][2] == "met"
    # Shapes without a line (Reach has no bf16 here) have no row; the sweep is named, unmeasured.
    assert "bf16 / fp32 (avx512_bf16), 1 thread, reach (256 wide)" not in rows
    assert rows["the car's Table II sweep in half its wall time"][2] == "see docs/perf.md"


def test_two_threads_on_one_core_are_not_judged():
    m = medians()
    m["update/halfcheetah/mas/bf16/threads:2/real_time"]["cores_available"] = 1.0
    m["update/car/mas/bf16/threads:2/real_time"]["cores_available"] = 1.97
    rows = rows_by_goal(learner_goals.goals(m, "avx512_bf16", torch_ms={"halfcheetah": 8.8}))
    for goal in ("2 threads / 1, bf16, halfcheetah (256 wide)",
                 "HalfCheetah 1M transitions, bf16, 2 threads",
                 "vs_torch, fastest precision on 2 threads, halfcheetah (256 wide)"):
        assert rows[goal][2] == "not judged: cores_available 1.00", goal
    assert "cores_available 1.97" in rows["2 threads / 1, bf16, car (128 wide)"][0]
    assert rows["2 threads / 1, bf16, car (128 wide)"][2] == "met"


def test_amx_holds_bf16_to_three_times_fp32():
    rows = rows_by_goal(learner_goals.goals(medians(), "amx"))
    assert rows["bf16 / fp32 (amx), 1 thread, car (128 wide)"][1:] == (">= 3.0x", "not met")
    assert not any(goal.startswith("vs_torch") for goal in rows)


def test_medians_take_each_counter_over_the_rounds():
    rounds = [{"a": {"ms_per_update": x, "run_name": "a", "threads": 1}} for x in (3.0, 1.0, 2.0)]
    assert learner_goals.medians(rounds) == {"a": {"ms_per_update": 2.0, "threads": 1}}


@pytest.mark.parametrize("argv, named", [
    (["--rounds", "0"], "--rounds"),
    (["--bench", "/nonexistent/bench"], "/nonexistent/bench"),
])
def test_arguments_that_cannot_run_are_refused_by_name(argv, named, monkeypatch):
    monkeypatch.setattr(sys, "argv", ["learner_goals.py", *argv])
    with pytest.raises(SystemExit) as exit_:
        learner_goals.main()
    assert named in str(exit_.value)
