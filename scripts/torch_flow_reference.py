#!/usr/bin/env python3
"""PyTorch peer of `genflow bench flow`: the quickstart flow model
(configs/quickstart.yaml, `flow.model`) written in PyTorch, parameter for
parameter the same as genflow's (src/diffusion/, src/nn/), timing the
training steps/s of each stage on synthetic batches of the bench's shapes
and the seconds per generated flow. Optional; never part of the tests.

- vae: the autoencoder on batches of 32 flow frames [32, 3, 32, 32], L1
  reconstruction + kl_weight * KL.
- spatial: the conditioning encoders and the UNet without motion modules on
  16 single latent frames [16, 1, 4, 4, 4].
- motion: 4 sequences of 32 latent frames [4, 32, 4, 4, 4] through the UNet
  with its motion modules; the spatial base and the conditioning frozen (only
  the motion modules and the LoRA adapters train), as genflow's trainer does.
- joint: the same sequences with everything trained.
- generate: one flow of 32 frames, 25 DDIM steps with the quickstart's
  classifier-free guidance scale (`--guidance`, default 1.0: the conditional
  branch alone, as genflow samples at 1; another scale runs the
  unconditional and conditional branch as one batch of 2), then the decoder.

The denoiser stages' step is train.rs's: epsilon target, x_t from the
scaled-linear schedule at random timesteps, the condition dropped with
probability 0.1, mean squared error; AdamW with the config's betas, epsilon
and weight decay and each stage's learning rate. As in `genflow bench flow`,
each stage starts from a fresh model and optimiser and, by default, its
first step is timed too (`--warmup` leaves steps out of the timing).

Install its one dependency in a throwaway virtual environment:

    python3 -m venv /tmp/torch-venv
    /tmp/torch-venv/bin/pip install torch numpy
    /tmp/torch-venv/bin/python scripts/torch_flow_reference.py --threads 2
    /tmp/torch-venv/bin/python scripts/torch_flow_reference.py --count

(PyPI's Linux wheel pulls in about 3 GB of CUDA libraries, which `import
torch` loads even on a CPU-only machine; the measurement uses the CPU.) Run
it right beside `genflow bench flow --steps N` on the same machine with the
same N, alternating a few rounds: only the ratio of the two means anything.
"""
import argparse
import math
import time

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

# configs/quickstart.yaml: `collect` (shapes) and `flow` (model and stages).
T, GRID_H, GRID_W, SIZE = 32, 32, 32, 128
AE = dict(channels=16, levels=3, latent_channels=4, kl_weight=1.0e-6)
UNET = dict(channels=32, multipliers=(1, 2), heads=4, motion_heads=4, lora_rank=8, lora_alpha=8.0)
COND = dict(dim=64, vocab=512, max_words=12, patch=16, keypoint_stride=4)
DDIM_STEPS = 25
STAGES = dict(vae=(2.0e-3, 32), spatial=(5.0e-4, 16), motion=(3.0e-4, 4), joint=(3.0e-4, 4))
WEIGHT_DECAY, BETAS, EPSILON, COND_DROP = 1.0e-2, (0.9, 0.999), 1.0e-8, 0.1
TEXT = "Put the red mug onto the green plate."

# `--sdpa`: attention through F.scaled_dot_product_attention instead of
# genflow's explicit softmax(q k^T / sqrt(d)) v.
USE_SDPA = False


# ---------------------------------------------------------------- src/nn


def sinusoidal(positions, dim):
    """nn::sinusoidal: sin then cos of p / 10000^(i / half), zero-padded to dim."""
    half = dim // 2
    p = torch.as_tensor(positions, dtype=torch.float32).reshape(-1, 1)
    freq = 10000.0 ** (torch.arange(half, dtype=torch.float32) / half)
    out = torch.cat([torch.sin(p / freq), torch.cos(p / freq)], dim=1)
    if dim > 2 * half:
        out = torch.cat([out, out.new_zeros(out.shape[0], dim - 2 * half)], dim=1)
    return out


def sincos_2d(points, dim, scale):
    """nn::sincos_2d: half the width encodes u, the rest v."""
    half = dim // 2
    return torch.cat([sinusoidal(points[:, 0] * scale, half), sinusoidal(points[:, 1] * scale, dim - half)], dim=1)


