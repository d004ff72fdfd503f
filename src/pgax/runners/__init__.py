"""How experience is gathered, behind one protocol (`protocol.TrainingRunner`) that the trainer
drives: `compiled` runs rollout and update of JAX-native environments in one XLA program
(`CompiledRunner`, and `CompiledTraining` over seeds and sweep points); `host` steps
Gymnasium and envpool environments in Python with the same agents (`HostRunner`, and
`host_training.HostTraining` over seeds); `devices` spreads runs over the CPU devices."""

from pgax.runners.compiled import CompiledRunner, CompiledTraining, RunnerState

__all__ = ["CompiledRunner", "CompiledTraining", "RunnerState"]
