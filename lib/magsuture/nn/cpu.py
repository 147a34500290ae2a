"""What this CPU does natively, where it decides how to run the network.

bf16 autocast on a CPU without bf16 instructions is emulated and far slower than
fp32 (about 15 s against 1.2 s per training step of the ``fast`` preset on an
AVX2-only EPYC), so ``--amp`` uses it only where the CPU has AMX or AVX512-BF16.
"""

from __future__ import annotations

import functools
from pathlib import Path

__all__ = ["BF16_FLAGS", "cpu_flags", "native_bf16_flags", "has_native_bf16"]

BF16_FLAGS = ("amx_bf16", "avx512_bf16")
"""Linux /proc/cpuinfo flags of the instructions that run bf16 matrix work natively."""


@functools.lru_cache(maxsize=None)
def cpu_flags(cpuinfo: str = "/proc/cpuinfo") -> frozenset[str]:
    """The CPU's feature flags as Linux lists them (empty where there is no /proc/cpuinfo)."""
    try:
        text = Path(cpuinfo).read_text(errors="replace")
    except OSError:
        return frozenset()
    for line in text.splitlines():
        key, _, value = line.partition(":")
        if key.strip() in ("flags", "Features"):  # x86, ARM
            return frozenset(value.split())
    return frozenset()


def native_bf16_flags(flags: frozenset[str] | None = None) -> tuple[str, ...]:
    """Which of :data:`BF16_FLAGS` this CPU has (``flags`` overrides the CPU's, for tests)."""
    flags = cpu_flags() if flags is None else flags
    return tuple(f for f in BF16_FLAGS if f in flags)


def has_native_bf16(flags: frozenset[str] | None = None) -> bool:
    """Whether bf16 autocast on this CPU runs natively (AMX or AVX512-BF16), so is worth using."""
    return bool(native_bf16_flags(flags))
