#!/usr/bin/python3
"""The learner's peer: one SAC / MAS update in eager PyTorch at the shapes bench_mas_core
measures, and vs_torch = PyTorch's time per update / this project's, both measured here in
one run.

    bench/torch_update.py [--bench build/release/bench/bench_mas_core] [--threads 1]
                          [--rounds 5] [--seconds 1.0]

The update is what a user's first PyTorch SAC would do, CleanRL's way: an actor (Linear /
ReLU, mean and log-std heads, tanh-squashed Gaussian), two critics and their targets as
separate modules, one Adam per network group, batch 256; the target (actor on s', twin target
minimum), the critic loss and step, the actor loss and step (twin minimum at the
reparameterised action), SACV1's temperature loss and step, Polyak averaging of the
targets. MAS conditions every network on log(alpha + 0.01) with one alpha per minibatch from
Unif(0, 2). The critics' weights take no gradient from the actor's loss, and each update
draws its minibatch from a buffer, as the C++ learner does. Each shape's time is the median
round of --rounds (each of at least --seconds) on --threads PyTorch threads (1: eager
PyTorch as a first try runs on a sweep's core).

With --bench, the binary's update/<env>/<algo>/<precision>/threads:N benchmarks run too
(JSON), and every line gets vs_torch against PyTorch's time for the same shape and algorithm
on --threads threads in fp32, whatever the line's own precision and threads (issue 23's goal
compares the fastest precision on 2 threads with PyTorch on 1); the fp32 lines on as many
threads as PyTorch had are the like-for-like ratio. 2-thread lines also show cores_available and
core_round_trip_ns, what the machine lent the two threads during that benchmark, and
one_thread_share, the share of its updates the learner chose to run on one thread
(bench/support/measure.hpp). Prints which BLAS PyTorch's products ran on (Debian's torch takes the system's
libblas.so.3: OpenBLAS where libopenblas0-pthread is installed, scripts/install-deps, else
the reference BLAS).
"""
import argparse
import json
import math
import os
import subprocess
import sys
import time


def _threads_arg(argv):
    for k, a in enumerate(argv):
        if a == "--threads" and k + 1 < len(argv):
            return argv[k + 1]
        if a.startswith("--threads="):
            return a.split("=", 1)[1]
    return "1"


# OpenBLAS and OpenMP start a thread per core of their own, whatever torch.set_num_threads
# says (on a busy machine that made a ToyHop update 40x slower): both get --threads before
# torch loads them.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):
    os.environ[_var] = _threads_arg(sys.argv)

import torch  # noqa: E402
import torch.nn as nn  # noqa: E402

SHAPES = {"toyhop": (2, 2, [64, 64]), "car": (5, 2, [128, 128]), "reach": (9, 3, [256, 256]),
          "halfcheetah": (17, 6, [256, 256])}
BATCH = 256


def mlp(inp, hidden, out):
    layers, prev = [], inp
    for h in hidden:
        layers += [nn.Linear(prev, h), nn.ReLU()]
        prev = h
    return nn.Sequential(*layers, nn.Linear(prev, out))


class Learner:
    def __init__(self, obs, act, hidden, algo):
        self.mas = algo == "mas"
        cond = 1 if self.mas else 0
        self.act = act
        self.actor = mlp(obs + cond, hidden, 2 * act)
        self.q = nn.ModuleList([mlp(obs + act + cond, hidden, 1) for _ in range(2)])
        self.q_target = nn.ModuleList([mlp(obs + act + cond, hidden, 1) for _ in range(2)])
        self.q_target.load_state_dict(self.q.state_dict())
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=3e-4)
        self.q_opt = torch.optim.Adam(self.q.parameters(), lr=3e-4)
        self.log_alpha = torch.zeros(1, requires_grad=True)
        self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=3e-4)
        self.target_entropy = -float(act)

    def sample(self, x):
        mean, log_std = self.actor(x).chunk(2, dim=-1)
        log_std = log_std.clamp(-20, 2)
        std = log_std.exp()
        u = mean + std * torch.randn_like(mean)
        a = torch.tanh(u)
        logp = (-0.5 * ((u - mean) / std) ** 2 - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)
        logp = logp - (2 * (math.log(2) - u - nn.functional.softplus(-2 * u))).sum(-1)
        return a, logp

    def update(self, s, a, r, s2, d):
        if self.mas:
            alpha = float(torch.empty(1).uniform_(0, 2))
            feat = torch.full((s.shape[0], 1), math.log(alpha + 0.01))
            s, s2 = torch.cat([s, feat], 1), torch.cat([s2, feat], 1)
            cond = [feat]
        else:
            alpha = float(self.log_alpha.exp())
            cond = []
        with torch.no_grad():
            a2, logp2 = self.sample(s2)
            x2 = torch.cat([s2[:, :s2.shape[1] - len(cond)], a2] + cond, 1)
            q_next = torch.min(self.q_target[0](x2), self.q_target[1](x2)).squeeze(-1) - alpha * logp2
            y = r + 0.99 * (1 - d) * q_next
        x = torch.cat([s[:, :s.shape[1] - len(cond)], a] + cond, 1)
        q_loss = 0.5 * sum(((qk(x).squeeze(-1) - y) ** 2).mean() for qk in self.q)
        self.q_opt.zero_grad()
        q_loss.backward()
        self.q_opt.step()
        a_pi, logp = self.sample(s)
        x_pi = torch.cat([s[:, :s.shape[1] - len(cond)], a_pi] + cond, 1)
        # The critics' weights get no gradient from the actor's loss (the C++ learner
        # back-propagates it to the action only).
        self.q.requires_grad_(False)
        q_pi = torch.min(self.q[0](x_pi), self.q[1](x_pi)).squeeze(-1)
        actor_loss = (alpha * logp - q_pi).mean()
        self.actor_opt.zero_grad()
        actor_loss.backward()
        self.actor_opt.step()
        self.q.requires_grad_(True)
        if not self.mas:
            alpha_loss = -(self.log_alpha * (logp.detach() + self.target_entropy)).mean()
            self.alpha_opt.zero_grad()
            alpha_loss.backward()
            self.alpha_opt.step()
        with torch.no_grad():
            for p, pt in zip(self.q.parameters(), self.q_target.parameters()):
                pt.mul_(0.995).add_(0.005 * p)


