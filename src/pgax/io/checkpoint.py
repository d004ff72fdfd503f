"""Agent states on disk: safetensors (no pickle), written atomically, checked when read.

    save_agent_state("runs/ppo/agent.safetensors", run.final_state.agent, config)
    state = load_agent_state("runs/ppo/agent.safetensors", template)   # template: same pytree

`save_training_state` / `load_training_state` hold what `pgax.train(checkpoint=DIR,
resume=True)` needs to carry on: the whole training state and the history so far, tagged with
the run's identity (algorithm, environment, config, seeds, steps) so that a checkpoint of
another run is refused rather than continued.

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

# /2: the agent state and config of one module per algorithm (the network a nested config,
# the algorithm's own state under `own`); files of /1 are refused by name.
FORMAT = "pgax-agent-state/2"
TRAINING_FORMAT = "pgax-training-state/2"
# Files written since the checksum carry "sha256" in their metadata, and it is verified; a
# file of the same format without one was written before it, and is read as before.
CHECKSUM_KEY = "sha256"


def payload_digest(tensors: dict[str, np.ndarray], config_json: str, format_tag: str) -> str:
    """SHA-256 of everything a checkpoint says: the format, the description, and every
    tensor's name, dtype, shape and bytes, in name order."""
    import hashlib

    digest = hashlib.sha256()
    digest.update(format_tag.encode())
    digest.update(b"\0" + config_json.encode())
    for name in sorted(tensors):
        tensor = np.asarray(tensors[name])
        digest.update(b"\0" + name.encode() + b"\0" + str(tensor.dtype).encode()
                      + b"\0" + json.dumps(list(tensor.shape)).encode() + b"\0")
        digest.update(np.ascontiguousarray(tensor).tobytes())
    return digest.hexdigest()


def _name(path) -> str:
    parts = []
    for key in path:
        for attribute in ("key", "name", "idx"):
            if hasattr(key, attribute):
                parts.append(str(getattr(key, attribute)))
                break
    return "/".join(parts)


def _tensors(state, prefix: str = "") -> dict[str, np.ndarray]:
    leaves = jax.tree_util.tree_flatten_with_path(state)[0]
    # np.asarray(..., order="C"), not np.ascontiguousarray, which makes a 0-d leaf 1-d.
    return {prefix + _name(p): np.asarray(leaf, order="C") for p, leaf in leaves}


def _write(path, tensors: dict, config, format_tag: str) -> Path:
    from safetensors.numpy import save

    described = json.dumps(config or {}, default=str)
    metadata = {"format": format_tag, "config": described,
                CHECKSUM_KEY: payload_digest(tensors, described, format_tag)}
    path = Path(path)
    write_atomic(path, save(tensors, metadata=metadata))
    return path


def save_agent_state(path, state, config: dict | None = None) -> Path:
    """Write every leaf of `state` (any pytree of arrays) and `config` to `path`, atomically."""
    return _write(path, _tensors(state), config, FORMAT)


def read_metadata(path, format_tag: str = FORMAT) -> dict:
    """The description a checkpoint was saved with (an agent state's config, a training
    checkpoint's identity and progress); CheckpointError if it is not pgax's."""
    return json.loads(_open(path, format_tag)[1].get("config", "{}"))


def save_training_state(path, states: dict, history: dict, description: dict) -> Path:
    """A checkpoint to resume training from, written atomically: each pytree of `states`
    under its name ("state/...", "run/0/...") and each array of `history` (the metrics and
    evaluations so far) under "history/...", with `description` (what run this is, and how
    far it got) as JSON."""
    tensors = {}
    for name, state in states.items():
        tensors.update(_tensors(state, f"{name}/"))
    tensors.update({f"history/{k}": np.ascontiguousarray(np.asarray(v))
                    for k, v in history.items()})
    return _write(path, tensors, description, TRAINING_FORMAT)


def _jsonable(value):
    return json.loads(json.dumps(value, default=str))


def check_identity(path, description: dict, identity: dict, ignored=()) -> None:
    """CheckpointError unless the training checkpoint at `path`, described by `description`,
    was written by a run with this `identity` (apart from the keys in `ignored`)."""
    saved, wanted = description.get("identity", {}), _jsonable(identity)
    for key, value in wanted.items():
        if key in ignored:
            continue
        theirs = saved.get(key)
        if key == "config" and isinstance(value, dict) and isinstance(theirs, dict):
            # A config field the checkpoint lacks was added to pgax after it was written.
            value = _known_fields(value, theirs)
            if theirs != value:
                key, value, theirs = _first_difference(value, theirs)
        if theirs != value:
            raise CheckpointError(
                f"checkpoint {path} was written by a different run: its {key} is {theirs!r}, "
                f"this run's is {value!r}; resume with the same arguments, or train into "
                "another directory.")


