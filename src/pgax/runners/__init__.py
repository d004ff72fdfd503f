"""How experience is gathered: `compiled` runs rollout and update of JAX-native environments in
one XLA program."""

from pgax.runners.compiled import CompiledRunner, RunnerState

__all__ = ["CompiledRunner", "RunnerState"]
