"""LZF decompression (the codec of PCD ``DATA binary_compressed``), compiled with numba.

A small reader of liblzf's format instead of a binding to it: numba is already a
dependency, the format is ~20 lines (a run of literals or a back reference per
control byte), and an error can name the byte at fault. Reference: liblzf's
``lzf_d.c`` (Marc Lehmann), which PCL's ``pcl::lzfDecompress`` copies.
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

from stereoloc_gym.errors import InvalidValueError

__all__ = ["LzfError", "lzf_decompress"]


class LzfError(InvalidValueError):
    """LZF data is corrupt: a literal run or a back reference leaves its buffer."""


@numba.njit(cache=True)
def _decompress(src: NDArray[np.uint8], dst: NDArray[np.uint8]) -> tuple[int, int]:
    """``(bytes written, 0)``, or ``(-1, position)`` of the control byte at fault."""
    ip, op = 0, 0
    n_in, n_out = src.size, dst.size
    while ip < n_in:
        start = ip
        ctrl = int(src[ip])
        ip += 1
        if ctrl < 32:
            run = ctrl + 1
            if op + run > n_out or ip + run > n_in:
                return -1, start
            for i in range(run):
                dst[op + i] = src[ip + i]
            op += run
            ip += run
        else:
            length = ctrl >> 5
            ref = op - ((ctrl & 0x1F) << 8) - 1
            if length == 7:
                if ip >= n_in:
                    return -1, start
                length += int(src[ip])
                ip += 1
            if ip >= n_in:
                return -1, start
            ref -= int(src[ip])
            ip += 1
            length += 2
            if ref < 0 or op + length > n_out:
                return -1, start
            for i in range(length):  # byte by byte: the reference may overlap the output
                dst[op + i] = dst[ref + i]
            op += length
    return op, 0


def lzf_decompress(data: bytes | NDArray[np.uint8], size: int) -> NDArray[np.uint8]:
    """Decompress LZF data of a known decompressed size.

    Args:
        data: the compressed bytes.
        size: the decompressed size, bytes.

    Returns:
        ``(size,) uint8``.

    Raises:
        LzfError: corrupt data (naming the offset of the control byte at fault) or a
            decompressed size other than ``size``.
    """
    src = np.frombuffer(data, dtype=np.uint8) if isinstance(data, bytes) else data
    dst = np.empty(size, dtype=np.uint8)
    n, at = _decompress(src, dst)
    if n < 0:
        raise LzfError(f"corrupt LZF data at compressed byte {at}")
    if n != size:
        raise LzfError(f"LZF data decompresses to {n} bytes, the header says {size}")
    return dst
