#!/usr/bin/env bash
# pgax on one GPU in under ten minutes: CartPole PPO at 1, 8, 64 and 512 vmapped seeds,
# Breakout-MinAtar PPO with 256 environments, and PPO on Pong through envpool with the Nature
# CNN; one benchmarks/results/gpu-CASE.json per case, with the card's name.
#   bash benchmarks/gpu.sh            # on the GPU machine (pip install -e '.[envpool]' and
#                                     # JAX's CUDA wheels: pip install 'jax[cuda12]')
#   bash benchmarks/gpu.sh --quick    # a few thousand steps per case, any device (CI: CPU)
# Extra arguments go to benchmarks/gpu.py (--out DIR, --budget-s S).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
python="${PYTHON:-python3}"
if [[ -x "$here/../.venv/bin/python" && -z "${PYTHON:-}" ]]; then
  python="$here/../.venv/bin/python"
fi
"$python" -c "import jax; print('JAX devices:', jax.devices())"
exec "$python" "$here/gpu.py" "$@"
