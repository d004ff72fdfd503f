"""`pgax export RUN DIR`: a trained run as a Hugging Face Hub model folder, and its upload.

    pgax export runs/ppo-CartPole-v1 hub/ppo-CartPole-v1            # the folder
    pgax export runs/ppo-CartPole-v1 hub/ppo-CartPole-v1 --push USER/ppo-CartPole-v1

The folder holds agent.safetensors (every run's final agent state, which `pgax.load_agent`
reads from the folder), config.yaml (what `pgax train --config` repeats), results.json (the
training run's results), eval.json (fresh evaluation episodes of the exported run), a replay
video where Gymnasium can draw the environment, and README.md: a model card whose metadata
follows the Hub's reinforcement-learning cards (`model-index` with `mean_reward`), with the
metrics table, the hyper-parameters, the environment and how to load and evaluate it.
`--push` uploads the folder with huggingface_hub, which takes the token of `hf auth login`
or HF_TOKEN.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from pgax.errors import ConfigError

FILES = ("agent.safetensors", "config.yaml", "results.json")


def export(run_dir, out, episodes: int = 16, video: bool = True, video_episodes: int = 1,
           seed: int = 0, overwrite: bool = False) -> dict:
    """Write the Hub folder of the run in `run_dir` to `out`; returns what was written.
    Refuses an `out` that exists and is not empty unless `overwrite`."""
    from pgax.api import evaluate, load_agent
    from pgax.io.files import write_atomic, write_json

    run_dir, out = Path(run_dir), Path(out)
    if run_dir.suffix == ".safetensors":
        run_dir = run_dir.parent
    missing = [name for name in FILES if not (run_dir / name).is_file()]
    if not run_dir.is_dir() or missing:
        raise ConfigError(f"{run_dir} is not a finished run directory (missing "
                          f"{', '.join(missing) if run_dir.is_dir() else 'the directory'}); "
                          "give pgax train's --out.")
    if out.exists() and not out.is_dir():
        raise ConfigError(f"{out} is a file; give a directory to export into.")
    if out.resolve() == run_dir.resolve():
        raise ConfigError(f"{out} is the run directory itself; export into another directory.")
    if out.is_dir() and any(out.iterdir()) and not overwrite:
        raise ConfigError(f"{out} exists and is not empty; give --overwrite to replace its "
                          "files, or another directory.")
    trained = load_agent(run_dir)
    results = json.loads((run_dir / "results.json").read_text())
    report = evaluate(trained, episodes=episodes, seed=seed)
    out.mkdir(parents=True, exist_ok=True)
    for name in FILES:
        shutil.copyfile(run_dir / name, out / f".{name}.tmp")
        (out / f".{name}.tmp").replace(out / name)
    written = list(FILES)
    video_name, video_note = None, None
    if video:
        video_name = _video_name()
        try:
            evaluate(trained, episodes=1, seed=seed, video=out / video_name,
                     video_episodes=video_episodes)
            written.append(video_name)
        except ConfigError as error:  # no renderer for this environment: said in the card
            video_name, video_note = None, str(error)
    write_json(out / "eval.json", report)
    written.append("eval.json")
    card = model_card(trained.description, results, report, video_name, video_note)
    write_atomic(out / "README.md", card.encode())
    written.append("README.md")
    return {"out": str(out), "files": written, "eval": report, "video_note": video_note}


def _video_name() -> str:
    """replay.mp4 where imageio's ffmpeg plugin is installed (the Hub plays it), else a GIF."""
    try:
        import imageio_ffmpeg  # noqa: F401
    except ImportError:
        return "replay.gif"
    return "replay.mp4"