def group_norm(channels):
    """nn::group_norm: the most groups up to 8 that divide the width."""
    groups = next(g for g in range(8, 0, -1) if channels % g == 0)
    return nn.GroupNorm(groups, channels, eps=1e-5)


def conv3x3(c_in, c_out, stride=1):
    return nn.Conv2d(c_in, c_out, 3, stride=stride, padding=1)


def up4x4(c_in, c_out):
    """A ConvTranspose2d 4x4, stride 2, padding 1: doubles the size."""
    return nn.ConvTranspose2d(c_in, c_out, 4, stride=2, padding=1)


class ResBlock(nn.Module):
    """nn::ResBlock: GroupNorm, SiLU, conv, (+ embedding), GroupNorm, SiLU, conv; 1x1 skip on a width change."""

    def __init__(self, c_in, c_out, embed_dim=0):
        super().__init__()
        self.norm1 = group_norm(c_in)
        self.conv1 = conv3x3(c_in, c_out)
        self.embed = nn.Linear(embed_dim, c_out) if embed_dim > 0 else None
        self.norm2 = group_norm(c_out)
        self.conv2 = conv3x3(c_out, c_out)
        self.skip = nn.Conv2d(c_in, c_out, 1) if c_in != c_out else None

    def forward(self, x, emb=None):
        h = self.conv1(F.silu(self.norm1(x)))
        if self.embed is not None and emb is not None:
            h = h + self.embed(F.silu(emb))[:, :, None, None]
        h = self.conv2(F.silu(self.norm2(h)))
        return (x if self.skip is None else self.skip(x)) + h


class LoraLinear(nn.Module):
    """nn::LoraLinear: y = W x + b + (alpha / rank) B A x, B zero-initialised."""

    def __init__(self, d_in, d_out, bias=True, rank=0, alpha=1.0, zero_init=False):
        super().__init__()
        self.base = nn.Linear(d_in, d_out, bias=bias)
        if zero_init:
            nn.init.zeros_(self.base.weight)
            if bias:
                nn.init.zeros_(self.base.bias)
        self.down = nn.Linear(d_in, rank, bias=False) if rank > 0 else None
        self.up = nn.Linear(rank, d_out, bias=False) if rank > 0 else None
        if self.up is not None:
            nn.init.zeros_(self.up.weight)
        self.scale = alpha / max(rank, 1)

    def forward(self, x):
        y = self.base(x)
        if self.down is not None:
            y = y + self.up(self.down(x)) * self.scale
        return y


class Attention(nn.Module):
    """nn::Attention: multi-head attention, q/k/v without bias, out with
    bias, all four LoRA-capable; self-attention without a context."""

    def __init__(self, dim, heads, context_dim=None, lora_rank=0, lora_alpha=1.0, zero_out=False):
        super().__init__()
        assert dim % heads == 0
        ctx = dim if context_dim is None else context_dim
        self.q = LoraLinear(dim, dim, bias=False, rank=lora_rank, alpha=lora_alpha)
        self.k = LoraLinear(ctx, dim, bias=False, rank=lora_rank, alpha=lora_alpha)
        self.v = LoraLinear(ctx, dim, bias=False, rank=lora_rank, alpha=lora_alpha)
        self.out = LoraLinear(dim, dim, bias=True, rank=lora_rank, alpha=lora_alpha, zero_init=zero_out)
        self.heads = heads

    def forward(self, x, context=None, per_context=1):
        """x: [B * per_context, L, dim]; context: [B, M, context_dim] (None: x).

        Attention::forward_shared: the keys and values are projected once per
        context and shared by its `per_context` query rows (the frames of one
        item). Here the frames' queries are folded into one query sequence
        per item, [B, heads, per_context * L, dh], against the item's
        [B, heads, M, dh] keys, which is the same attention without copying
        the keys and values for each frame."""
        if context is None:
            context = x
        n, l, d = x.shape
        b, m, _ = context.shape
        assert n == b * per_context, f"{n} query rows for {b} contexts of {per_context}"
        h, dh = self.heads, d // self.heads
        q = self.q(x).reshape(b, per_context * l, h, dh).transpose(1, 2)
        k = self.k(context).reshape(b, m, h, dh).transpose(1, 2)
        v = self.v(context).reshape(b, m, h, dh).transpose(1, 2)
        if USE_SDPA:
            y = F.scaled_dot_product_attention(q, k, v)
        else:
            y = torch.softmax(q @ k.transpose(2, 3) * (1.0 / math.sqrt(dh)), dim=3) @ v
        return self.out(y.transpose(1, 2).reshape(n, l, d))


