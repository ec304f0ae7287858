"""Stable key-value sort shared by the kernels (voxel keys, grid cells, labels).

On CUDA this is CUB's radix sort (``wp.utils.radix_sort_pairs``). Warp's CPU
backend runs kernels on one thread, where a plain LSD radix sort with digits as
wide as the key range needs (``bits`` total, at most 14 bits per pass so the
histogram (64 KB) stays in L2) beats the generic 64-bit sort several times over. Both
are stable, so both devices give the same order.
"""

from __future__ import annotations

from typing import Any

from weldseam.kernels.device import warp

wp = warp()
wp.set_module_options({"enable_backward": False})  # forward-only kernels: half the code to compile

MAX_DIGIT_BITS = 14


@wp.func
def _count_digits(src: wp.array(dtype=wp.int64), hist: wp.array(dtype=wp.int32), shift: wp.int64, mask: wp.int64,
                  n: int):
    i = int(0)
    while i < n:
        d = int((src[i] >> shift) & mask)
        hist[d] = hist[d] + 1
        i += 1


@wp.func
def _scatter(src_keys: wp.array(dtype=wp.int64), src_values: wp.array(dtype=wp.int32),
             dst_keys: wp.array(dtype=wp.int64), dst_values: wp.array(dtype=wp.int32), hist: wp.array(dtype=wp.int32),
             shift: wp.int64, mask: wp.int64, n: int):
    # hist holds each digit's next output position (the exclusive prefix sum of the counts).
    i = int(0)
    while i < n:
        k = src_keys[i]
        d = int((k >> shift) & mask)
        dst = hist[d]
        hist[d] = dst + 1
        dst_keys[dst] = k
        dst_values[dst] = src_values[i]
        i += 1


@wp.kernel(enable_backward=False)
def _lsd_radix_sort_cpu(keys: wp.array(dtype=wp.int64), values: wp.array(dtype=wp.int32),
                        keys_tmp: wp.array(dtype=wp.int64), values_tmp: wp.array(dtype=wp.int32),
                        hist: wp.array(dtype=wp.int32), n: int, bits: int, digit_bits: int):
    # One thread: passes alternate between (keys, values) and the temporaries;
    # an odd pass count copies back at the end.
    passes = (bits + digit_bits - 1) // digit_bits
    for p in range(passes):
        shift = wp.int64(p * digit_bits)
        width = wp.min(digit_bits, bits - p * digit_bits)
        nb = 1 << width
        mask = wp.int64(nb - 1)
        b = int(0)
        while b < nb:
            hist[b] = 0
            b += 1
        if p % 2 == 0:
            _count_digits(keys, hist, shift, mask, n)
        else:
            _count_digits(keys_tmp, hist, shift, mask, n)
        total = int(0)
        b = int(0)
        while b < nb:
            c = hist[b]
            hist[b] = total
            total += c
            b += 1
        if p % 2 == 0:
            _scatter(keys, values, keys_tmp, values_tmp, hist, shift, mask, n)
        else:
            _scatter(keys_tmp, values_tmp, keys, values, hist, shift, mask, n)
    if passes % 2 == 1:
        i = int(0)
        while i < n:
            keys[i] = keys_tmp[i]
            values[i] = values_tmp[i]
            i += 1


def sort_pairs(cache: Any, keys: Any, values: Any, n: int, bits: int) -> None:
    """Sort ``keys[:n]`` (int64, all in ``[0, 2**bits)``) with ``values[:n]`` (int32), stably, in place.

    ``keys`` and ``values`` must hold ``2 * n`` elements (CUB's double buffer).
    """
    if n <= 1 or bits <= 0:
        return
    bits = min(int(bits), 64)
    if cache.device == "cpu":
        passes = -(-bits // MAX_DIGIT_BITS)
        digit_bits = -(-bits // passes)
        hist = cache.get("sort.hist", 1 << digit_bits, wp.int32)
        wp.launch(_lsd_radix_sort_cpu, dim=1, device="cpu",
                  inputs=[keys, values, keys[n:2 * n], values[n:2 * n], hist, n, bits, digit_bits])
    else:
        wp.utils.radix_sort_pairs(keys, values, n, 0, bits)


def bit_width(span: int) -> int:
    """Bits needed for values ``0 .. span`` inclusive."""
    return max(1, int(span).bit_length())
