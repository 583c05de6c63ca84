"""Architectures shared by every method: observation encoders and trunks.

Every method uses the same network for a given architecture; only the output size
(and whether an action and a denoising timestep are inputs) differs. The observation
is encoded once (``encode``) and the head (``head``) can then run many times on that
context: this keeps diffusion sampling (T head calls) and energy-based inference
(thousands of candidate actions) cheap.

Observation shapes: ``(d,)`` a vector, ``(k, d)`` a history of k vectors, ``(c, h, w)``
an image, ``(k, c, h, w)`` a history of k images. Each step of a vector history goes through
the same encoder; MLP Sieve concatenates the embeddings, the transformer makes one
token of each. A pixel history goes through its encoder whole (the paper's CSGO encoders:
the frames stacked into one CNN, or ResNet-18 per frame joined by two convolutions) and
gives one embedding.
"""

from __future__ import annotations

import functools
import math
import weakref
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import torch
from torch import nn
from torch.nn import functional as F

from harness.config import option

ARCHS = ("basic_mlp", "mlp_sieve", "transformer")
ENCODERS = ("auto", "mlp", "cnn", "resnet18")
#: the encoders that load a local weights file (`--encoder-weights`)
PRETRAINED_ENCODERS = ("resnet18",)
HIDDEN = 512
EMBED = 128
TF_DIM, TF_HEADS, TF_BLOCKS = 64, 16, 4
SIEVE_BLOCKS = ("batchnorm", "plain")
T_ENCODERS = ("sin_mlp", "embedding")
TF_NORMS = ("layer_pre", "batch_post")
TF_READOUTS = ("all", "last")


ACTION_SCALINGS = ("zscore", "none", "box01", "minmax")


@dataclass(frozen=True)
class NetConfig:
    """Network choices the paper leaves open, shared by every method (each method's config extends it).

    Defaults follow the paper, then the official code (microsoft/Imitating-Human-Behaviour-w-Diffusion)
    where the paper is silent; README, "Where the paper is silent", lists each with its source."""

    sieve_block: str = option("batchnorm", "MLP Sieve hidden layers: batchnorm (Linear, BatchNorm1d, "
                                           "GELU; each residual sum scaled by 1/sqrt(2): the official code) "
                                           "or plain (Linear, GELU, unscaled residuals)")
    t_encoder: str = option("sin_mlp", "timestep encoder: sin_mlp (Linear(1, 128) of tau/T, sin, Linear: the "
                                       "paper's 'sinusoidal activations', as the official code) or embedding "
                                       "(a fixed-frequency sinusoidal embedding of tau, then Linear, "
                                       "LeakyReLU, Linear)")
    tf_head_dim: int = option(0, "transformer attention head size: 0 = width / heads (4: a standard encoder "
                                 "block, the paper) or e.g. 64 (the official code projects q, k, v to "
                                 "16 x 64)")
    tf_norm: str = option("layer_pre", "transformer normalisation: layer_pre (LayerNorm before attention "
                                       "and MLP) or batch_post (BatchNorm1d after each residual sum: the "
                                       "official code)")
    tf_readout: str = option("all", "transformer output read from: all (every token's final state, "
                                    "concatenated: the official code) or last (the last token's)")
    action_scaling: str = option("zscore", "how actions are scaled for the model: zscore (each dimension to "
                                           "mean 0, sd 1), none (as the env gives them), box01 (the env's "
                                           "action box onto [0, 1]: the official code's kind) or minmax (the "
                                           "data's range onto [-1, 1])")
    ema_decay: float = option(0.0, "exponential moving average of the weights, used for sampling, "
                                   "validation and checkpoints (e.g. 0.999; 0: off, the paper)")

    def __post_init__(self) -> None:
        for name, valid in (("sieve_block", SIEVE_BLOCKS), ("t_encoder", T_ENCODERS), ("tf_norm", TF_NORMS),
                            ("tf_readout", TF_READOUTS)):
            if getattr(self, name) not in valid:
                raise ValueError(f"{name} must be one of {', '.join(valid)}, not {getattr(self, name)!r}")
        if self.tf_head_dim < 0:
            raise ValueError(f"tf_head_dim must be 0 (width / heads) or positive, not {self.tf_head_dim}")
        if self.action_scaling not in ACTION_SCALINGS:
            raise ValueError(f"action_scaling must be one of {', '.join(ACTION_SCALINGS)}, not "
                             f"{self.action_scaling!r}")
        if not 0 <= self.ema_decay < 1:
            raise ValueError(f"ema_decay must be in [0, 1) (0: off), not {self.ema_decay}")


