"""gcpo: Goal-Conditioned Policy Optimization for fixed-wing velocity-vector control."""

__version__ = "0.1.0"

from gcpo.determinism import pin_cpu_isa  # noqa: E402

pin_cpu_isa()  # before torch runs anything: the same arithmetic on every AVX2 CPU

from gcpo import envs  # noqa: E402,F401  (registers the gymnasium ids)
