"""glibc malloc settings for CPU inference and training: keep freed memory in the process.

Why: a dense prediction allocates and frees tensors of 1-16 MB some hundred times (the kernel
head's 16,384 x 64 blocks, the backbones' groups). glibc's defaults serve large blocks from mmap
and hand freed memory at the top of the heap back to the kernel once more than a trim threshold
(twice the largest freed mmap block, so a few tens of MB) is free; the next tensor of that size
then faults its pages in again, and the kernel zeroes each page first.
Raising both thresholds keeps that memory mapped and reused (PyTorch's CPU tuning guides reach
for jemalloc or tcmalloc through LD_PRELOAD for the same reason; mallopt needs no preload).
Measured on a 2-core AMD EPYC: in one process, interleaved, cold dense inference took 0.80x the
time it took with thresholds fixed where glibc's dynamic ones end up (16 and 32 MB), warm
0.95-0.98x; across processes (6 alternating pairs, the ratio to an sgemm probe in each) the median
was 4.75x the FLOP floor against 5.06x with glibc's own behaviour, so about 6 %, on a noisy host.
Training steps (`bench_affordance.py --steps 20` on generated data, 3 alternating pairs): 200-225
labelled trials/s against 189-210 (paired 1.06-1.16x), so `training.train` sets it on CPU too.
A trim threshold of 128 MB already reaches the plateau; 256 MB leaves room. The cost: up to that
much freed memory stays in the process's resident size. The values are the same to the bit either way.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import platform

M_TRIM_THRESHOLD = -1  # glibc's mallopt parameter numbers (malloc.h)
M_MMAP_THRESHOLD = -3
TRIM_THRESHOLD_BYTES = 256 << 20
# glibc's upper bound for the mmap threshold on 64-bit (HEAP_MAX_SIZE / 2); larger blocks (none in
# a prediction at the thesis's sizes) still come from mmap.
MMAP_THRESHOLD_BYTES = 32 << 20


def keep_freed_memory(trim_bytes: int = TRIM_THRESHOLD_BYTES, mmap_bytes: int = MMAP_THRESHOLD_BYTES) -> bool:
    """Set glibc's trim and mmap thresholds for this process; True when applied, False where the
    C library is not glibc (the call is then a no-op: musl, macOS, Windows). Idempotent."""
    if platform.system() != "Linux" or platform.libc_ver()[0] != "glibc":
        return False
    libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
    applied = libc.mallopt(M_MMAP_THRESHOLD, int(mmap_bytes)) == 1
    return libc.mallopt(M_TRIM_THRESHOLD, int(trim_bytes)) == 1 and applied