def net_config(config: object) -> NetConfig:
    """The network choices of a method config (the defaults for a config that does not extend NetConfig)."""
    if isinstance(config, NetConfig):
        return NetConfig(**{f: getattr(config, f) for f in NetConfig.__dataclass_fields__})
    return NetConfig()


def sinusoidal(t: torch.Tensor, dim: int, max_period: float = 1000.0) -> torch.Tensor:
    """Sinusoidal embedding of (possibly fractional) timesteps, shape (B, dim)."""
    half = dim // 2
    freqs = torch.exp(-math.log(max_period) * torch.arange(half, dtype=torch.float32, device=t.device) / half)
    args = t.float().reshape(-1, 1) * freqs.reshape(1, -1)
    return torch.cat([torch.sin(args), torch.cos(args)], dim=-1)


def drop_context(ctx: torch.Tensor, p: float, gen: torch.Generator) -> torch.Tensor:
    """Zero each row's observation context with probability p (classifier-free guidance training)."""
    keep = (torch.rand(len(ctx), generator=gen) >= p).float()
    return ctx * keep.reshape(-1, *([1] * (ctx.dim() - 1)))


def _pixels(obs: torch.Tensor) -> torch.Tensor:
    return obs.float() / 255.0 - 0.5 if obs.dtype == torch.uint8 else obs.float()


#: a random odd int64 per 8 bytes of a row: the hash of ``distinct_rows`` (fixed, so runs repeat)
_ROW_HASH = torch.randint(-(2**62), 2**62, (1 << 16,), generator=torch.Generator().manual_seed(0)) | 1


def distinct_rows(obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor] | None:
    """For a batch of uint8 observations with repeated rows: (the index of each distinct row's first copy,
    each row's position among those), so that ``obs[first][inverse]`` is ``obs``; None when every row is
    distinct or the rows cannot be hashed cheaply. Rows are hashed as int64 words (wrapping sums of
    products with fixed random odd numbers), and every row is checked equal to the copy it maps to, so a
    hash collision falls back to None, never to a wrong gather."""
    b = obs.shape[0]
    flat = obs.reshape(b, -1)
    if flat.shape[1] % 8 or flat.shape[1] // 8 > len(_ROW_HASH) or not flat.is_contiguous():
        return None
    words = flat.view(torch.int64)
    h = (words * _ROW_HASH[: words.shape[1]].to(words.device)).sum(1)
    uniq, inverse = torch.unique(h, return_inverse=True)
    if len(uniq) == b:
        return None
    first = torch.full((len(uniq),), b, dtype=torch.long, device=obs.device).scatter_reduce_(
        0, inverse, torch.arange(b, device=obs.device), "amin")
    if not torch.equal(words[first][inverse], words):
        return None
    return first, inverse


class StackedCNN(nn.Module):
    """The paper's lightweight 6-layer CNN over the frames of a history stacked as channels (uint8 in):
    (B, k, c, h, w) -> (B, out_dim). Three strided and three plain 3x3 convolutions, then a linear layer
    over the flattened map, which keeps where things are in the view (an aim point's offset from the
    crosshair); about 0.1 GFLOP a window at 96 x 54."""

    def __init__(self, history: int, image_shape: tuple[int, ...], out_dim: int) -> None:
        super().__init__()
        c, h, w = image_shape
        layers: list[nn.Module] = []
        width = history * c
        for out, stride in ((32, 2), (32, 1), (64, 2), (64, 1), (128, 2), (128, 1)):
            layers += [nn.Conv2d(width, out, 3, stride=stride, padding=1), nn.GELU()]
            width = out
        self.conv = nn.Sequential(*layers, nn.Flatten())
        with torch.no_grad():
            n = self.conv(torch.zeros(1, history * c, h, w)).shape[-1]
        self.fc = nn.Linear(n, out_dim)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.fc(self.conv(_pixels(obs).flatten(1, 2)))


