"""The one training loop (`Trainer`) and its callbacks; `pgax.train` is a short function over it.

    class Watch(pgax.training.Callback):
        def on_evaluation(self, event):        # event.params, event.returns, event.stop()
            ...

    pgax.train("ppo", "CartPole-v1", 300_000, callbacks=[Watch()])
"""

from pgax.training.callbacks import (
    Callback,
    Checkpoint,
    Evaluation,
    MetricsCSV,
    OnEval,
    ProgressBar,
    RunConfigFile,
    StopAtReturn,
    TensorBoard,
    WandB,
)
from pgax.training.results import Run
from pgax.training.schedule import Schedule, schedule
from pgax.training.trainer import History, Trainer

__all__ = ["Callback", "Checkpoint", "Evaluation", "History", "MetricsCSV", "OnEval",
           "ProgressBar", "Run", "RunConfigFile", "Schedule", "StopAtReturn", "TensorBoard",
           "Trainer", "WandB", "schedule"]
