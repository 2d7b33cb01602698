#!/usr/bin/python3
"""The reference way of running PhonemeNet, timed on this machine (docs/performance.md).

PyTorch eager with CodeTalker-style stage-1 classes (pre-LN transformer VQ-VAE, F codes per frame),
torch.nn.TransformerDecoder as the aligner, and CodeTalker's autoregressive loop: at every frame
the aligner re-runs over the whole prefix and the whole prefix is re-decoded through the full VQ
decoder (V*3 output included); the last decoded frame is embedded and appended. Also one
teacher-forced stage-2 training step (forward + backward + Adam, batch 1, frozen VQ-VAE).
Weights are random (timing only). Written from the public description, not copied.

    /usr/bin/python3 scripts/bench_reference.py [--vertices 7474] [--frames 150] [--threads 2]
        [--repeats 1] [--train-repeats 3] [--skip-inference]
Prints one JSON object.
"""
import argparse
import json
import math
import time

import torch
import torch.nn as nn
import torch.nn.functional as F


def sinusoids(length, channels):
    pos = torch.arange(length, dtype=torch.float32).unsqueeze(1)
    div = torch.exp(torch.arange(0, channels, 2, dtype=torch.float32) * (-math.log(10000.0) / channels))
    pe = torch.zeros(length, channels)
    pe[:, 0::2] = torch.sin(pos * div)
    pe[:, 1::2] = torch.cos(pos * div)
    return pe