class BasicBlock(nn.Module):
    """ResNet's basic block, with torchvision's parameter names (conv1, bn1, conv2, bn2, downsample)."""

    def __init__(self, inplanes: int, planes: int, stride: int = 1) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(inplanes, planes, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(planes)
        self.conv2 = nn.Conv2d(planes, planes, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(planes)
        self.downsample = (nn.Sequential(nn.Conv2d(inplanes, planes, 1, stride, bias=False),
                                         nn.BatchNorm2d(planes))
                           if stride != 1 or inplanes != planes else None)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = F.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return F.relu(out + (x if self.downsample is None else self.downsample(x)))


class ResNet18Trunk(nn.Module):
    """ResNet-18 up to its last block (no pooling, no classifier), built here with torchvision's module
    and parameter names, so that a local torchvision ImageNet state dict loads into it (its ``fc.*``
    left out). torchvision itself is not used: its wheels here are CUDA builds whose operators fail to
    load beside the CPU torch."""

    def __init__(self) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(3, 64, 7, 2, 3, bias=False)
        self.bn1 = nn.BatchNorm2d(64)
        self.maxpool = nn.MaxPool2d(3, 2, 1)
        widths, inplanes = (64, 128, 256, 512), 64
        for i, planes in enumerate(widths, 1):
            stride = 1 if i == 1 else 2
            setattr(self, f"layer{i}",
                    nn.Sequential(BasicBlock(inplanes, planes, stride), BasicBlock(planes, planes)))
            inplanes = planes

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.maxpool(F.relu(self.bn1(self.conv1(x))))
        return self.layer4(self.layer3(self.layer2(self.layer1(x))))

    def load_weights(self, path: Path) -> None:
        """Load a torchvision ``resnet18`` state dict from a local file (nothing is downloaded)."""
        if not path.is_file():
            raise FileNotFoundError(f"--encoder-weights: no such file {path}")
        state = torch.load(path, map_location="cpu", weights_only=True)
        state = {k: v for k, v in state.items() if not k.startswith("fc.")}
        missing, unexpected = self.load_state_dict(state, strict=False)
        if missing or unexpected:
            raise ValueError(f"--encoder-weights {path}: not a torchvision resnet18 state dict "
                             f"(missing {missing[:3]}, unexpected {unexpected[:3]})")


#: ImageNet's channel statistics, the input scaling of pretrained ResNet weights
IMAGENET_MEAN, IMAGENET_STD = (0.485, 0.456, 0.406), (0.229, 0.224, 0.225)


class ResNet18(nn.Module):
    """The paper's ResNet encoder: ResNet-18 on each frame of the history independently, the k feature
    maps concatenated, two plain 3x3 convolutions, average pooling, a ``out_dim`` embedding:
    (B, k, 3, h, w) -> (B, out_dim). ImageNet weights load from a local file (``--encoder-weights``);
    without one the trunk starts from random weights."""

    def __init__(self, history: int, image_shape: tuple[int, ...], out_dim: int, weights: str = "") -> None:
        super().__init__()
        if image_shape[0] != 3:
            raise ValueError(f"the resnet18 encoder needs RGB frames (3, h, w), not {image_shape}")
        self.trunk = ResNet18Trunk()
        if weights:
            self.trunk.load_weights(Path(weights))
        self.head = nn.Sequential(nn.Conv2d(512 * history, 256, 3, padding=1), nn.ReLU(),
                                  nn.Conv2d(256, out_dim, 3, padding=1), nn.AdaptiveAvgPool2d(1),
                                  nn.Flatten())
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).reshape(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).reshape(1, 3, 1, 1), persistent=False)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        b, k = obs.shape[:2]
        x = (_pixels(obs).flatten(0, 1) + 0.5 - self.mean) / self.std  # (B k, 3, h, w) in ImageNet units
        maps = self.trunk(x)
        return self.head(maps.reshape(b, k * maps.shape[1], *maps.shape[2:]))


