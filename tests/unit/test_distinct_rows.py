"""Repeated pixel observations are encoded once each: the same outputs and gradients as encoding every row."""

import numpy as np
import torch

from methods import nets
from methods.nets import Network, distinct_rows


def images(n_distinct: int, rows: int, seed: int = 0, shape=(3, 32, 32)) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    pool = torch.randint(0, 256, (n_distinct, *shape), dtype=torch.uint8, generator=g)
    return pool[torch.randint(0, n_distinct, (rows,), generator=g)]


def test_distinct_rows_maps_each_row_to_its_first_copy():
    obs = images(7, 256)
    first, inverse = distinct_rows(obs)
    assert len(first) == len(torch.unique(obs.reshape(256, -1), dim=0)) <= 7
    assert torch.equal(obs[first][inverse], obs)
    assert all(int(f) == int(np.flatnonzero((obs.reshape(256, -1) == obs[f].reshape(-1)).all(1).numpy())[0])
               for f in first)
    assert distinct_rows(images(256, 256, seed=1)[:64].unique(dim=0)) is None  # all distinct
    assert distinct_rows(torch.zeros(4, 3, 5, 5, dtype=torch.uint8)) is None  # 75 bytes: not whole words


def test_a_hash_collision_falls_back_to_encoding_every_row(monkeypatch):
    # with every word weighted 1 the hash is the words' sum: two rows with their words swapped collide
    monkeypatch.setattr(nets, "_ROW_HASH", torch.ones(1 << 16, dtype=torch.int64))
    row = torch.arange(16, dtype=torch.uint8)
    swapped = torch.cat([row[8:], row[:8]])
    assert distinct_rows(torch.stack([row, swapped, row])) is None


def test_encoding_repeats_once_gives_the_same_context_and_gradients():
    torch.manual_seed(0)
    net = Network("mlp_sieve", (1, 3, 32, 32), 2)  # the claw's shape: one 32 x 32 image a step, the CNN
    obs = images(7, 256)[:, None]
    calls = []
    net.obs_encoder.register_forward_hook(lambda mod, inp, out: calls.append(len(inp[0])))
    fast = net(obs)
    reference = net.head(net._encode(obs))
    assert calls[0] <= 7 and calls[1] == 256
    # the contexts differ by float rounding only (convolutions at another batch size: about 1e-8); the head's
    # batch norm over 7 distinct inputs divides by small deviations, so its outputs differ by up to about 1e-4
    first, inverse = distinct_rows(obs)
    torch.testing.assert_close(net._encode(obs[first])[inverse], net._encode(obs), rtol=0, atol=1e-7)
    torch.testing.assert_close(fast, reference, rtol=1e-3, atol=2e-4)
    # gradients with the head's batch norm on its running statistics (no amplification of the rounding)
    net.eval()
    grads = []
    for out in (net(obs), net.head(net._encode(obs))):
        net.zero_grad()
        out.pow(2).sum().backward()
        grads.append([p.grad.clone() for p in net.obs_encoder.parameters()])
    for a, b in zip(*grads, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5 * float(b.abs().max()))


def test_an_encoder_with_batch_norm_sees_the_whole_batch_while_it_trains():
    net = Network("mlp_sieve", (1, 3, 32, 32), 2, encoder="resnet18")
    obs = images(3, 12)[:, None]
    calls = []
    net.obs_encoder.register_forward_hook(lambda mod, inp, out: calls.append(len(inp[0])))
    net.train()
    net(obs)
    net.eval()
    with torch.no_grad():
        net(obs)
    assert calls == [12, 3]  # training: the batch's statistics; evaluating: running statistics, per row