def model_card(description: dict, results: dict, report: dict, video: str | None,
               video_note: str | None) -> str:
    """README.md of the folder: YAML metadata (library, tags, model-index) and the card."""
    import yaml

    from pgax import __version__

    algo, env = description["algo"], description["env"]
    mean, std = report["return_mean"], report["return_std"]
    metadata = {
        "library_name": "pgax",
        "tags": ["reinforcement-learning", "deep-reinforcement-learning", "jax", algo, env],
        "model-index": [{
            "name": f"{algo}-{env}",
            "results": [{
                "task": {"type": "reinforcement-learning", "name": "reinforcement-learning"},
                "dataset": {"name": env, "type": env},
                "metrics": [{"type": "mean_reward", "value": f"{mean:.2f} +/- {std:.2f}",
                             "name": "mean_reward", "verified": False}],
            }],
        }],
    }
    config = description.get("config", {})
    network = config.get("network", {})
    hyper = {k: v for k, v in config.items() if k != "network"}
    rows = "\n".join(f"| {k} | {_cell(v)} |" for k, v in sorted(hyper.items()))
    net_rows = "\n".join(f"| {k} | {_cell(v)} |" for k, v in sorted(network.items()))
    per_seed = ", ".join(f"{v:.1f}" for v in results.get("eval_return_per_seed", []))
    shown = (f"![replay]({video})\n\n" if video else
             f"No replay: {video_note}\n\n" if video_note else "")
    return f"""---
{yaml.safe_dump(metadata, sort_keys=False).strip()}
---

# {algo} on {env}

A {algo} agent trained with [pgax](https://pypi.org/project/pgax/) {__version__}, JAX
policy-gradient and actor-critic reinforcement learning.

{shown}## Evaluation

| episodes | policy | return mean ± std | IQM | min | max | mean length |
| ---: | --- | ---: | ---: | ---: | ---: | ---: |
{_metrics_row(report)}

Run {report['run']} of the {description['runs']} trained together, on fresh episodes (seed
{report['seed']}), as `pgax eval` plays them (eval.json). Training: {results.get('steps', 0):,}
environment steps per run; final evaluation per run {per_seed or '—'}
({results.get('eval_policy', 'greedy')}, results.json).

## Use

```python
import pgax

trained = pgax.load_agent(".")                 # this folder
action = trained.act(observation)              # greedy; saved normalisation applied
report = pgax.evaluate(trained, episodes=32)
```

`pgax eval . --episodes 32` evaluates it from the command line; `pgax train --config
config.yaml` trains it again.

## Hyper-parameters

| hyper-parameter | value |
| --- | --- |
{rows}

Network:

| field | value |
| --- | --- |
{net_rows}
"""


def _metrics_row(report: dict) -> str:
    cells = [report["episodes"], report["policy"],
             f"{report['return_mean']:.2f} ± {report['return_std']:.2f}",
             f"{report['return_iqm']:.2f}", f"{min(report['returns']):.2f}",
             f"{max(report['returns']):.2f}", f"{report['length_mean']:.1f}"]
    return "| " + " | ".join(str(c) for c in cells) + " |"


def _cell(value) -> str:
    if isinstance(value, list | tuple):
        return "[" + ", ".join(str(v) for v in value) + "]" if value else "[]"
    return "—" if value is None else str(value)


def push(folder, repo_id: str, private: bool = False) -> str:
    """Upload `folder` to the Hub model repository `repo_id` (created if needed); returns
    its URL. ConfigError without huggingface_hub, a token or the network."""
    if not isinstance(repo_id, str) or repo_id.count("/") != 1 or \
            not all(repo_id.split("/")):
        raise ConfigError(f"push is {repo_id!r}; give a Hub repository id USER/NAME.")
    try:
        import huggingface_hub
    except ImportError as error:
        raise ConfigError("pushing needs huggingface_hub; install it with pip install "
                          "'pgax[hub]'.") from error
    if huggingface_hub.get_token() is None:
        raise ConfigError("no Hugging Face token: run `hf auth login` or set HF_TOKEN, then "
                          "push again (the folder is written).")
    api = huggingface_hub.HfApi()
    try:
        api.create_repo(repo_id, repo_type="model", private=private, exist_ok=True)
        api.upload_folder(repo_id=repo_id, folder_path=str(folder), repo_type="model",
                          commit_message="pgax export")
    except Exception as error:  # network, permissions, a refused token: one sentence
        raise ConfigError(f"uploading {folder} to {repo_id} failed ({type(error).__name__}: "
                          f"{str(error).splitlines()[0] if str(error) else 'no detail'}); "
                          "the folder is written and can be pushed again.") from error
    return f"https://huggingface.co/{repo_id}"


__all__ = ["export", "model_card", "push"]
