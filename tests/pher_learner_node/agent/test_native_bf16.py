"""native_bf16: hardware bf16 products (AVX512-BF16, AMX) from the CPU flags, without torch; the default
precision follows it, not torch's wider "oneDNN builds bf16 primitives" answer."""

from __future__ import annotations

import platform
import subprocess
import sys

import pytest

from pher_learner_node.agent.native_bf16 import CPUINFO, cpu_flags, has_native_bf16, native_bf16

AVX2_EPYC = "fpu sse sse2 avx avx2 fma bmi2"
SKYLAKE_SP = f"{AVX2_EPYC} avx512f avx512dq avx512cd avx512bw avx512vl"
ZEN4 = f"{SKYLAKE_SP} avx512_vnni avx512_bf16"
SAPPHIRE_RAPIDS = f"{SKYLAKE_SP} avx512_vnni avx512_bf16 amx_bf16 amx_tile amx_int8"


def cpuinfo(flags: str, processors: int = 2) -> str:
    block = (
        "processor\t: {n}\nvendor_id\t: GenuineIntel\nmodel name\t: Some CPU\nflags\t\t: {flags}\nbogomips\t: 4000\n\n"
    )
    return "".join(block.format(n=n, flags=flags) for n in range(processors))


def test_the_flags_are_read_from_the_first_processor() -> None:
    assert cpu_flags(cpuinfo(ZEN4)) == frozenset(ZEN4.split())
    assert cpu_flags("processor\t: 0\nFeatures\t: fp asimd bf16\n") is None  # aarch64 lists Features, not flags


def test_only_avx512_bf16_or_amx_count_as_native() -> None:
    """Only avx512_bf16 or amx_bf16 count as native, not torch's bf16 support: oneDNN supports bf16 on every
    AVX-512 core (Skylake-SP, Cascade Lake, Ice Lake) by emulation, slower than fp32, and a default chosen
    from torch's answer would run the learner update's GEMMs emulated there."""
    assert not has_native_bf16(cpu_flags(cpuinfo(AVX2_EPYC)) or ())
    assert not has_native_bf16(cpu_flags(cpuinfo(SKYLAKE_SP)) or ())
    assert has_native_bf16(cpu_flags(cpuinfo(ZEN4)) or ())
    assert has_native_bf16(cpu_flags(cpuinfo(SAPPHIRE_RAPIDS)) or ())


def test_this_cpu_native_bf16_implies_torchs_bf16_support() -> None:
    """Native bf16 needs oneDNN's bf16 primitives; and on this CPU the answer is its flags'."""
    from pher_learner_node.agent.native_bf16 import bf16_supported

    assert not native_bf16() or bf16_supported()
    if CPUINFO.is_file():
        flags = cpu_flags(CPUINFO.read_text())
        if flags is not None:
            assert native_bf16() is has_native_bf16(flags)


@pytest.mark.skipif(not CPUINFO.is_file() or platform.machine() != "x86_64", reason="x86-64 Linux reads the flags")
def test_the_default_precision_loads_no_torch() -> None:
    """run_stack's supervisor resolves the learner config (its default precision) and never needs torch."""
    script = "import sys\nfrom pher_learner_node.config import LearnerConfig\nLearnerConfig()\nprint('torch' in sys.modules)\n"
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, check=False)
    assert result.returncode == 0 and result.stdout.strip() == "False", result.stdout + result.stderr
