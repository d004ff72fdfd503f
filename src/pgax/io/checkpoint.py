"""Agent states on disk: safetensors (no pickle), written atomically, checked when read.

    save_agent_state("runs/ppo/agent.safetensors", run.final_state.agent, config)
    state = load_agent_state("runs/ppo/agent.safetensors", template)   # template: same pytree

Every leaf of the state is one tensor named by its path in the pytree ("params/actor_torso/
Dense_0/kernel", "observation_stats/mean", ...), so the parameters travel with everything
else the agent needs to act as it was trained: the observation and return normalisation
statistics, the optimiser state, the adaptive KL coefficient. The file's metadata holds the
format tag and the config as JSON; a file without the tag, a truncated or corrupt file, or one
whose tensors do not fit the template is refused with a CheckpointError naming what is wrong.
"""

from __future__ import annotations

import json
from pathlib import Path

import jax
import numpy as np

from pgax.errors import CheckpointError
from pgax.io.files import write_atomic

FORMAT = "pgax-agent-state/1"


def _name(path) -> str:
    parts = []
    for key in path:
        for attribute in ("key", "name", "idx"):
            if hasattr(key, attribute):
                parts.append(str(getattr(key, attribute)))
                break
    return "/".join(parts)


def save_agent_state(path, state, config: dict | None = None) -> Path:
    """Write every leaf of `state` (any pytree of arrays) and `config` to `path`, atomically."""
    from safetensors.numpy import save

    leaves = jax.tree_util.tree_flatten_with_path(state)[0]
    tensors = {_name(p): np.ascontiguousarray(np.asarray(leaf)) for p, leaf in leaves}
    metadata = {"format": FORMAT, "config": json.dumps(config or {}, default=str)}
    path = Path(path)
    write_atomic(path, save(tensors, metadata=metadata))
    return path


def read_metadata(path) -> dict:
    """The config a checkpoint was saved with; CheckpointError if it is not pgax's."""
    return json.loads(_open(path)[1].get("config", "{}"))


def _open(path):
    from safetensors import SafetensorError
    from safetensors.numpy import load

    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist; give the agent.safetensors "
                              "file that a run saved.")
    data = path.read_bytes()
    try:
        tensors = load(data)
        header = json.loads(data[8:8 + int.from_bytes(data[:8], "little")])
    except (SafetensorError, ValueError, OSError) as error:
        raise CheckpointError(f"checkpoint {path} is corrupt or not a safetensors file "
                              f"({error}); nothing was loaded.") from error
    metadata = header.get("__metadata__") or {}
    if metadata.get("format") != FORMAT:
        raise CheckpointError(f"{path} is a safetensors file, but not a pgax agent state "
                              f"(format {metadata.get('format')!r}, expected {FORMAT!r}).")
    return tensors, metadata


def load_agent_state(path, template):
    """The state saved at `path`, as a pytree shaped like `template` (e.g. a fresh
    `agent.init(...)` of the same config, stacked over runs if the run had several)."""
    tensors, _ = _open(path)
    leaves, treedef = jax.tree_util.tree_flatten_with_path(template)
    restored = []
    for key_path, leaf in leaves:
        name = _name(key_path)
        if name not in tensors:
            raise CheckpointError(f"checkpoint {path} has no tensor {name!r}; it was saved "
                                  "from a different configuration.")
        tensor = tensors[name]
        if tensor.shape != np.shape(leaf):
            raise CheckpointError(f"checkpoint {path}: {name!r} has shape {tensor.shape}, the "
                                  f"configuration needs {np.shape(leaf)}.")
        restored.append(tensor.astype(np.asarray(leaf).dtype, copy=False))
    unused = sorted(set(tensors) - {_name(p) for p, _ in leaves})
    if unused:
        raise CheckpointError(f"checkpoint {path} holds tensors the configuration lacks "
                              f"({', '.join(unused[:3])}); it was saved from a different one.")
    return jax.tree_util.tree_unflatten(treedef, [jax.numpy.asarray(x) for x in restored])
