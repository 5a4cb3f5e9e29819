"""bench/perf_classes.py: an update's perf samples summed by kind of work and scaled to the
update's time, the peak loop left out, and its arguments refused when malformed."""

import pathlib
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "bench"))
import perf_classes  # noqa: E402

SHARES = {
    "fp32.data": [
        (40.0, "mas::nn::(anonymous namespace)::gemm_blocks<(mas::nn::Act)1, (mas::nn::Store)0>"),
        (10.0, "mas::nn::transpose"),
        (20.0, "tbb::detail::d1::dynamic_grainsize_mode<...>::work_balance<...>"),  # the peak loop
        (15.0, "mas::nn::adam_step(mas::nn::AdamConfig const&, ...)::{lambda}"),
        (10.0, "mas::SacLearner::actor_stage"),
        (5.0, "mas::SacLearner::update(mas::ReplayBuffer const&, unsigned int)"),
    ],
    "bf16.data": [
        (40.0, "mas::nn::(anonymous namespace)::thin_delta_rows<(mas::nn::Act)1, 1, true, false>"),
        (10.0, "mas::nn::blocking::for_each_block<6, 4, mas::nn::(anonymous namespace)::avx512_blocks"
               "<(mas::nn::Act)1, (mas::nn::Store)0>(unsigned long, unsigned long)::{lambda(int)#1}>"),
        (15.0, "mas::simd::parallel_chunks<mas::nn::SquashedGaussian::sample(mas::simd::View2D<float"
               " const>, unsigned long)::{lambda(unsigned long)#1}>(unsigned long)"),
        (10.0, "mas::simd::fill_normal"),
        (25.0, "mas::ReplayBuffer::sample"),
    ],
}


def test_each_class_is_its_share_of_the_update_times_its_time(monkeypatch, capsys):
    monkeypatch.setattr(perf_classes, "symbol_shares", lambda record: SHARES[record])
    monkeypatch.setattr(sys, "argv", ["perf_classes.py", "a=fp32.data:80", "b=bf16.data:10"])
    perf_classes.main()
    rows = {line.split(" | ")[0].lstrip("| "): line.rstrip(" |").split(" | ")[1:]
            for line in capsys.readouterr().out.splitlines()[2:]}
    # fp32: 80 samples outside the peak loop, 80 us: 1 us a sample. A function that takes a
    # ReplayBuffer is the learner's, not the gather.
    assert rows["products"] == ["40.0", "5.0"]
    assert rows["transposes, packing, activation passes"] == ["10.0", "0.0"]
    assert rows["Adam and Polyak"] == ["15.0", "0.0"]
    assert rows["learner and the rest"] == ["15.0", "0.0"]
    assert rows["Gaussian and RNG"] == ["0.0", "2.5"]
    assert rows["replay gather"] == ["0.0", "2.5"]


@pytest.mark.parametrize("arg", ["fp32.data:80", "a=fp32.data", "a=fp32.data:fast", "=x:1", "a=:1"])
def test_a_malformed_argument_is_refused_by_name(arg, monkeypatch, capsys):
    monkeypatch.setattr(sys, "argv", ["perf_classes.py", arg])
    with pytest.raises(SystemExit) as exit_:
        perf_classes.main()
    assert arg in str(exit_.value)
