"""The sensor unit's draw in NumPy (the Python counterpart of ``sensor.c``/``philox.h``): the
readings the FMU gives for a truth series, bit for bit up to libm's log/cos rounding. Used by the
tests and to write the cross-check reference (``<Model>_ref.csv``) independently of the binary."""

from __future__ import annotations

import math

import numpy as np

M0, M1, W0, W1 = 0xD2511F53, 0xCD9E8D57, 0x9E3779B9, 0xBB67AE85
KEY_TAG = 0x4C47  # the key's second word ("LG")


def philox4x32_10(ctr: np.ndarray, key: np.ndarray) -> np.ndarray:
    """Philox4x32-10 of (…, 4) counters under (…, 2) keys (uint64 arithmetic on 32-bit words)."""
    c = [np.asarray(ctr[..., j], np.uint64) for j in range(4)]
    k0, k1 = np.asarray(key[..., 0], np.uint64), np.asarray(key[..., 1], np.uint64)
    mask = np.uint64(0xFFFFFFFF)
    for r in range(10):
        if r:
            k0, k1 = (k0 + np.uint64(W0)) & mask, (k1 + np.uint64(W1)) & mask
        p0, p1 = np.uint64(M0) * c[0], np.uint64(M1) * c[2]
        c = [(p1 >> np.uint64(32)) ^ c[1] ^ k0, p1 & mask, (p0 >> np.uint64(32)) ^ c[3] ^ k1, p0 & mask]
    return np.stack(c, axis=-1)


def readings(truth: np.ndarray, cp_std, noise_variance: float = 1e-4, bias: float = 0.0, dropout: float = 0.0,
             seed: int = 1) -> np.ndarray:
    """Readings of ``truth`` (K, n): row k is what doStep number k (from 0) samples. Counter
    (k_lo, k_hi, i, 0), key (seed, KEY_TAG); z = √(−2 ln u1)·cos(2π u2) with u1 = (53 bits of
    words 0–1 + 1)·2⁻⁵³, u2 = word 2·2⁻³²; dropped (NaN) where word 3·2⁻³² < dropout."""
    truth = np.asarray(truth, float)
    steps, n = truth.shape
    k, i = np.meshgrid(np.arange(steps, dtype=np.uint64), np.arange(n, dtype=np.uint64), indexing="ij")
    ctr = np.stack([k & np.uint64(0xFFFFFFFF), k >> np.uint64(32), i, np.zeros_like(k)], axis=-1)
    w = philox4x32_10(ctr, np.broadcast_to(np.array([seed, KEY_TAG], np.uint64), (*k.shape, 2)))
    m = ((w[..., 0] << np.uint64(21)) ^ (w[..., 1] >> np.uint64(11))) & np.uint64((1 << 53) - 1)
    u1 = (m + np.uint64(1)).astype(float) * 2.0**-53
    u2 = w[..., 2].astype(float) * 2.0**-32
    z = np.sqrt(-2.0 * np.log(u1)) * np.cos(2 * math.pi * u2)
    out = truth + bias + math.sqrt(noise_variance) * np.asarray(cp_std, float) * z
    out[w[..., 3].astype(float) * 2.0**-32 < dropout] = np.nan
    return out
