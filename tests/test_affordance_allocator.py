"""allocator.keep_freed_memory: freed blocks stay mapped for the next tensor (glibc only).

Each case runs in a fresh interpreter: the thresholds are process-wide and glibc's own are dynamic,
so the test process's history would decide the outcome.
"""

import platform
import subprocess
import sys

import pytest

pytestmark = pytest.mark.skipif(
    platform.system() != "Linux" or platform.libc_ver()[0] != "glibc", reason="glibc's mallopt"
)

# Faults 24 MB in, frees it and prints how much of it is still resident (MB).
PROBE = """
import ctypes, os, sys
from pack_affordance.allocator import keep_freed_memory
if sys.argv[1] == "keep":
    assert keep_freed_memory() is True
libc = ctypes.CDLL("libc.so.6")
libc.malloc.restype = ctypes.c_void_p
page = os.sysconf("SC_PAGE_SIZE")
def resident():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * page
size = 24 << 20
block = libc.malloc(size)
ctypes.memset(block, 1, size)
touched = resident()
libc.free(ctypes.c_void_p(block))
print((resident() - touched + size) / 2**20)
"""


def still_resident(mode: str) -> float:
    out = subprocess.run([sys.executable, "-c", PROBE, mode], capture_output=True, text=True, check=True)
    return float(out.stdout.strip())


def test_freed_block_stays_resident_with_the_setting_and_not_without():
    assert still_resident("keep") > 20  # kept in the heap: the next block of that size reuses it
    assert still_resident("default") < 4  # glibc's default: an mmap block, unmapped on free


def test_setting_is_idempotent():
    from pack_affordance.allocator import keep_freed_memory

    assert keep_freed_memory() is True
    assert keep_freed_memory() is True