# ------------------------------------------------------ src/diffusion/autoencoder.rs


class Autoencoder(nn.Module):
    def __init__(self, channels, levels, latent_channels, upsample="transposed", **_):
        super().__init__()

        def c(level):
            return channels * (1 << min(level, 2))

        top = c(levels)
        self.latent_channels = latent_channels
        # Encoder
        self.enc_conv_in = conv3x3(3, c(0))
        self.enc_blocks = nn.ModuleList([ResBlock(c(i), c(i + 1)) for i in range(levels)])
        self.enc_downs = nn.ModuleList([conv3x3(c(i + 1), c(i + 1), 2) for i in range(levels)])
        self.enc_mid = ResBlock(top, top)
        self.enc_norm_out = group_norm(top)
        self.enc_conv_out = conv3x3(top, 2 * latent_channels)
        # Decoder
        self.dec_conv_in = conv3x3(latent_channels, top)
        self.dec_mid = ResBlock(top, top)
        # AutoencoderConfig.upsample: a 4x4 transposed convolution, or nearest doubling then a 3x3 convolution.
        if upsample == "nearest":
            self.dec_ups = nn.ModuleList([nn.Sequential(nn.Upsample(scale_factor=2, mode="nearest"), conv3x3(c(i + 1), c(i + 1))) for i in reversed(range(levels))])
        else:
            self.dec_ups = nn.ModuleList([up4x4(c(i + 1), c(i + 1)) for i in reversed(range(levels))])
        self.dec_blocks = nn.ModuleList([ResBlock(c(i + 1), c(i)) for i in reversed(range(levels))])
        self.dec_norm_out = group_norm(c(0))
        self.dec_conv_out = conv3x3(c(0), 3)

    def encode_stats(self, x):
        h = self.enc_conv_in(x)
        for block, down in zip(self.enc_blocks, self.enc_downs):
            h = down(block(h))
        h = self.enc_conv_out(F.silu(self.enc_norm_out(self.enc_mid(h))))
        z = h.shape[1] // 2
        return h[:, :z], h[:, z:].clamp(-30.0, 20.0)

    def decode(self, z):
        h = self.dec_mid(self.dec_conv_in(z))
        for up, block in zip(self.dec_ups, self.dec_blocks):
            h = block(up(h))
        return self.dec_conv_out(F.silu(self.dec_norm_out(h)))

    def loss(self, x, kl_weight):
        """L1 reconstruction (the quickstart's `reconstruction: l1`) + kl_weight * KL per latent element."""
        mean, logvar = self.encode_stats(x)
        z = mean + torch.randn_like(mean) * torch.exp(0.5 * logvar)
        recon = (self.decode(z) - x).abs().mean()
        kl = 0.5 * (mean.pow(2) + logvar.exp() - logvar - 1.0).mean()
        return recon + kl_weight * kl


# ------------------------------------------------------ src/diffusion/conditioning.rs


