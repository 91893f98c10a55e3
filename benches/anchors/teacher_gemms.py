"""PyTorch peer of the `nn` bench's teacher groups and of the `ppo` bench: the updates and their products.

Prints JSON lines, one thread throughout, each figure in two clocks: wall time (`*_ms`) and the CPU
time of the thread (`cpu_*_ms`, `time.thread_time`), the clock of the benches' `*_cpu` groups, which
leaves out the time the shared VM's hypervisor holds the core (see benches/common/mod.rs):

- `torch-teacher-gemms`: the 36 products of the update (forward, input-gradient blocks, weight gradients;
  the list of `TEACHER_GEMMS` in benches/nn.rs, 8.46 GFLOP) through `torch.mm(..., out=)`, i.e. the
  BLAS PyTorch links (MKL on x86). Median and best of the round totals.
- `torch-teacher-update`: the same network (extero 52→80→60 per foot, privileged 50→64→32, actor and
  critic 405→256→160→128→{16,1}, ELU) updated as `teacher_update` does it: MSE on both heads,
  backward, global-norm clip 1.0, Adam. Median and best, and the share of its time spent in
  `aten::mm`/`aten::addmm` (torch.profiler over 10 updates).
- `torch-teacher-ppo-update`: the `ppo` bench's minibatch update of the same network with a learned
  log-std: clipped surrogate (0.2) + MSE value loss (coefficient 1) − 0.01 × entropy, clip, Adam.

The ratio that matters is measured in one sitting: run this and the criterion groups back to back,
repeating the pair, because this machine kind's speed drifts with other tenants' load:

    .venv-anchors/bin/python benches/anchors/teacher_gemms.py
    cargo bench --bench nn -- --noplot 'teacher_'
    cargo bench --bench ppo -- --noplot

Needs torch (the anchors venv of the README).
"""
import json
import statistics
import time

import torch
import torch.nn as nn

# (rows, input, out, input-gradient column blocks) as in benches/nn.rs
LAYERS = [
    (16384, 52, 80, []), (16384, 80, 60, [(0, 80)]), (4096, 50, 64, []), (4096, 64, 32, [(0, 64)]),
    (4096, 405, 256, [(133, 240), (373, 32)]), (4096, 256, 160, [(0, 256)]), (4096, 160, 128, [(0, 160)]),
    (4096, 128, 16, [(0, 128)]),
    (4096, 405, 256, [(133, 240), (373, 32)]), (4096, 256, 160, [(0, 256)]), (4096, 160, 128, [(0, 160)]),
    (4096, 128, 1, [(0, 128)]),
]


def timed(f, rounds, warm=3):
    """Median and best of `rounds` calls, in wall and in thread CPU time (ms)."""
    for _ in range(warm):
        f()
    wall, cpu = [], []
    for _ in range(rounds):
        t0, c0 = time.perf_counter(), time.thread_time()
        f()
        cpu.append(time.thread_time() - c0)
        wall.append(time.perf_counter() - t0)
    r = lambda v: round(v * 1e3, 2)
    return dict(median_ms=r(statistics.median(wall)), best_ms=r(min(wall)),
                cpu_median_ms=r(statistics.median(cpu)), cpu_best_ms=r(min(cpu)))


def gemms(rounds):
    ops, flops = [], 0
    for rows, k, n, dx in LAYERS:
        x, w, gy, y, gw = torch.randn(rows, k), torch.randn(n, k), torch.randn(rows, n), torch.empty(rows, n), torch.empty(n, k)
        ops.append(lambda x=x, w=w, y=y: torch.mm(x, w.T, out=y))
        for c0, c in dx:
            wc, gx = w[:, c0:c0 + c], torch.empty(rows, c)
            ops.append(lambda gy=gy, wc=wc, gx=gx: torch.mm(gy, wc, out=gx))
            flops += 2 * rows * c * n
        ops.append(lambda gy=gy, x=x, gw=gw: torch.mm(gy.T, x, out=gw))
        flops += 4 * rows * k * n

    def run():
        for f in ops:
            f()

    t = timed(run, rounds)
    return dict(impl="torch-teacher-gemms", products=len(ops), gflop=round(flops * 1e-9, 3), **t,
                cpu_gflops_median=round(flops / t["cpu_median_ms"] * 1e-6, 1))


def mlp(dims):
    layers = []
    for i, (a, b) in enumerate(zip(dims[:-1], dims[1:])):
        layers.append(nn.Linear(a, b))
        if i < len(dims) - 2:
            layers.append(nn.ELU())
    return nn.Sequential(*layers)


class Teacher(nn.Module):
    def __init__(self):
        super().__init__()
        self.extero, self.priv = mlp([52, 80, 60]), mlp([50, 64, 32])
        self.actor, self.critic = mlp([405, 256, 160, 128, 16]), mlp([405, 256, 160, 128, 1])
        self.log_std = nn.Parameter(torch.zeros(16))

    def forward(self, prop, heights, priv):
        b = prop.shape[0]
        x = torch.cat([prop, self.extero(heights.reshape(b * 4, 52)).reshape(b, 240), self.priv(priv)], 1)
        return self.actor(x), self.critic(x)


def update(rounds):
    torch.manual_seed(0)
    net = Teacher()
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    b = 4096
    prop, heights, priv = torch.randn(b, 133), torch.randn(b, 208), torch.randn(b, 50)
    act_t, val_t = torch.randn(b, 16), torch.randn(b, 1)

    def step():
        opt.zero_grad(set_to_none=True)
        a, v = net(prop, heights, priv)
        loss = ((a - act_t) ** 2).mean() + ((v - val_t) ** 2).mean()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(net.parameters(), 1.0)
        opt.step()

    t = timed(step, rounds)
    from torch.profiler import ProfilerActivity, profile
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(10):
            step()
    ev = prof.key_averages()
    total = sum(e.self_cpu_time_total for e in ev)
    mm = sum(e.self_cpu_time_total for e in ev if e.key in ("aten::mm", "aten::addmm"))
    return dict(impl="torch-teacher-update", **t, gemm_share=round(mm / total, 3))


def ppo_update(rounds, clip=0.2, value_coef=1.0, entropy_coef=0.01):
    torch.manual_seed(0)
    net = Teacher()
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    b = 4096
    prop, heights, priv = torch.randn(b, 133), torch.randn(b, 208), torch.randn(b, 50)
    actions, old_logp = torch.randn(b, 16), torch.randn(b) - 15.0
    adv, ret = torch.randn(b), torch.randn(b)

    def step():
        opt.zero_grad(set_to_none=True)
        mu, v = net(prop, heights, priv)
        std = net.log_std.exp()
        logp = (-0.5 * ((actions - mu) / std) ** 2 - net.log_std - 0.9189385332046727).sum(-1)
        ratio = torch.exp(logp - old_logp)
        surrogate = -torch.min(ratio * adv, torch.clamp(ratio, 1 - clip, 1 + clip) * adv).mean()
        value_loss = (v.squeeze(-1) - ret).pow(2).mean()
        entropy = (net.log_std + 1.4189385332046727).sum()
        loss = surrogate + value_coef * value_loss - entropy_coef * entropy
        loss.backward()
        torch.nn.utils.clip_grad_norm_(net.parameters(), 1.0)
        opt.step()

    return dict(impl="torch-teacher-ppo-update", **timed(step, rounds))


def main():
    torch.set_num_threads(1)
    print(json.dumps(dict(torch=torch.__version__, threads=torch.get_num_threads())))
    print(json.dumps(gemms(20)))
    print(json.dumps(update(30)))
    print(json.dumps(ppo_update(30)))


if __name__ == "__main__":
    main()
