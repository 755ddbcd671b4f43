"""The same bytes on different CPUs: pin the instruction set of torch's CPU kernels.

A run is bit-reproducible on one machine (one seed per stage, one thread per process). Across
machines, what differs is the code path the numerical libraries pick for the CPU at hand:
torch's own vectorised kernels (ATen: ``default``, ``avx2`` or ``avx512``), Intel MKL's BLAS
(sgemm in every linear layer) and oneDNN. An AVX-512 machine and an AVX2 machine then round the
same matrix products differently in the last bits, and over a training of millions of updates
those bits become different policies. (JSBSim, the PID demonstrators and the demonstration
sets they fly use none of these libraries' matrix kernels, so D^0 does not depend on the pin.)

:func:`pin_cpu_isa` asks all three libraries for their AVX2 code paths, which every x86-64 CPU
of the last decade has, so that an AVX-512 machine follows the arithmetic of an AVX2 one
(a machine whose libraries take yet another path, another vendor's CPU or another build, may
still round differently). It only sets what the
user has not set, and must run before torch executes its first operation (it runs when
:mod:`gcpo` is imported). ``GCPO_NATIVE_ISA=1`` skips it: the libraries then use the widest
path of the CPU (on AVX-512 machines somewhat different results, not better ones).
"""

from __future__ import annotations

import os
import sys
import warnings
from typing import Mapping

PINNED_ISA: Mapping[str, str] = {
    "ATEN_CPU_CAPABILITY": "avx2",  # torch's vectorised CPU kernels
    "MKL_CBWR": "AVX2",  # Intel MKL's conditional numerical reproducibility: the AVX2 code path
    "ONEDNN_MAX_CPU_ISA": "AVX2",  # oneDNN (mkldnn) kernels
}
"""the environment variables :func:`pin_cpu_isa` sets, and their values"""


def pin_cpu_isa(environ: "os._Environ[str] | dict[str, str]" = os.environ) -> dict[str, str]:
    """Set :data:`PINNED_ISA` in ``environ`` where the user has not set a value (child
    processes inherit them). Returns the variables it set. Does nothing when
    ``GCPO_NATIVE_ISA`` is ``1``, or on a CPU without AVX2 (where the libraries' default path is
    the only one)."""
    if environ.get("GCPO_NATIVE_ISA", "") == "1" or not _has_avx2():
        return {}
    set_now = {}
    for key, value in PINNED_ISA.items():
        if key not in environ:
            environ[key] = value
            set_now[key] = value
    torch = sys.modules.get("torch")
    if set_now and torch is not None and environ is os.environ:
        have = str(torch.backends.cpu.get_cpu_capability()).lower()
        if have != environ["ATEN_CPU_CAPABILITY"].lower():
            warnings.warn(
                f"torch already runs its {have} kernels (it computed before gcpo was imported): results "
                f"may differ in the last bits from machines that run avx2; import gcpo first", stacklevel=3,
            )
    return set_now


def _has_avx2() -> bool:
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("flags"):
                    flags = line.split(":", 1)[1].split()
                    return "avx2" in flags and "fma" in flags
    except OSError:
        pass
    return False


def cpu_isa_report() -> dict[str, str]:
    """What the numerical libraries run on in this process (for metrics and benchmarks)."""
    import torch

    return {
        "torch_cpu_capability": str(torch.backends.cpu.get_cpu_capability()),
        **{k: os.environ.get(k, "") for k in PINNED_ISA},
        "GCPO_NATIVE_ISA": os.environ.get("GCPO_NATIVE_ISA", ""),
    }