class Attention(nn.Module):
    def __init__(self, c, heads):
        super().__init__()
        self.heads, self.scale = heads, (c // heads) ** -0.5
        self.to_qkv = nn.Linear(c, 3 * c, bias=False)
        self.to_out = nn.Linear(c, c)

    def forward(self, x):
        b, n, c = x.shape
        q, k, v = self.to_qkv(x).view(b, n, 3, self.heads, c // self.heads).permute(2, 0, 3, 1, 4)
        att = torch.softmax(q @ k.transpose(-2, -1) * self.scale, -1)
        return self.to_out((att @ v).transpose(1, 2).reshape(b, n, c))


class Block(nn.Module):
    def __init__(self, c, heads, mlp):
        super().__init__()
        self.n1, self.att, self.n2 = nn.LayerNorm(c), Attention(c, heads), nn.LayerNorm(c)
        self.l1, self.l2 = nn.Linear(c, mlp), nn.Linear(mlp, c)

    def forward(self, x):
        x = x + self.att(self.n1(x))
        return x + self.l2(F.gelu(self.l1(self.n2(x)), approximate="tanh"))


class Half(nn.Module):
    """Encoder (Linear(V*3 -> h) first) or decoder (Linear(h -> V*3) last) of the VQ-VAE."""

    def __init__(self, v3, h, layers, heads, mlp, decoder):
        super().__init__()
        self.decoder = decoder
        self.io = nn.Linear(h, v3) if decoder else nn.Linear(v3, h)
        self.conv = nn.Conv1d(h, h, 5)
        self.lin = nn.Linear(h, h)
        self.blocks = nn.Sequential(*[Block(h, heads, mlp) for _ in range(layers)])

    def forward(self, x):
        if not self.decoder:
            x = F.leaky_relu(self.io(x), 0.2)
        y = F.leaky_relu(self.conv(F.pad(x.transpose(1, 2), (2, 2), mode="replicate")), 0.2)
        x = self.lin(F.instance_norm(y).transpose(1, 2))
        x = self.blocks(x + sinusoids(x.shape[1], x.shape[2]))
        return self.io(x) if self.decoder else x


class VqVae(nn.Module):
    def __init__(self, v3, h=384, layers=6, heads=8, mlp=1536, fqn=16, n_embed=128):
        super().__init__()
        self.fqn, self.d = fqn, h // fqn
        self.encoder = Half(v3, h, layers, heads, mlp, False)
        self.decoder = Half(v3, h, layers, heads, mlp, True)
        self.embedding = nn.Embedding(n_embed, self.d)

    def quantize(self, z):  # z [B, T*F, d]
        flat = z.reshape(-1, self.d)
        e = self.embedding.weight
        idx = (flat.pow(2).sum(1, keepdim=True) + e.pow(2).sum(1) - 2 * flat @ e.t()).argmin(1)
        zq = e[idx].view(z.shape)
        return z + (zq - z).detach()

    def decode(self, zq):
        b, n, d = zq.shape
        return self.decoder(zq.reshape(b, n // self.fqn, self.fqn * d))


class TextEncoder(nn.Module):
    """FastSpeech 2 encoder sizes: 4 FFT blocks, d 384, 2 heads, conv FFN 384->1024 k9 -> 384 k1."""

    def __init__(self, vocab=42, c=384, layers=4):
        super().__init__()
        self.emb = nn.Embedding(vocab, c)
        self.att = nn.ModuleList([nn.MultiheadAttention(c, 2, batch_first=True) for _ in range(layers)])
        self.c1 = nn.ModuleList([nn.Conv1d(c, 1024, 9, padding=4) for _ in range(layers)])
        self.c2 = nn.ModuleList([nn.Conv1d(1024, c, 1) for _ in range(layers)])
        self.n1 = nn.ModuleList([nn.LayerNorm(c) for _ in range(layers)])
        self.n2 = nn.ModuleList([nn.LayerNorm(c) for _ in range(layers)])

    def forward(self, ids):
        x = self.emb(ids)
        for a, c1, c2, n1, n2 in zip(self.att, self.c1, self.c2, self.n1, self.n2):
            h = n1(x)
            x = x + a(h, h, h, need_weights=False)[0]
            x = x + c2(F.relu(c1(n2(x).transpose(1, 2)))).transpose(1, 2)
        return x


def biased_mask(heads, t, period):
    slopes = torch.tensor([2 ** (-8 * (i + 1) / heads) for i in range(heads)])
    i = torch.arange(t)
    diff = (i.unsqueeze(1) - i.unsqueeze(0)).clamp_min(0)
    bias = -slopes.view(heads, 1, 1) * torch.div(diff, period, rounding_mode="floor").float()
    return bias.masked_fill((i.unsqueeze(1) < i.unsqueeze(0)).unsqueeze(0), float("-inf"))


class Aligner(nn.Module):
    def __init__(self, v3, out, d=1024, layers=6, heads=4, ffn=2048, period=30):
        super().__init__()
        self.heads, self.period = heads, period
        self.vertice_map = nn.Linear(v3, d)
        self.memory_map = nn.Linear(384, d)
        layer = nn.TransformerDecoderLayer(d, heads, ffn, 0.1, batch_first=True)
        self.decoder = nn.TransformerDecoder(layer, layers)
        self.feat_map = nn.Linear(d, out, bias=False)
        self.ppe = sinusoids(period, d)

    def forward_embedded(self, emb, memory):  # emb [B, t, d], memory [B, T, 384]
        t = emb.shape[1]
        x = emb + self.ppe[torch.arange(t) % self.period]
        tgt_mask = biased_mask(self.heads, t, self.period).repeat(emb.shape[0], 1, 1)
        mem = self.memory_map(memory[:, :t])
        memory_mask = torch.ones(t, t, dtype=torch.bool).fill_diagonal_(False)
        return self.feat_map(self.decoder(x, mem, tgt_mask=tgt_mask, memory_mask=memory_mask))


def reference_inference(text, aligner, vq, ids, frames):
    """CodeTalker's loop: re-run the aligner over the prefix, re-decode the prefix, every frame."""
    memory = text(ids).repeat_interleave(3, 1)[:, :frames]  # ~3 frames per phone
    emb = torch.zeros(1, 1, aligner.vertice_map.out_features) + aligner.vertice_map.bias
    for i in range(frames):
        feat = aligner.forward_embedded(emb, memory)  # [1, i+1, F*d]
        zq = vq.quantize(feat.reshape(1, (i + 1) * vq.fqn, vq.d))
        # InstanceNorm needs 2 frames: CodeTalker decodes frame 0 twice.
        dec = vq.decode(zq) if i > 0 else vq.decode(torch.cat([zq, zq], 1))[:, :1]  # [1, i+1, V*3]
        if i != frames - 1:
            emb = torch.cat([emb, aligner.vertice_map(dec[:, -1]).unsqueeze(1)], 1)
    return dec


def train_step(text, aligner, vq, opt, ids, target):
    frames = target.shape[1]
    opt.zero_grad()
    memory = text(ids).repeat_interleave(3, 1)[:, :frames]
    prev = torch.cat([torch.zeros_like(target[:, :1]), target[:, :-1]], 1)
    feat = aligner.forward_embedded(aligner.vertice_map(prev), memory)
    zq = vq.quantize(feat.reshape(1, frames * vq.fqn, vq.d))
    pred = vq.decode(zq)
    with torch.no_grad():
        gt_q = vq.quantize(vq.encoder(target).reshape(1, frames * vq.fqn, vq.d))
    loss = (pred - target).pow(2).sum(-1).mean() + (feat.reshape_as(gt_q) - gt_q).pow(2).sum() / frames
    loss.backward()
    torch.nn.utils.clip_grad_norm_([p for p in opt.param_groups[0]["params"]], 1.0)
    opt.step()
    return float(loss)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--vertices", type=int, default=7474)
    ap.add_argument("--frames", type=int, default=150)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--train-repeats", type=int, default=3)
    ap.add_argument("--skip-inference", action="store_true")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    v3 = 3 * a.vertices
    vq = VqVae(v3).eval()
    for p in vq.parameters():
        p.requires_grad_(False)
    aligner, text = Aligner(v3, 384), TextEncoder()
    nn.init.normal_(aligner.feat_map.weight, 0.0, 1024 ** -0.5)
    nn.init.normal_(vq.embedding.weight, 0.0, 1.0)
    ids = torch.randint(1, 41, (1, (a.frames + 2) // 3))
    out = {"threads": a.threads, "vertices": a.vertices, "frames": a.frames, "torch": torch.__version__}
    trainable = list(aligner.parameters()) + list(text.parameters())
    opt = torch.optim.Adam(trainable, lr=1e-5)
    target = torch.randn(1, a.frames, v3) * 0.01
    aligner.train()
    text.train()
    train_step(text, aligner, vq, opt, ids, target)  # warm-up
    times = []
    for _ in range(a.train_repeats):
        t0 = time.perf_counter()
        train_step(text, aligner, vq, opt, ids, target)
        times.append(time.perf_counter() - t0)
    out["stage2_step_s"] = {"min": min(times), "all": times}
    if not a.skip_inference:
        aligner.eval()
        text.eval()
        times = []
        with torch.no_grad():
            for _ in range(a.repeats):
                t0 = time.perf_counter()
                reference_inference(text, aligner, vq, ids, a.frames)
                times.append(time.perf_counter() - t0)
        out["inference_s"] = {"min": min(times), "all": times, "clip_seconds": a.frames / 30.0}
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
