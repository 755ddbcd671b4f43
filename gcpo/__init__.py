"""gcpo: Goal-Conditioned Policy Optimization for fixed-wing velocity-vector control."""

__version__ = "0.1.0"

from gcpo import envs  # noqa: E402,F401  (registers the gymnasium ids)
