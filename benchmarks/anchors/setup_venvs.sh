#!/usr/bin/env bash
# Build the two anchor venvs of benchmarks/cartpole_ppo.py (CPU only):
#   benchmarks/.venvs/rejax  rejax 0.1.3 + gymnax 0.0.9 + jax   (requirements-rejax.txt)
#   benchmarks/.venvs/sb3    Stable-Baselines3 + CPU torch      (requirements-sb3.txt)
#   benchmarks/.venvs/rllib  RLlib (ray[rllib]) + CPU torch     (requirements-rllib.txt)
# Idempotent: a venv whose packages already match its requirements file is left alone.
# Usage: bash benchmarks/anchors/setup_venvs.sh [rejax] [sb3] [rllib]  (default: rejax sb3)
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
venvs="${VENVS:-$(dirname "$here")/.venvs}"  # VENVS=DIR builds elsewhere
python="${PYTHON:-python3}"

# True when every name==version line of $2 is what the venv $1 has installed.
matches() {
  [ -x "$1/bin/python" ] && "$1/bin/python" - "$2" <<'PY'
import sys
from importlib.metadata import version
for line in open(sys.argv[1]):
    line = line.split("#")[0].strip()
    if line:
        name, want = line.split("==")
        have = version(name)
        if have.split("+")[0] != want:
            sys.exit(f"{name} {have} != {want}")
PY
}

pip_q() { "$@" -q 2> >(grep -v "is ignored: it is neither" >&2); }

setup() {  # setup NAME IMPORT-CHECK
  local venv="$venvs/$1" req="$here/requirements-$1.txt"
  if matches "$venv" "$req" && "$venv/bin/python" -c "$2"; then
    echo "$1: $venv is up to date"; return
  fi
  echo "$1: building $venv"
  rm -rf "$venv"
  "$python" -m venv "$venv"
  if [ "$1" = sb3 ] || [ "$1" = rllib ]; then
    pip_q "$venv/bin/pip" install torch==2.13.0  # first and alone: the CPU wheel on disk
  fi
  if [ "$1" = rllib ]; then  # the extra's dependencies, then the pinned core
    pip_q "$venv/bin/pip" install "ray[rllib]==$(grep -Po '(?<=^ray==)\S+' "$req")"
  fi
  pip_q "$venv/bin/pip" install -r "$req"
  "$venv/bin/python" -c "$2"
  echo "$1: ready"
}

[ $# -eq 0 ] && set -- rejax sb3
for name in "$@"; do
  case "$name" in
    rejax) setup rejax "import rejax, gymnax, jax; gymnax.make('CartPole-v1'); print(jax.devices())" ;;
    sb3) setup sb3 "import stable_baselines3, sb3_contrib, torch; assert torch.__version__.endswith('+cpu'), torch.__version__" ;;
    rllib) setup rllib "import ray.rllib, torch; from ray.rllib.algorithms.impala import IMPALAConfig; assert torch.__version__.endswith('+cpu'), torch.__version__" ;;
    *) echo "unknown venv $name (rejax|sb3|rllib)" >&2; exit 2 ;;
  esac
done