def tokenize(text, vocab, max_words):
    """conditioning::tokenize: lower-cased words, FNV-1a into vocab - 1 buckets, 0 pads."""
    words, cur = [], ""
    for ch in text.lower():
        if ch.isalnum():
            cur += ch
        elif cur:
            words.append(cur)
            cur = ""
    if cur:
        words.append(cur)
    ids = []
    for w in words[:max_words]:
        h = 0xCBF29CE484222325
        for byte in w.encode():
            h = ((h ^ byte) * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
        ids.append(1 + h % (vocab - 1))
    return ids + [0] * (max_words - len(ids))


class Conditioning(nn.Module):
    def __init__(self, image_size, dim, vocab, max_words, patch, keypoint_stride):
        super().__init__()
        self.vocab, self.max_words, self.stride, self.dim = vocab, max_words, max(keypoint_stride, 1), dim
        # TextEncoder
        self.text_embed = nn.Embedding(vocab, dim)
        self.text_position = nn.Embedding(max_words, dim)
        self.text_norm = nn.LayerNorm(dim, eps=1e-5)
        self.text_attention = Attention(dim, 4)
        self.text_ff = nn.Linear(dim, dim)
        # ImageEncoder (image_stem 0: the patch embedding alone)
        self.image_patchify = nn.Conv2d(3, dim, patch, stride=patch)
        self.image_position = nn.Embedding(max((image_size // patch) ** 2, 1), dim)
        self.image_norm = nn.LayerNorm(dim, eps=1e-5)
        # KeypointEncoder
        self.keypoints_proj = nn.Linear(dim, dim)

    def encode_text(self, texts):
        ids = torch.tensor([tokenize(t, self.vocab, self.max_words) for t in texts], dtype=torch.long)
        x = self.text_embed(ids) + self.text_position(torch.arange(self.max_words)).unsqueeze(0)
        x = x + self.text_attention(self.text_norm(x))
        return x + F.gelu(self.text_ff(x))

    def encode_image(self, images):
        p = self.image_patchify(images)
        b, d, h, w = p.shape
        tokens = p.reshape(b, d, h * w).transpose(1, 2)
        return self.image_norm(tokens + self.image_position(torch.arange(h * w)).unsqueeze(0))

    def encode_keypoints(self, points, grid_w):
        """points: per item, [H * W, 2] in [-1, 1], row-major."""
        s = self.stride
        idx = torch.arange(points[0].shape[0])
        keep = ((idx // grid_w) % s == 0) & ((idx % grid_w) % s == 0)
        emb = torch.stack([sincos_2d(p[keep], self.dim, 8.0) for p in points])
        return self.keypoints_proj(emb)


def image_tensor(rgb, size):
    """model::image_tensor: [S, S, 3] uint8 -> [1, 3, S, S] in [-1, 1]."""
    return (torch.from_numpy(rgb).float() / 127.5 - 1.0).permute(2, 0, 1).reshape(1, 3, size, size)


# ------------------------------------------------------ src/diffusion/motion.rs, unet.rs


class MotionModule(nn.Module):
    """AnimateDiff: temporal self-attention at every position, sinusoidal frame
    positions, zero-initialised output projection, residual."""

    def __init__(self, channels, heads, max_frames=48):
        super().__init__()
        self.norm = nn.LayerNorm(channels, eps=1e-5)
        self.attention = Attention(channels, heads, zero_out=True)
        self.max_frames = max_frames

    def forward(self, x):
        b, t, c, h, w = x.shape
        assert t <= self.max_frames
        seq = x.permute(0, 3, 4, 1, 2).reshape(b * h * w, t, c)
        pe = sinusoidal(range(t), c).unsqueeze(0)
        y = self.attention(self.norm(seq + pe))
        return x + y.reshape(b, h, w, t, c).permute(0, 3, 4, 1, 2)


class TransformerBlock(nn.Module):
    def __init__(self, c, context_dim, heads, rank, alpha):
        super().__init__()
        self.norm1 = nn.LayerNorm(c, eps=1e-5)
        self.self_attention = Attention(c, heads, c, rank, alpha)
        self.norm2 = nn.LayerNorm(c, eps=1e-5)
        self.cross_attention = Attention(c, heads, context_dim, rank, alpha)
        self.norm3 = nn.LayerNorm(c, eps=1e-5)
        self.ff_in = nn.Linear(c, 4 * c)
        self.ff_out = nn.Linear(4 * c, c)

    def forward(self, x, context, frames):
        n, c, h, w = x.shape
        t = x.reshape(n, c, h * w).transpose(1, 2)
        t = t + self.self_attention(self.norm1(t))
        t = t + self.cross_attention(self.norm2(t), context, frames)
        t = t + self.ff_out(F.gelu(self.ff_in(self.norm3(t))))
        return t.transpose(1, 2).reshape(n, c, h, w)


class Level(nn.Module):
    def __init__(self, c_in, c_out, embed, context_dim, heads, motion_heads, rank, alpha):
        super().__init__()
        self.res = ResBlock(c_in, c_out, embed)
        self.transformer = TransformerBlock(c_out, context_dim, heads, rank, alpha)
        self.motion = MotionModule(c_out, motion_heads)

    def forward(self, x, emb, context, batch, motion):
        n = x.shape[0]
        h = self.transformer(self.res(x, emb), context, n // batch)
        if not motion:
            return h
        _, c, hh, ww = h.shape
        return self.motion(h.reshape(batch, n // batch, c, hh, ww)).reshape(n, c, hh, ww)


class UNet(nn.Module):
    def __init__(self, latent_channels, context_dim, channels, multipliers, heads, motion_heads, lora_rank, lora_alpha):
        super().__init__()

        def c(i):
            return channels * multipliers[i]

        e, levels = 4 * channels, len(multipliers)
        args = (e, context_dim, heads, motion_heads, lora_rank, lora_alpha)
        self.channels = channels
        self.time_in = nn.Linear(channels, e)
        self.time_out = nn.Linear(e, e)
        self.conv_in = conv3x3(latent_channels, c(0))
        self.down = nn.ModuleList([Level(c(0) if i == 0 else c(i - 1), c(i), *args) for i in range(levels)])
        self.downsample = nn.ModuleList([conv3x3(c(i), c(i), 2) for i in range(levels - 1)])
        self.mid = Level(c(levels - 1), c(levels - 1), *args)
        self.up = nn.ModuleList([Level(2 * c(i), c(i), *args) for i in range(levels)])
        self.upsample = nn.ModuleList([up4x4(c(i), c(i - 1)) for i in range(1, levels)])
        self.norm_out = group_norm(c(0))
        self.conv_out = conv3x3(c(0), latent_channels)

    def forward(self, x, t, context, motion):
        """x: [B, F, C, h, w]; t: B timesteps; context: [B, M, D] (shared by each item's frames)."""
        b, f, c, h, w = x.shape
        ts = torch.as_tensor(t, dtype=torch.float32).repeat_interleave(f)
        emb = self.time_out(F.silu(self.time_in(sinusoidal(ts, self.channels))))
        hid = self.conv_in(x.reshape(b * f, c, h, w))
        skips = []
        for i, level in enumerate(self.down):
            hid = level(hid, emb, context, b, motion)
            skips.append(hid)
            if i < len(self.downsample):
                hid = self.downsample[i](hid)
        hid = self.mid(hid, emb, context, b, motion)
        for i in reversed(range(len(self.up))):
            hid = self.up[i](torch.cat([hid, skips.pop()], dim=1), emb, context, b, motion)
            if i > 0:
                hid = self.upsample[i - 1](hid)
        return self.conv_out(F.silu(self.norm_out(hid))).reshape(b, f, c, h, w)

    def freeze_spatial(self):
        """UNet::freeze_spatial: only the motion modules and the LoRA adapters train."""
        for p in self.parameters():
            p.requires_grad_(False)
        for m in self.modules():
            if isinstance(m, MotionModule):
                m.requires_grad_(True)
            elif isinstance(m, LoraLinear) and m.down is not None:
                m.down.requires_grad_(True)
                m.up.requires_grad_(True)


class Denoiser(nn.Module):
    def __init__(self, image_size):
        super().__init__()
        self.conditioning = Conditioning(image_size, **COND)
        self.unet = UNet(AE["latent_channels"], COND["dim"], **UNET)

    def context(self, conds, grid_w):
        """Denoiser::context: text, image and keypoint tokens, [B, 12 + 64 + 64, dim]."""
        c = self.conditioning
        images = torch.cat([image_tensor(cd["image"], cd["size"]) for cd in conds])
        points = [torch.from_numpy(cd["keypoints"]) / cd["size"] * 2.0 - 1.0 for cd in conds]
        return torch.cat([c.encode_text([cd["text"] for cd in conds]), c.encode_image(images), c.encode_keypoints(points, grid_w)], dim=1)


# ------------------------------------------------------ src/diffusion/scheduler.rs


class Scheduler:
    """Stable Diffusion's scaled-linear betas 0.00085..0.012 over 1000 steps; deterministic DDIM."""

    def __init__(self, steps=1000, beta_start=0.00085, beta_end=0.012):
        s = np.linspace(math.sqrt(beta_start), math.sqrt(beta_end), steps, dtype=np.float64)
        self.alphas_cumprod = np.cumprod(1.0 - s * s)
        self.steps = steps

    def add_noise(self, x0, noise, t):
        abar = self.alphas_cumprod[np.asarray(t)]
        shape = (len(t),) + (1,) * (x0.dim() - 1)
        a = torch.tensor(np.sqrt(abar), dtype=torch.float32).reshape(shape)
        s = torch.tensor(np.sqrt(1.0 - abar), dtype=torch.float32).reshape(shape)
        return x0 * a + noise * s

    def ddim_timesteps(self, n):
        n = min(max(n, 1), self.steps)
        stride = self.steps // n
        return [min(i * stride + 1, self.steps - 1) for i in reversed(range(n))]

    def ddim_step(self, x_t, eps, t, t_prev):
        a_t = self.alphas_cumprod[t]
        a_prev = 1.0 if t_prev is None else self.alphas_cumprod[t_prev]
        x0 = (x_t - eps * math.sqrt(1.0 - a_t)) / math.sqrt(a_t)
        return x0 * math.sqrt(a_prev) + eps * math.sqrt(1.0 - a_prev)


# ------------------------------------------------------ src/commands/bench.rs


def bench_condition():
    """bench.rs's condition: the text, a grey first frame, the grid's keypoints (pixels)."""
    i = np.arange(GRID_H * GRID_W)
    return dict(
        text=TEXT,
        image=np.full((SIZE, SIZE, 3), 128, dtype=np.uint8),
        size=SIZE,
        keypoints=np.stack([i % GRID_W, i // GRID_W], axis=1).astype(np.float32),
    )


def adamw(params, lr):
    return torch.optim.AdamW(params, lr=lr, betas=BETAS, eps=EPSILON, weight_decay=WEIGHT_DECAY)


def count(module, trainable_only=False):
    return sum(p.numel() for p in module.parameters() if p.requires_grad or not trainable_only)


def timed(step, steps, warmup):
    for _ in range(warmup):
        step()
    t0 = time.perf_counter()
    for _ in range(steps):
        step()
    return steps / max(time.perf_counter() - t0, 1e-9)


def bench_vae(steps, warmup):
    lr, b = STAGES["vae"]
    ae = Autoencoder(**AE)
    opt = adamw(ae.parameters(), lr)
    x = torch.rand(b, 3, GRID_H, GRID_W) * 2 - 1

    def step():
        loss = ae.loss(x, AE["kl_weight"])
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    return b, timed(step, steps, warmup)


def bench_denoiser(stage, steps, warmup, scheduler, cond):
    lr, b = STAGES[stage]
    frames, motion = (1, False) if stage == "spatial" else (T, True)
    levels = AE["levels"]
    z_shape = (b, frames, AE["latent_channels"], GRID_H >> levels, GRID_W >> levels)
    den = Denoiser(SIZE)
    if stage == "motion":
        den.unet.freeze_spatial()
        den.conditioning.requires_grad_(False)
    opt = adamw([p for p in den.parameters() if p.requires_grad], lr)
    conds = [cond] * b

    def step():
        z = torch.randn(z_shape)  # stands in for the cached latents
        noise = torch.randn(z_shape)
        ts = np.random.randint(0, scheduler.steps, size=b).tolist()
        keep = (torch.rand(b) >= COND_DROP).float().reshape(b, 1, 1)
        x_t = scheduler.add_noise(z, noise, ts)
        ctx = den.context(conds, GRID_W) * keep
        loss = (den.unet(x_t, ts, ctx, motion) - noise).pow(2).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    return b, timed(step, steps, warmup)


@torch.inference_mode()
def generate(ae, den, cond, scheduler, guidance, k=1):
    """Denoiser::generate with one sample: DDIM, guidance as one batch of 2 (the conditional branch alone at 1), then the decoder."""
    zc, levels = AE["latent_channels"], AE["levels"]
    lh, lw = GRID_H >> levels, GRID_W >> levels
    x = torch.randn(k, T, zc, lh, lw)
    ctx = den.context([cond], GRID_W).expand(k, -1, -1)
    both = torch.cat([torch.zeros_like(ctx), ctx])
    ts = scheduler.ddim_timesteps(DDIM_STEPS)
    for i, t in enumerate(ts):
        if guidance == 1.0:
            eps = den.unet(x, [t] * k, ctx, True)
        else:
            out = den.unet(torch.cat([x, x]), [t] * (2 * k), both, True)
            uncond, condi = out[:k], out[k:]
            eps = uncond + (condi - uncond) * guidance
        x = scheduler.ddim_step(x, eps, t, ts[i + 1] if i + 1 < len(ts) else None)
    frames = ae.decode(x.reshape(k * T, zc, lh, lw)).reshape(k, T, 3, GRID_H * GRID_W).mean(0).numpy()
    # model::denormalise_flow: displacements back to pixels, visibility > 0.
    scale = 0.25 * cond["size"]
    kp = cond["keypoints"]
    return np.stack([kp[:, 0] + frames[:, 0] * scale, kp[:, 1] + frames[:, 1] * scale, (frames[:, 2] > 0).astype(np.float32)])


def bench_generate(warmup, scheduler, cond, guidance):
    ae, den = Autoencoder(**AE).eval(), Denoiser(SIZE).eval()
    for _ in range(warmup):
        generate(ae, den, cond, scheduler, guidance)
    t0 = time.perf_counter()
    generate(ae, den, cond, scheduler, guidance)
    return time.perf_counter() - t0


def print_counts():
    torch.manual_seed(0)
    ae, den = Autoencoder(**AE), Denoiser(SIZE)
    print(f"autoencoder {count(ae):,} parameters")
    print(f"denoiser {count(den):,} parameters (conditioning {count(den.conditioning):,}, unet {count(den.unet):,})")
    den.unet.freeze_spatial()
    den.conditioning.requires_grad_(False)
    print(f"motion stage trains {count(den, trainable_only=True):,} of them (motion modules and LoRA)", flush=True)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--steps", type=int, default=3, help="steps timed per stage (genflow bench flow --steps, default 3)")
    ap.add_argument("--rounds", type=int, default=1, help="times the whole table is measured")
    ap.add_argument("--warmup", type=int, default=0, help="untimed steps (and generated flows) first; genflow times from the first (0)")
    ap.add_argument("--stages", nargs="+", default=["vae", "spatial", "motion", "joint", "generate"], choices=["vae", "spatial", "motion", "joint", "generate"])
    ap.add_argument("--sdpa", action="store_true", help="F.scaled_dot_product_attention instead of the explicit softmax(q k^T) v")
    ap.add_argument("--ae-channels", type=int, default=AE["channels"], help="the autoencoder's first-level width (genflow: flow.model.autoencoder.channels)")
    ap.add_argument("--upsample", choices=["transposed", "nearest"], default="transposed", help="the decoder's upsampling (genflow: flow.model.autoencoder.upsample)")
    ap.add_argument("--guidance", type=float, default=1.0, help="classifier-free guidance scale of the generated flow (genflow: flow.model.guidance; 1: the conditional branch alone)")
    ap.add_argument("--count", action="store_true", help="print the parameter counts and exit")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    global USE_SDPA
    USE_SDPA = args.sdpa
    AE["upsample"] = args.upsample
    AE["channels"] = args.ae_channels
    print_counts()
    if args.count:
        return
    torch.manual_seed(0)
    np.random.seed(0)
    scheduler, cond = Scheduler(), bench_condition()
    attention = "sdpa" if args.sdpa else "explicit"
    for r in range(args.rounds):
        print(f"pytorch {torch.__version__}, {args.threads} threads, {attention} attention, {args.steps} steps per stage, round {r + 1} of {args.rounds}")
        print(f"{'config':<11} {'stage':<8} {'batch':>5} {'steps/s':>10}", flush=True)
        for stage in [s for s in ("vae", "spatial", "motion", "joint") if s in args.stages]:
            b, rate = bench_vae(args.steps, args.warmup) if stage == "vae" else bench_denoiser(stage, args.steps, args.warmup, scheduler, cond)
            print(f"{'quickstart':<11} {stage:<8} {b:>5} {rate:>10.3f}", flush=True)
        if "generate" in args.stages:
            secs = bench_generate(args.warmup, scheduler, cond, args.guidance)
            print(f"quickstart: {secs:.2f} s per generated flow (DDIM)", flush=True)


if __name__ == "__main__":
    main()
