"""Philox4x32-10 (Salmon et al. 2011) and the draw layout of kernels/philox.clh."""
from __future__ import annotations

import numpy as np

_M0, _M1 = np.uint64(0xD2511F53), np.uint64(0xCD9E8D57)
_W0, _W1 = np.uint32(0x9E3779B9), np.uint32(0xBB67AE85)
_LOW = np.uint64(0xFFFFFFFF)


def _mulhilo(m: np.uint64, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    p = m * x.astype(np.uint64)
    return (p >> np.uint64(32)).astype(np.uint32), (p & _LOW).astype(np.uint32)


def philox4x32_10(counter, key) -> np.ndarray:
    """Philox4x32 with 10 rounds. counter: (4, ...) uint32, key: (2, ...) uint32."""
    c = [np.asarray(w, dtype=np.uint32) for w in counter]
    k0, k1 = (np.asarray(w, dtype=np.uint32) for w in key)
    for rnd in range(10):
        if rnd:  # the Weyl key bumps wrap mod 2^32
            with np.errstate(over="ignore"):
                k0 = np.asarray(k0 + _W0, dtype=np.uint32)
                k1 = np.asarray(k1 + _W1, dtype=np.uint32)
        hi0, lo0 = _mulhilo(_M0, c[0])
        hi1, lo1 = _mulhilo(_M1, c[2])
        c = [hi1 ^ c[1] ^ k0, lo1, hi0 ^ c[3] ^ k1, lo0]
    return np.stack(np.broadcast_arrays(*c))


class DrawStream:
    """The uniforms of many paths at once: next() gives uniform j of every path."""

    def __init__(self, paths, seed: int, stream: int = 0, precision: str = "float"):
        paths = np.asarray(paths, dtype=np.uint64)
        self._ctr_lo = (paths & _LOW).astype(np.uint32)
        self._ctr_hi = (paths >> np.uint64(32)).astype(np.uint32)
        self._key = (np.uint32(seed & 0xFFFFFFFF), np.uint32((seed >> 32) & 0xFFFFFFFF))
        self._stream = np.uint32(stream)
        self._double = precision == "double"
        self._group = 0
        self._buf: list[np.ndarray] = []

    def _block(self, block: int) -> np.ndarray:
        ones = np.ones_like(self._ctr_lo)
        ctr = (self._ctr_lo, self._ctr_hi, ones * np.uint32(block), ones * self._stream)
        return philox4x32_10(ctr, self._key)

    def _refill(self) -> None:
        hi = self._block(2 * self._group)
        if self._double:
            lo = self._block(2 * self._group + 1)
            k = (hi.astype(np.uint64) << np.uint64(21)) | (lo >> np.uint32(11)).astype(np.uint64)
            self._buf = [(k[j] + np.uint64(1)).astype(np.float64) * 2.0 ** -53 for j in range(4)]
        else:
            self._buf = [((hi[j] >> np.uint32(8)) + np.uint32(1)).astype(np.float64) * 2.0 ** -24
                         for j in range(4)]
        self._group += 1

    def next(self) -> np.ndarray:
        if not self._buf:
            self._refill()
        return self._buf.pop(0)
