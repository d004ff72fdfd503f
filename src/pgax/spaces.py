"""What an agent must know of an environment's spaces, and nothing else.

`ActionSpec` describes the action space a policy acts in; environments (`pgax.envs`) build
one from their own spaces, and networks (`pgax.nets`) read it to size their policy heads and
pick their action distribution (`pgax.nets.action_distributions.distribution_for`). This
module sits below both, so it imports nothing from pgax but its errors.

Checkpoints save an ActionSpec as `dataclasses.asdict(spec)` and rebuild it with
`ActionSpec(**fields)`, so its field names are part of the on-disk format.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

ACTION_KINDS = ("discrete", "continuous", "multi_discrete")
ACTION_BOUNDS = ("clip", "tanh")


@dataclasses.dataclass(frozen=True)
class ActionSpec:
    """What the policy must output: `num_actions` choices, an `action_dim`-vector in a box, or
    one choice from each of `nvec` sets (MultiDiscrete: independent softmaxes, one per part)."""

    kind: Literal["discrete", "continuous", "multi_discrete"]
    num_actions: int = 0  # head outputs of a softmax policy: n, or len(nvec)·max(nvec)
    action_dim: int = 0
    low: tuple[float, ...] = ()
    high: tuple[float, ...] = ()
    # How a Gaussian sample u reaches the box: "clip" steps the environment with clip(u) and
    # scores u; "tanh" steps it with a = mid + half·tanh(u) and scores a by change of variables.
    bounds: Literal["clip", "tanh"] = "clip"
    nvec: tuple[int, ...] = ()  # MultiDiscrete: the number of choices of each part

    @staticmethod
    def multi_discrete(nvec) -> ActionSpec:
        nvec = tuple(int(n) for n in nvec)
        return ActionSpec("multi_discrete", num_actions=len(nvec) * max(nvec), nvec=nvec)

    @property
    def discrete(self) -> bool:
        """A softmax policy over finitely many actions (Discrete or MultiDiscrete)."""
        return self.kind in ("discrete", "multi_discrete")

    def describe(self) -> str:
        """The space in words, for messages: "2 discrete actions", "a 3-vector in
        [-1, 1]^3", "one of (3, 4) choices per part"."""
        if self.kind == "discrete":
            return f"{self.num_actions} discrete actions"
        if self.kind == "multi_discrete":
            return f"one of {self.nvec} choices per part"
        if self.low and len(set(self.low)) == 1 and len(set(self.high)) == 1:
            box = f"[{self.low[0]:g}, {self.high[0]:g}]^{self.action_dim}"
        else:
            box = f"the box {self.low} to {self.high}"
        return f"a {self.action_dim}-vector in {box}"

    @property
    def parts(self) -> int:
        """Independent categorical parts of an action: len(nvec), else 1."""
        return len(self.nvec) if self.kind == "multi_discrete" else 1
