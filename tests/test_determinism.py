"""The CPU instruction set of torch's kernels is pinned when gcpo is imported (gcpo.determinism)."""

import subprocess
import sys

import pytest

from gcpo.determinism import PINNED_ISA, _has_avx2, pin_cpu_isa


def test_pin_sets_only_what_the_user_has_not_set():
    env = {"MKL_CBWR": "COMPATIBLE"}
    done = pin_cpu_isa(env)
    if not _has_avx2():
        assert done == {} and env == {"MKL_CBWR": "COMPATIBLE"}
        return
    assert env["MKL_CBWR"] == "COMPATIBLE" and "MKL_CBWR" not in done
    assert env["ATEN_CPU_CAPABILITY"] == "avx2" and env["ONEDNN_MAX_CPU_ISA"] == "AVX2"
    assert pin_cpu_isa({"GCPO_NATIVE_ISA": "1"}) == {}


def _capability(extra_env: dict) -> str:
    code = "import gcpo, torch; print(torch.backends.cpu.get_cpu_capability())"
    env = {k: v for k, v in __import__("os").environ.items() if k not in PINNED_ISA}
    out = subprocess.run([sys.executable, "-c", code], env={**env, **extra_env}, capture_output=True, text=True, check=True)
    return out.stdout.strip()


@pytest.mark.skipif(not _has_avx2(), reason="the pin applies to AVX2 CPUs")
def test_importing_gcpo_pins_torch_to_avx2():
    assert _capability({}) == "AVX2"
    native = _capability({"GCPO_NATIVE_ISA": "1"})
    assert native in {"AVX2", "AVX512", "AVX512_BF16", "AMX"} or native.startswith("AVX")
