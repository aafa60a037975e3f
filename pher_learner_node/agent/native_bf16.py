"""Does this CPU multiply bf16 natively? The question behind ``ddpg.matmul_precision``'s default, without torch.

oneDNN (torch's CPU GEMMs for bf16) builds bf16 primitives wherever it has bf16 *data type support*: on x86
that is any AVX-512 core (``avx512_core``: Skylake-SP and later) or AVX2-VNNI-2, and torch's
``torch.ops.mkldnn._is_mkldnn_bf16_supported()`` reports exactly that. Only two x86 extensions compute bf16
products in hardware, though:

- ``avx512_bf16`` (``vdpbf16ps``: Cooper Lake, Sapphire Rapids, Zen 4 and later), and
- ``amx_bf16`` (AMX tiles: Sapphire Rapids and later).

Elsewhere oneDNN emulates the bf16 dot products with fp32 arithmetic plus conversions, which is slower than
plain fp32: 30-60x on an AVX2-only AMD EPYC (docs/performance.md), several times on AVX-512
cores without AVX512-BF16. So the default precision asks for the flags, not for torch's answer, and the
check reads ``/proc/cpuinfo`` (Linux, x86-64), so that choosing a default never loads torch: run_stack's
supervisor resolves its learner config without it. On any other platform it falls back to torch's answer.
"""

from __future__ import annotations

import functools
import platform
from collections.abc import Iterable
from pathlib import Path

NATIVE_BF16_FLAGS = frozenset({"avx512_bf16", "amx_bf16"})
"""The x86 CPU flags (``/proc/cpuinfo`` names) of hardware bf16 products."""

CPUINFO = Path("/proc/cpuinfo")


def cpu_flags(cpuinfo: str) -> frozenset[str] | None:
    """The x86 ``flags`` of the first processor in a ``/proc/cpuinfo`` text; None if it lists none."""
    for line in cpuinfo.splitlines():
        key, _, value = line.partition(":")
        if key.strip() == "flags":
            return frozenset(value.split())
    return None


def has_native_bf16(flags: Iterable[str]) -> bool:
    """True when the flags include AVX512-BF16 or AMX-BF16."""
    return not NATIVE_BF16_FLAGS.isdisjoint(flags)


@functools.cache
def native_bf16() -> bool:
    """This CPU's answer: from ``/proc/cpuinfo`` on x86-64 Linux, else from torch (imported only then)."""
    if platform.machine().lower() in ("x86_64", "amd64"):
        try:
            flags = cpu_flags(CPUINFO.read_text())
        except OSError:
            flags = None
        if flags is not None:
            return has_native_bf16(flags)
    return bf16_supported()  # torch's answer (aarch64: its BF16 extension)


@functools.cache
def bf16_supported() -> bool:
    """True where oneDNN builds bf16 primitives on this CPU: any AVX-512 core or AVX2-VNNI-2 on x86, natively
    (AVX512-BF16, AMX) or emulated. Whether bf16 is *native*, and so the faster default, is :func:`native_bf16`'s
    question. Imports torch (the rest of this module does not, so that the config can import it)."""
    import torch

    return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