class VectorEmbed(nn.Module):
    """Vector observation embedding: one hidden layer of 128 with leaky ReLU (the paper's appendix)."""

    def __init__(self, in_dim: int, out_dim: int) -> None:
        super().__init__()
        self.net = nn.Sequential(nn.Linear(in_dim, EMBED), nn.LeakyReLU(), nn.Linear(EMBED, out_dim))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(obs.float().flatten(1))


def split_history(obs_shape: tuple[int, ...]) -> tuple[int, tuple[int, ...]]:
    """(history length k, shape of one observation)."""
    if len(obs_shape) in (2, 4):
        return obs_shape[0], tuple(obs_shape[1:])
    return 1, tuple(obs_shape)


def is_image(step_shape: tuple[int, ...]) -> bool:
    return len(step_shape) == 3


def make_encoder(kind: str, step_shape: tuple[int, ...], out_dim: int, weights: str = "",
                 history: int = 1) -> nn.Module:
    """An encoder of one step (``mlp``: (B, *step_shape) in) or of a whole pixel history (``cnn``,
    ``resnet18``: (B, history, c, h, w) in); both give (B, out_dim)."""
    if kind not in ENCODERS:
        raise ValueError(f"unknown encoder {kind!r}; valid encoders: {', '.join(ENCODERS)}")
    kind = resolve_encoder(kind, step_shape)
    if kind == "mlp":
        return VectorEmbed(math.prod(step_shape), out_dim)
    if not is_image(step_shape):
        raise ValueError(f"encoder {kind} needs image observations (c, h, w), not {step_shape}")
    return (StackedCNN(history, step_shape, out_dim) if kind == "cnn"
            else ResNet18(history, step_shape, out_dim, weights))


def resolve_encoder(kind: str, step_shape: tuple[int, ...]) -> str:
    """``auto``: the CNN for images, the MLP for vectors."""
    if kind == "auto":
        return "cnn" if is_image(step_shape) else "mlp"
    return kind


#: encoders that take a whole history of frames at once and give one embedding of it
HISTORY_ENCODERS = ("cnn", "resnet18")


