"""Python side of the goal-conditioned RL service: for now, policies read from the learner's
checkpoints (`load_policy`). The environments and actors of the Rust crates come next."""

from .policy import Policy, load_policy, read_safetensors

__all__ = ["Policy", "load_policy", "read_safetensors"]
