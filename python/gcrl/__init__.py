"""Python side of the goal-conditioned RL service: the Rust environments as gymnasium
environments (`make`, needs the compiled extension `gcrl._native`), and policies read from the
learner's checkpoints (`load_policy`, NumPy only)."""

from .policy import Policy, load_policy, read_safetensors

__all__ = ["Policy", "load_policy", "make", "read_safetensors"]


def make(kind, **options):
    """The project's environment `kind` as a gymnasium environment (see `gcrl.envs.make`)."""
    from .envs import make as _make

    return _make(kind, **options)