class Sin(nn.Module):
    """sin as an activation (the timestep encoder's 'sinusoidal activations')."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.sin(x)


#: a transformer's head compiled for training (Network.compile_head), kept outside the module: a copy of the
#: network (the EMA's) or its pickle never carries it
_COMPILED_HEADS: weakref.WeakKeyDictionary[nn.Module, Callable[..., torch.Tensor]] = (
    weakref.WeakKeyDictionary())


class EncoderBlock(nn.Module):
    """A transformer encoder block: multi-head self-attention and a GELU MLP (4x width), each with a
    residual; normalised before each (``layer_pre``) or after each residual sum by BatchNorm1d over the
    features of every token (``batch_post``, the official code's). ``head_dim`` x ``heads`` is the
    width q, k and v are projected to (standard: the model width)."""

    def __init__(self, dim: int, heads: int, head_dim: int, norm: str) -> None:
        super().__init__()
        self.heads, self.head_dim, self.pre = heads, head_dim, norm == "layer_pre"
        inner = heads * head_dim
        self.qkv = nn.Linear(dim, 3 * inner)
        self.proj = nn.Linear(inner, dim)
        self.mlp = nn.Sequential(nn.Linear(dim, 4 * dim), nn.GELU(), nn.Linear(4 * dim, dim))
        make = (lambda: nn.LayerNorm(dim)) if self.pre else (lambda: nn.BatchNorm1d(dim))
        self.norm1, self.norm2 = make(), make()
        # (inner, heads) of 0 and 1: a product of q and k features times it sums each head's (a constant:
        # not in the state dict)
        self.register_buffer("head_sum", torch.repeat_interleave(torch.eye(heads), head_dim, dim=0),
                             persistent=False)

    def _norm(self, norm: nn.Module, x: torch.Tensor) -> torch.Tensor:
        return norm(x) if self.pre else norm(x.reshape(-1, x.shape[-1])).reshape(x.shape)

    def attend(self, x: torch.Tensor) -> torch.Tensor:
        """softmax(q k^T / sqrt(d)) v per head, over every pair of tokens at once: with a few tokens and
        heads of 4 features, many tiny batched matrix products (and PyTorch's fused kernel) cost more than
        one elementwise product over (batch, query, key, feature) whose per-head sums are one matrix
        product with ``head_sum``; the same function."""
        inner = self.heads * self.head_dim
        if torch.compiler.is_compiling():
            return self.proj(self._attend_fused(x))
        # contiguous (b, n, inner) each: the products below run faster on them than on views of qkv
        q, k, v = (t.contiguous() for t in self.qkv(x).split(inner, dim=-1))
        head_sum = self.head_sum.to(x.dtype)
        scores = (q.unsqueeze(2) * (k * self.head_dim ** -0.5).unsqueeze(1)) @ head_sum  # (b, query, key, h)
        weights = scores.softmax(2) @ head_sum.T  # each head's weight on each of its features
        return self.proj((weights * v.unsqueeze(1)).sum(2))

    def _attend_fused(self, x: torch.Tensor) -> torch.Tensor:
        """``attend``'s core as products and per-head sums over (batch, query, key, head, feature): under
        ``torch.compile`` Inductor fuses them (and the softmax) into a few loops that never hold the pairwise
        products, where the matrix products of the eager form would stay separate calls."""
        b, n, _ = x.shape
        h, d = self.heads, self.head_dim
        q, k, v = self.qkv(x).split(h * d, dim=-1)
        scores = (q.reshape(b, n, 1, h, d) * (k * d ** -0.5).reshape(b, 1, n, h, d)).sum(-1)  # (b, n, n, h)
        return (scores.softmax(2).unsqueeze(-1) * v.reshape(b, 1, n, h, d)).sum(2).reshape(b, n, h * d)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.pre:
            x = x + self.attend(self.norm1(x))
            return x + self.mlp(self.norm2(x))
        x = self._norm(self.norm1, x + self.attend(x))
        return self._norm(self.norm2, x + self.mlp(x))


class Network(nn.Module):
    """An architecture with a method-specific output size.

    ``action_dim`` > 0 makes an action an input (diffusion's noisy action, an energy model's
    candidate); ``timestep`` adds the denoising timestep. With neither it is a plain
    observation -> output network (mse, mean_var, the classifiers).
    """

    def __init__(self, arch: str, obs_shape: tuple[int, ...], out_dim: int, action_dim: int = 0,
                 timestep: bool = False, n_timesteps: int = 1, encoder: str = "auto",
                 encoder_weights: str = "", net: NetConfig | None = None) -> None:
        super().__init__()
        self.cfg = net = net or NetConfig()
        if arch not in ARCHS:
            raise ValueError(f"unknown architecture {arch!r}; valid architectures: {', '.join(ARCHS)}")
        self.arch = arch
        self.action_dim = action_dim
        self.timestep = timestep and action_dim > 0
        self.n_timesteps = max(n_timesteps, 1)
        self.history, step_shape = split_history(tuple(obs_shape))
        self.step_shape = step_shape
        # a pixel history is encoded whole, into one embedding (one token)
        self.whole_history = is_image(step_shape) and resolve_encoder(encoder, step_shape) in HISTORY_ENCODERS
        #: observation embeddings the trunk gets: one per step of a vector history, one for a pixel history
        self.tokens = k = 1 if self.whole_history else self.history
        raw = action_dim + (1 if self.timestep else 0)  # raw inputs beside the context
        if arch == "basic_mlp":
            # Concatenate the inputs as they are: pixels need an encoder, vectors go in raw.
            raw_vectors = not is_image(step_shape) and encoder == "auto"
            self.obs_encoder = nn.Flatten() if raw_vectors else make_encoder(encoder, step_shape, EMBED,
                                                                               encoder_weights, self.history)
            ctx_dim = k * (math.prod(step_shape) if raw_vectors else EMBED)
            self.mlp = nn.Sequential(
                nn.Linear(ctx_dim + raw, HIDDEN), nn.GELU(), nn.Linear(HIDDEN, HIDDEN), nn.GELU(),
                nn.Linear(HIDDEN, HIDDEN), nn.GELU(), nn.Linear(HIDDEN, out_dim),
            )
            return
        self.obs_encoder = make_encoder(encoder, step_shape, EMBED, encoder_weights, self.history)
        if self.timestep:
            self.t_embed = (nn.Sequential(nn.Linear(1, EMBED, bias=False), Sin(), nn.Linear(EMBED, EMBED))
                            if net.t_encoder == "sin_mlp" else
                            nn.Sequential(nn.Linear(EMBED, EMBED), nn.LeakyReLU(), nn.Linear(EMBED, EMBED)))
        if action_dim:
            self.a_embed = nn.Sequential(nn.Linear(action_dim, EMBED), nn.LeakyReLU(),
                                         nn.Linear(EMBED, EMBED))
        if arch == "mlp_sieve":
            n_embed = k + (1 if self.timestep else 0) + (1 if action_dim else 0)
            self.l1 = nn.Linear(EMBED * n_embed, HIDDEN)
            self.l2 = nn.Linear(HIDDEN + raw, HIDDEN)
            self.l3 = nn.Linear(HIDDEN + raw, HIDDEN)
            self.out = nn.Linear(HIDDEN + raw, out_dim)
            self.act = nn.GELU()
            batchnorm = net.sieve_block == "batchnorm"
            self.norms = nn.ModuleList([nn.BatchNorm1d(HIDDEN) if batchnorm else nn.Identity()
                                        for _ in range(3)])
            self.res_scale = 1 / math.sqrt(2) if batchnorm else 1.0
        else:
            # the last token is the action (or an output query)
            n_tokens = k + (1 if self.timestep else 0) + 1
            self.to_token = nn.Linear(EMBED, TF_DIM)
            self.pos = nn.Parameter(torch.zeros(1, n_tokens, TF_DIM))
            nn.init.normal_(self.pos, std=0.02)
            if not action_dim:
                self.query = nn.Parameter(torch.zeros(1, 1, TF_DIM))
            head_dim = net.tf_head_dim or TF_DIM // TF_HEADS
            self.blocks = nn.Sequential(*(EncoderBlock(TF_DIM, TF_HEADS, head_dim, net.tf_norm)
                                          for _ in range(TF_BLOCKS)))
            self.norm = nn.LayerNorm(TF_DIM) if net.tf_norm == "layer_pre" else nn.Identity()
            self.out = nn.Linear(TF_DIM * (n_tokens if net.tf_readout == "all" else 1), out_dim)

    @property
    def head_compiled(self) -> bool:
        """Whether training steps run the compiled head (``compile_head``)."""
        return self in _COMPILED_HEADS

    def compile_head(self, on: bool) -> None:
        """Train the transformer with its head compiled (``torch.compile``: the timestep and action
        embeddings, the tokens, the encoder blocks and the readout, whose elementwise operators Inductor
        fuses; the GEMMs stay MKL's) or eager again (``on=False``). The compiled head serves training steps
        only (train mode, gradients on): validation, evaluation and sampling run eager. The same function:
        its losses match the eager head's to float rounding (test)."""
        if self.arch != "transformer":
            raise ValueError(f"only the transformer's head is compiled for training, not {self.arch}'s")
        _COMPILED_HEADS.pop(self, None)
        if on:
            # a fresh cache: each model traces anew (Inductor's on-disk cache keeps its kernels), so a process
            # that trains many models never meets dynamo's recompile limit, past which it would run eager
            torch._dynamo.reset()
            _COMPILED_HEADS[self] = torch.compile(self._head, dynamic=False)

    def encode(self, obs: torch.Tensor) -> torch.Tensor:
        """The observation context, computed once per observation: (B, k, e) or (B, e) for basic_mlp.

        Pixel observations that repeat within a batch (the claw's 7 images in a batch of 256) are encoded
        once each and gathered (``distinct_rows``): the same function, its gradient summed over the copies,
        at a fraction of the cost. Not while an encoder with batch norm trains (its statistics are the
        batch's)."""
        if obs.dtype == torch.uint8 and len(obs) > 1 and not (self.training and self._encoder_batchnorm):
            distinct = distinct_rows(obs)
            if distinct is not None:
                first, inverse = distinct
                return self._encode(obs[first])[inverse]
        return self._encode(obs)

    @functools.cached_property
    def _encoder_batchnorm(self) -> bool:
        return any(isinstance(m, nn.modules.batchnorm._BatchNorm) for m in self.obs_encoder.modules())

    def _encode(self, obs: torch.Tensor) -> torch.Tensor:
        b = obs.shape[0]
        if self.whole_history:
            emb = self.obs_encoder(obs.reshape(b, self.history, *self.step_shape)).unsqueeze(1)
        else:
            steps = obs.reshape(b * self.history, *self.step_shape)
            emb = self.obs_encoder(steps).reshape(b, self.history, -1)
        return emb.flatten(1) if self.arch == "basic_mlp" else emb

    def head(self, ctx: torch.Tensor, action: torch.Tensor | None = None,
             t: torch.Tensor | None = None) -> torch.Tensor:
        """Output from the context (and the action, and the integer timestep, where they are inputs),
        in float32 also under bfloat16 autocast, so that every loss is reduced in float32. A training step of
        a head compiled for training (``compile_head``) runs compiled."""
        compiled = _COMPILED_HEADS.get(self)
        if compiled is not None and self.training and torch.is_grad_enabled():
            return compiled(ctx, action, t).float()
        return self._head(ctx, action, t).float()

    def _head(self, ctx: torch.Tensor, action: torch.Tensor | None, t: torch.Tensor | None) -> torch.Tensor:
        raws = []
        if self.action_dim:
            assert action is not None, "this network takes an action"
            raws.append(action)
        if self.timestep:
            assert t is not None, "this network takes a timestep"
            raws.insert(0, (t.float() / self.n_timesteps).reshape(-1, 1))
        if self.arch == "basic_mlp":
            return self.mlp(torch.cat([ctx, *raws], dim=-1))
        embeds = [ctx[:, i] for i in range(ctx.shape[1])]
        if self.timestep:
            embeds.append(self.t_embedding(t))
        if self.action_dim:
            embeds.append(self.a_embed(action))
        if self.arch == "mlp_sieve":
            raw = torch.cat(raws, dim=-1) if raws else None

            def join(h: torch.Tensor) -> torch.Tensor:
                # in h's dtype: a float32 raw would promote the join to float32 under bfloat16 autocast
                # and cost two full-size casts per layer
                return h if raw is None else torch.cat([h, raw.to(h.dtype)], dim=-1)

            n1, n2, n3 = self.norms
            h = self.act(n1(self.l1(torch.cat(embeds, dim=-1))))
            h = (h + self.act(n2(self.l2(join(h))))) * self.res_scale
            h = (h + self.act(n3(self.l3(join(h))))) * self.res_scale
            return self.out(join(h))
        tokens = self.to_token(torch.stack(embeds, dim=1))
        if not self.action_dim:
            tokens = torch.cat([tokens, self.query.expand(len(tokens), -1, -1)], dim=1)
        h = self.norm(self.blocks(tokens + self.pos))
        return self.out(h.flatten(1) if self.cfg.tf_readout == "all" else h[:, -1])

    def t_embedding(self, t: torch.Tensor) -> torch.Tensor:
        """The embedding of integer timesteps t (B,): of tau / T, or of its sinusoidal features."""
        t_in = ((t.float() / self.n_timesteps).reshape(-1, 1) if self.cfg.t_encoder == "sin_mlp"
                else sinusoidal(t, EMBED))
        return self.t_embed(t_in)

    def forward(self, obs: torch.Tensor, action: torch.Tensor | None = None,
                t: torch.Tensor | None = None) -> torch.Tensor:
        return self.head(self.encode(obs), action, t)

    def denoiser(self) -> Denoiser:
        """This (eval-mode) network's head as a denoiser for sampling: folded where the architecture
        allows."""
        if self.arch == "mlp_sieve" and self.timestep and self.action_dim:
            return SieveDenoiser(self)
        return Denoiser(self)


class Denoiser:
    """A timestep-conditioned head for inference: ``context`` once per observation, then ``eps(c, a, tau)``
    per denoising step with a Python-int tau (its tensor made once per batch size). Any architecture."""

    def __init__(self, net: Network) -> None:
        self.net = net
        self._t: dict[tuple[int, int], torch.Tensor] = {}

    def context(self, ctx: torch.Tensor) -> torch.Tensor:
        return ctx

    def eps(self, c: torch.Tensor, a: torch.Tensor, tau: int) -> torch.Tensor:
        key = (len(a), tau)
        if key not in self._t:
            self._t[key] = torch.full((len(a),), tau, dtype=torch.long, device=a.device)
        return self.net.head(c, a, self._t[key])


class SieveDenoiser(Denoiser):
    """The MLP-sieve head rearranged for sampling, the same function in fewer operations: eval-mode BatchNorm
    folded into its Linear; the observation's share of the first layer computed once per observation
    (``context``) and the timestep's once per tau (a table); the action embedding's second Linear folded
    into the first layer (nothing nonlinear lies between them); each layer's raw inputs (tau / T, the
    action) as one small product."""

    def __init__(self, net: Network) -> None:
        super().__init__(net)
        with torch.no_grad():
            h, k, e = HIDDEN, net.tokens, EMBED
            (w1, b1), (w2, b2), (w3, b3) = (_fold(lin, norm) for lin, norm in zip(
                (net.l1, net.l2, net.l3), net.norms, strict=True))
            taus = torch.arange(net.n_timesteps + 1, device=w1.device)
            t_emb = net.t_embedding(taus)  # (T + 1, E); row 0 is never used
            w1_ctx, w1_t, w1_a = w1[:, : k * e], w1[:, k * e : (k + 1) * e], w1[:, (k + 1) * e :]
            a1, a2 = net.a_embed[0], net.a_embed[2]
            self.ctx_w, self.ctx_b = w1_ctx.t().contiguous(), b1
            self.a1_w, self.a1_b = a1.weight.t().contiguous(), a1.bias.clone()
            # W1a (A2 x + c2) = (W1a A2) x + W1a c2: one product from the leaky ReLU's output to the layer
            self.l1_w = (w1_a @ a2.weight).t().contiguous()
            frac = (taus.float() / net.n_timesteps).reshape(-1, 1)
            self.l1_t = t_emb @ w1_t.t() + a2.bias @ w1_a.t()  # (T + 1, H)
            # the raw inputs of layers 2, 3 and the output, [tau / T, a], as one (d, 2H + out) product
            outs = [(w2, b2), (w3, b3), (net.out.weight, net.out.bias)]
            self.raw_w = torch.cat([w[:, h + 1 :] for w, _ in outs], dim=0).t().contiguous()
            self.raw_t = torch.cat([frac * w[:, h] + b for w, b in outs], dim=1)  # (T + 1, 2H + out)
            self.h_w = [w[:, :h].t().contiguous() for w, _ in outs]
            self.split, self.res = (h, 2 * h), float(net.res_scale)

    def context(self, ctx: torch.Tensor) -> torch.Tensor:
        return torch.addmm(self.ctx_b, ctx.flatten(1), self.ctx_w)

    def eps(self, c: torch.Tensor, a: torch.Tensor, tau: int) -> torch.Tensor:
        raw = torch.addmm(self.raw_t[tau], a, self.raw_w)
        r2, r3, r_out = (raw[:, : self.split[0]], raw[:, self.split[0] : self.split[1]],
                         raw[:, self.split[1] :])
        x = F.leaky_relu(torch.addmm(self.a1_b, a, self.a1_w))
        h = F.gelu(torch.addmm(c + self.l1_t[tau], x, self.l1_w))
        h = (h + F.gelu(torch.addmm(r2, h, self.h_w[0]))).mul_(self.res)
        h = (h + F.gelu(torch.addmm(r3, h, self.h_w[1]))).mul_(self.res)
        return torch.addmm(r_out, h, self.h_w[2])


def _fold(lin: nn.Linear, norm: nn.Module) -> tuple[torch.Tensor, torch.Tensor]:
    """A Linear followed by an eval-mode BatchNorm1d (or Identity) as one (weight, bias)."""
    if not isinstance(norm, nn.BatchNorm1d):
        return lin.weight, lin.bias
    scale = norm.weight / torch.sqrt(norm.running_var + norm.eps)
    return lin.weight * scale[:, None], (lin.bias - norm.running_mean) * scale + norm.bias
