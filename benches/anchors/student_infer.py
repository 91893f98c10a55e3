"""PyTorch / ONNX Runtime peer of `benches/ensemble_inference.rs`: one control step of the
wary student (crates/policy/src/student.rs) for (K, D) in {(1,1), (5,1), (5,8)} x batch {1, 256},
one thread, with pre-made dropout masks, batched, batched with wary's mean-mask belief (exact: the
belief head's second layer is affine) and as a naive loop of M = K*D forwards.

The network is wary's student with its default sizes: per-foot extero encoder 52->80->60 (shared over
4 feet, linear output), K members each with a GRU cell (373 -> 256), gate sigmoid(W h) (256 -> 240),
belief head 256->256->240 and height decoder 256->256->416 with dropout after the ELU of their hidden
layer (masks [K, D, B, 256], values 0 or 1/(1-p)); belief b_m = head_m + gate_k * l_e; eq. 3 total
variance of the 208 heights (two-pass, log-variance clamped to [-10, 10]); action net
(133+240+208)->256->160->128->16. The privileged decoder is not evaluated at inference (as in wary).

Usage (the venv of benches/anchors/requirements.txt; onnx + onnxruntime optional):

    .venv-anchors/bin/python benches/anchors/student_infer.py --threads 1 [--ort]

Prints one JSON line per case: median wall and thread-CPU microseconds per control step.
"""
import argparse
import json
import statistics
import time

import torch
import torch.nn as nn
import torch.nn.functional as F

N_PROP, FEET, PTS, EX_H, EX_O, HID, MLP, N_H = 133, 4, 52, 80, 60, 256, 256, 208
ACT_H, N_ACT, P, LV_MIN, LV_MAX = (256, 160, 128), 16, 0.1, -10.0, 10.0
N_LE = FEET * EX_O


def seq(dims):
    out = []
    for i, (a, b) in enumerate(zip(dims[:-1], dims[1:])):
        out.append(nn.Linear(a, b))
        if i < len(dims) - 2:
            out.append(nn.ELU())
    return nn.Sequential(*out)


class StackedLinear(nn.Module):
    """K linear maps with weights [K, out, in] (wary's EnsembleLinear layout)."""

    def __init__(self, k, inp, out):
        super().__init__()
        layers = [nn.Linear(inp, out) for _ in range(k)]
        self.weight = nn.Parameter(torch.stack([l.weight.detach() for l in layers]))
        self.bias = nn.Parameter(torch.stack([l.bias.detach() for l in layers]))

    def forward(self, x):  # x: [K, R, in] -> [K, R, out]
        return torch.baddbmm(self.bias.unsqueeze(1), x, self.weight.transpose(1, 2))

    def member(self, k, x):  # x: [R, in]
        return F.linear(x, self.weight[k], self.bias[k])


class Student(nn.Module):
    def __init__(self, k, d, variance_input=True):
        super().__init__()
        self.k, self.d, self.var_in = k, d, variance_input
        self.extero = seq([PTS, EX_H, EX_O])
        bound = HID ** -0.5
        u = lambda *s: nn.Parameter(torch.empty(*s).uniform_(-bound, bound))
        self.w_ih, self.b_ih = u(k, 3 * HID, N_PROP + N_LE), u(k, 3 * HID)
        self.w_hh, self.b_hh = u(k, 3 * HID, HID), u(k, 3 * HID)
        self.gate = StackedLinear(k, HID, N_LE)
        self.bh = nn.ModuleList([StackedLinear(k, HID, MLP), StackedLinear(k, MLP, N_LE)])
        self.hd = nn.ModuleList([StackedLinear(k, HID, MLP), StackedLinear(k, MLP, 2 * N_H)])
        self.action = seq([N_PROP + N_LE + (N_H if variance_input else 0), *ACT_H, N_ACT])

    def features(self, op, hts):
        b = op.shape[0]
        le = self.extero(hts.reshape(b * FEET, PTS)).reshape(b, N_LE)
        return le, torch.cat([op, le], 1)

    def gru(self, gi, gh, h):
        r = torch.sigmoid(gi[..., :HID] + gh[..., :HID])
        z = torch.sigmoid(gi[..., HID:2 * HID] + gh[..., HID:2 * HID])
        n = torch.tanh(gi[..., 2 * HID:] + r * gh[..., 2 * HID:])
        return n + z * (h - n)

    def act(self, op, bmean, mu, lv):
        mean = mu.mean(0)
        var = (mu - mean).pow(2).mean(0) + lv.clamp(LV_MIN, LV_MAX).exp().mean(0)
        x = [op, bmean, var] if self.var_in else [op, bmean]
        return self.action(torch.cat(x, 1))

    def members(self, op, hts, h):
        """The extero features and every member's GRU step and gate, once per member."""
        le, x = self.features(op, hts)
        gi = torch.einsum("bi,koi->kbo", x, self.w_ih) + self.b_ih.unsqueeze(1)
        gh = torch.baddbmm(self.b_hh.unsqueeze(1), h, self.w_hh.transpose(1, 2))
        hn = self.gru(gi, gh, h)
        return le, hn, torch.sigmoid(self.gate(hn))

    def decode(self, hn, mh):
        """The height decoder for every pass: [K*D, B, 2*N_H]."""
        k, d, b = self.k, self.d, hn.shape[1]
        t = F.elu(self.hd[0](hn)).unsqueeze(1) * mh
        return self.hd[1](t.reshape(k, d * b, MLP)).reshape(k * d, b, 2 * N_H)

    def batched(self, op, hts, h, mb, mh):
        """h: [K, B, HID]; mb, mh: [K, D, B, MLP]."""
        k, d, b = self.k, self.d, op.shape[0]
        le, hn, gate = self.members(op, hts, h)
        u = F.elu(self.bh[0](hn)).unsqueeze(1) * mb  # [K, D, B, MLP]
        head = self.bh[1](u.reshape(k, d * b, MLP)).reshape(k * d, b, N_LE)
        bmean = head.mean(0) + gate.mean(0) * le
        dec = self.decode(hn, mh)
        return self.act(op, bmean, dec[..., :N_H], dec[..., N_H:]), hn

    def batched_mean_belief(self, op, hts, h, mb, mh):
        """As `batched`, with wary's exact shortcut for the belief: its second layer is affine, so
        the mean over a member's D passes is one pass with the mean of its D masks."""
        le, hn, gate = self.members(op, hts, h)
        u = F.elu(self.bh[0](hn)) * mb.mean(1)  # [K, B, MLP]
        bmean = self.bh[1](u).mean(0) + gate.mean(0) * le
        dec = self.decode(hn, mh)
        return self.act(op, bmean, dec[..., :N_H], dec[..., N_H:]), hn

    def naive(self, op, hts, h, mb, mh):
        """The loop: each member's GRU once, then D full head/decoder forwards per member."""
        le, x = self.features(op, hts)
        beliefs, mus, lvs, hs = [], [], [], []
        for k in range(self.k):
            gi = F.linear(x, self.w_ih[k], self.b_ih[k])
            gh = F.linear(h[k], self.w_hh[k], self.b_hh[k])
            hn = self.gru(gi, gh, h[k])
            hs.append(hn)
            gate = torch.sigmoid(self.gate.member(k, hn))
            for d in range(self.d):
                u = F.elu(self.bh[0].member(k, hn)) * mb[k, d]
                beliefs.append(self.bh[1].member(k, u) + gate * le)
                t = F.elu(self.hd[0].member(k, hn)) * mh[k, d]
                out = self.hd[1].member(k, t)
                mus.append(out[:, :N_H])
                lvs.append(out[:, N_H:])
        bmean = torch.stack(beliefs).mean(0)
        return self.act(op, bmean, torch.stack(mus), torch.stack(lvs)), torch.stack(hs)