def time_update(env, algo, rounds, seconds):
    """Median over rounds of ms per update (bench_mas_core reports medians too), each update
    on a minibatch drawn from a replay buffer of 4096 transitions, as the C++ one is."""
    obs, act, hidden = SHAPES[env]
    torch.manual_seed(1)
    learner = Learner(obs, act, hidden, algo)
    n_buf = 4096
    buf = (torch.randn(n_buf, obs), torch.rand(n_buf, act) * 2 - 1, torch.randn(n_buf), torch.randn(n_buf, obs),
           torch.zeros(n_buf))

    def update():
        i = torch.randint(0, n_buf, (BATCH,))
        learner.update(*(x[i] for x in buf))

    for _ in range(10):
        update()
    times = []
    for _ in range(rounds):
        n, start = 0, time.perf_counter()
        while time.perf_counter() - start < seconds:
            update()
            n += 1
        times.append((time.perf_counter() - start) / n)
    return sorted(times)[len(times) // 2] * 1e3


def blas_libraries():
    a = torch.randn(64, 64)
    (a @ a).sum()
    with open("/proc/self/maps") as f:
        return sorted({line.split()[-1] for line in f if "blas" in line or "mkl" in line})


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bench", help="bench_mas_core to run beside it for vs_torch")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--seconds", type=float, default=1.0)
    parser.add_argument("--envs", default=",".join(SHAPES))
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    envs = args.envs.split(",")
    print(f"torch {torch.__version__}, {args.threads} thread(s), BLAS: {', '.join(blas_libraries()) or 'none found'}")
    torch_ms = {}
    for env in envs:
        for algo in ("mas", "sacv1"):
            torch_ms[(env, algo)] = time_update(env, algo, args.rounds, args.seconds)
            print(f"torch update/{env}/{algo}: {torch_ms[(env, algo)]:.3f} ms")
    if not args.bench:
        return 0
    # batch 256 on 1 and 2 threads: not the larger batches or the staged updates
    pattern = "^update/(" + "|".join(envs) + ")/[a-z0-9]+/(fp32|bf16)/threads:"
    done = subprocess.run([args.bench, f"--benchmark_filter={pattern}", "--benchmark_format=json",
                           "--benchmark_min_time=0.5", "--benchmark_repetitions=3",
                           "--benchmark_report_aggregates_only=true"],
                          capture_output=True, text=True, check=True)
    print(f"{'benchmark':<42} {'ms':>8} {'peak_frac':>9} {'torch ms':>9} {'vs_torch':>8} "
          f"{'cores_available':>15} {'core_round_trip_ns':>18} {'one_thread_share':>16}")
    for b in json.loads(done.stdout)["benchmarks"]:
        if b.get("aggregate_name") != "median":
            continue
        name = b["run_name"]
        _, env, algo, _rest = name.split("/", 3)
        ms = b["ms_per_update"]
        peer = torch_ms[(env, algo)]
        cores = (f"{b['cores_available']:15.2f} {b['core_round_trip_ns']:18.0f}"
                 f" {b.get('one_thread_share', float('nan')):16.2f}"
                 if "cores_available" in b else "")
        print(f"{name:<42} {ms:8.3f} {b['peak_frac']:9.2f} {peer:9.3f} {peer / ms:8.1f} {cores}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
