"""Counter-based random numbers: the hash against plain-integer lowbias32, its continuation, and the draws."""

from __future__ import annotations

import math

import torch

from hsuav_torch.counter_rng import hash32, normal, uniform

M32 = 0xFFFFFFFF


def _lowbias32(x: int) -> int:
    """Chris Wellons' lowbias32 (github.com/skeeto/hash-prospector), in Python integers."""
    x ^= x >> 16
    x = (x * 0x7FEB352D) & M32
    x ^= x >> 15
    x = (x * 0x846CA68B) & M32
    return x ^ (x >> 16)


def _hash(*keys: int) -> int:
    """hash32's scheme in Python integers: each key's low and high 32 bits mixed in, then the golden-ratio offset."""
    h = None
    for k in keys:
        for part in (k & M32, k >> 32):
            h = _lowbias32(part if h is None else (h ^ part) & M32)
            h = _lowbias32((h + 0x9E3779B9) & M32)
    return h


KEYS = [(0,), (1, 2), (7, 24, 3_141_592_653, 2_000_000, 11), (2**40 + 5, 0, 1), (2**63 - 1, 2**32 - 1)]


def test_the_hash_is_lowbias32_of_the_keys_halves() -> None:
    for keys in KEYS:
        assert hash32(*keys).item() == _hash(*keys), keys
    env = torch.arange(5, dtype=torch.int64)  # a tensor key broadcasts: one hash per environment
    assert hash32(7, env, 3).tolist() == [_hash(7, e, 3) for e in range(5)]


def test_a_hash_continues_from_the_hash_of_its_first_keys() -> None:
    env, t, ch = torch.arange(4).unsqueeze(-1), torch.tensor(2_000_000), torch.arange(12)
    start = hash32(9, env, 5)
    assert torch.equal(hash32(9, env, 5, t, ch), hash32(t, ch, start=start))
    assert torch.equal(uniform(9, env, 5, t, ch), uniform(t, ch, start=start))
    assert torch.equal(normal(9, env, 5, t, ch), normal(t, ch, start=start))


def test_normals_are_box_muller_of_the_uniforms_at_the_keys_and_0_and_1() -> None:
    env = torch.arange(1000, dtype=torch.int64)
    u1, u2 = uniform(3, env, 0), uniform(3, env, 1)
    z = normal(3, env)
    torch.testing.assert_close(z, torch.sqrt(-2.0 * torch.log(u1)) * torch.cos(2.0 * math.pi * u2), rtol=0, atol=0)
    assert ((u1 > 0) & (u1 < 1)).all() and abs(z.mean().item()) < 0.1 and abs(z.std().item() - 1.0) < 0.1
