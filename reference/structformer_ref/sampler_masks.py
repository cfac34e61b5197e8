"""Counter-based dropout masks of the pose generator's samplers (contract §5).

Every mask value is a pure function of (seed, sample b, step s, feature j), so any
evaluation order gives the same bits.
"""

import numpy as np

_M64 = (1 << 64) - 1


def mix(z: int) -> int:
    z &= _M64
    z ^= z >> 30
    z = (z * 0xBF58476D1CE4E5B9) & _M64
    z ^= z >> 27
    z = (z * 0x94D049BB133111EB) & _M64
    return z ^ (z >> 31)


def uniform(seed: int, b: int, s: int, j: int) -> np.float32:
    counter = ((b << 40) | (s << 20) | j) & _M64
    return np.float32(mix((seed & _M64) ^ mix(counter)) >> 40) / np.float32(16777216.0)


def dropout_scale(seed: int, b: int, s: int, p: float, width: int = 256) -> np.ndarray:
    """Multipliers for one sampler application: 0 where dropped, 1/(1-p) where kept."""
    p32 = np.float32(p)
    keep_scale = np.float32(1.0) / (np.float32(1.0) - p32)
    out = np.zeros(width, dtype=np.float32)
    for j in range(width):
        if uniform(seed, b, s, j) >= p32:
            out[j] = keep_scale
    return out