def masks(k, d, b, gen):
    keep = 1.0 - P
    m = lambda: (torch.rand(k, d, b, MLP, generator=gen) < keep).float() / keep
    return m(), m()


def timeit(fn, min_time=1.0, min_reps=5):
    fn()
    walls, cpus = [], []
    start = time.perf_counter()
    while len(walls) < min_reps or time.perf_counter() - start < min_time:
        w0, c0 = time.perf_counter(), time.thread_time()
        fn()
        walls.append(time.perf_counter() - w0)
        cpus.append(time.thread_time() - c0)
    return statistics.median(walls) * 1e6, statistics.median(cpus) * 1e6


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--ort", action="store_true", help="also time the batched graph in ONNX Runtime")
    ap.add_argument("--min-time", type=float, default=1.0)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    gen = torch.Generator().manual_seed(0)
    torch.manual_seed(0)
    for k, d in [(1, 1), (5, 1), (5, 8)]:
        model = Student(k, d).eval()
        for b in [1, 256]:
            op, hts = torch.randn(b, N_PROP, generator=gen), torch.randn(b, FEET * PTS, generator=gen)
            h = torch.randn(k, b, HID, generator=gen) * 0.1
            mb, mh = masks(k, d, b, gen)
            with torch.no_grad():
                a1, _ = model.batched(op, hts, h, mb, mh)
                a2, _ = model.naive(op, hts, h, mb, mh)
                a3, _ = model.batched_mean_belief(op, hts, h, mb, mh)
                assert torch.allclose(a1, a2, atol=1e-4), (a1 - a2).abs().max()
                assert torch.allclose(a1, a3, atol=1e-4), (a1 - a3).abs().max()
                row = {"k": k, "d": d, "batch": b, "threads": args.threads}
                for name, f in [
                    ("torch_batched", model.batched),
                    ("torch_mean_belief", model.batched_mean_belief),
                    ("torch_naive", model.naive),
                ]:
                    wall, cpu = timeit(lambda: f(op, hts, h, mb, mh), args.min_time)
                    row[f"{name}_us"], row[f"cpu_{name}_us"] = round(wall, 1), round(cpu, 1)
            if args.ort:
                row.update(ort_time(model, (op, hts, h, mb, mh), args))
            print(json.dumps(row), flush=True)


def ort_time(model, inputs, args):
    import io
    import numpy as np
    import onnxruntime as ort

    class Graph(nn.Module):
        def __init__(self, m, method):
            super().__init__()
            self.m, self.method = m, method

        def forward(self, op, hts, h, mb, mh):
            return getattr(self.m, self.method)(op, hts, h, mb, mh)

    names = ["op", "hts", "h", "mb", "mh"]
    feed = {n: t.numpy().astype(np.float32) for n, t in zip(names, inputs)}
    out = {}
    for key, method in [("ort_batched", "batched"), ("ort_mean_belief", "batched_mean_belief")]:
        buf = io.BytesIO()
        torch.onnx.export(Graph(model, method), inputs, buf, input_names=names, output_names=["a", "hn"],
                          dynamo=False)
        so = ort.SessionOptions()
        so.intra_op_num_threads = args.threads
        so.inter_op_num_threads = 1
        sess = ort.InferenceSession(buf.getvalue(), so, providers=["CPUExecutionProvider"])
        wall, cpu = timeit(lambda: sess.run(None, feed), args.min_time)
        out[f"{key}_us"], out[f"cpu_{key}_us"] = round(wall, 1), round(cpu, 1)
    return out


if __name__ == "__main__":
    main()