def _run_description(path, metadata: dict) -> dict:
    try:
        description = json.loads(metadata.get("config", "{}"))
        if "progress" not in description:
            raise KeyError("progress")
    except (ValueError, KeyError, TypeError) as error:
        raise CheckpointError(f"checkpoint {path} has no readable description of its run "
                              f"({error}); nothing was loaded.") from error
    return description


def check_training_checkpoint(path, identity: dict, ignored=()) -> dict:
    """The description of the training checkpoint at `path`, refused (CheckpointError) as
    `load_training_state` refuses it for a run with `identity`: a run checks this before it
    builds and compiles anything, so that a wrong checkpoint is refused at once."""
    _, metadata = _open(path, TRAINING_FORMAT)
    description = _run_description(path, metadata)
    check_identity(path, description, identity, ignored)
    return description


def load_training_state(path, templates: dict, identity: dict, ignored=()):
    """(states shaped like `templates`, history, description) of a `save_training_state`
    checkpoint; CheckpointError unless it was written by a run with this `identity` (apart
    from the keys in `ignored`). `templates` may be a function of the description (what the
    run had got to)."""
    tensors, metadata = _open(path, TRAINING_FORMAT)
    description = _run_description(path, metadata)
    check_identity(path, description, identity, ignored)
    if callable(templates):
        templates = templates(description)
    states = {}
    for name, template in templates.items():
        prefix = f"{name}/"
        mine = {k[len(prefix):]: v for k, v in tensors.items() if k.startswith(prefix)}
        states[name] = _restore(path, mine, template)
    history = {k[len("history/"):]: v for k, v in tensors.items() if k.startswith("history/")}
    return states, history, description


def _known_fields(value: dict, theirs: dict) -> dict:
    """`value` without the fields (at any depth) that `theirs` does not have."""
    return {k: _known_fields(v, theirs[k]) if isinstance(v, dict) and isinstance(theirs[k], dict)
            else v for k, v in value.items() if k in theirs}


def _first_difference(value: dict, theirs: dict):
    """(field name, this run's value, the checkpoint's) of the first field that differs,
    nested fields named by their own name (`hidden_sizes`, not `network`)."""
    for k in sorted(set(value) | set(theirs)):
        mine, saved = value.get(k), theirs.get(k)
        if isinstance(mine, dict) and isinstance(saved, dict) and mine != saved:
            return _first_difference(mine, saved)
        if mine != saved:
            return k, mine, saved
    return "config", value, theirs


def _open(path, format_tag: str = FORMAT):
    from safetensors import SafetensorError
    from safetensors.numpy import load

    path = Path(path)
    if not path.is_file():
        if format_tag == TRAINING_FORMAT:
            raise CheckpointError(f"there is no checkpoint {path} to resume from; give the "
                                  "directory a run was training into (--out).")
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
    if metadata.get("format") != format_tag:
        what = "agent state" if format_tag == FORMAT else "training checkpoint"
        found = metadata.get("format")
        if isinstance(found, str) and found.split("/")[0] == format_tag.split("/")[0]:
            raise CheckpointError(f"{path} is a pgax {what} of an earlier format ({found!r}; "
                                  f"this pgax reads {format_tag!r}); train it again, or load "
                                  "it with the pgax version that wrote it.")
        raise CheckpointError(f"{path} is a safetensors file, but not a pgax {what} "
                              f"(format {found!r}, expected {format_tag!r}).")
    expected = metadata.get(CHECKSUM_KEY)
    if expected is not None and expected != payload_digest(
            tensors, metadata.get("config", "{}"), format_tag):
        raise CheckpointError(f"checkpoint {path} fails its checksum: its contents changed "
                              "after pgax wrote it (a corrupt copy, a disk fault or an edit); "
                              "nothing was loaded.")
    return tensors, metadata


def load_agent_state(path, template):
    """The state saved at `path`, as a pytree shaped like `template` (e.g. a fresh
    `agent.init(...)` of the same config, stacked over runs if the run had several)."""
    tensors, _ = _open(path)
    return _restore(path, tensors, template)


def _restore(path, tensors: dict, template):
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
        if ("params/" in name or "opt_state/" in name) and np.issubdtype(
                tensor.dtype, np.floating) and not np.all(np.isfinite(tensor)):
            raise CheckpointError(f"checkpoint {path}: {name!r} holds NaN or infinite values, "
                                  "so it cannot be trained on or acted with; nothing was "
                                  "loaded.")
        restored.append(tensor.astype(np.asarray(leaf).dtype, copy=False))
    unused = sorted(set(tensors) - {_name(p) for p, _ in leaves})
    if unused:
        raise CheckpointError(f"checkpoint {path} holds tensors the configuration lacks "
                              f"({', '.join(unused[:3])}); it was saved from a different one.")
    return jax.tree_util.tree_unflatten(treedef, [jax.numpy.asarray(x) for x in restored])
