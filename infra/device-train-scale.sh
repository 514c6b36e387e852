#!/usr/bin/env bash
# The training scale table up to 14 actors, in one call on a lent 16-core machine (the device
# tool; docs/learning.md, "Scale"). That machine has Python 3.12 with torch, numpy, scipy and
# numba, and no network: the packages it lacks travel as wheels in .whl/ (git-ignored).
#
#   bash infra/device-train-scale.sh --fetch     # here, once: the wheels, at constraints.txt's pins
#   # then the device tool: command "bash infra/device-train-scale.sh", carry [".whl"], timeout_s 600
#
# Environment: ACTORS (default 1,2,4,8,14), MINUTES per run (default 1.5: five runs and their
# start-up fit the tool's 10 minutes a command), PYTHON (default python3), OUT (the device
# tool's folder of files that come back; default runs/bench/device), WHEELS (default .whl:
# installed first where it holds any), RUNS (the runs' own folders; default a new temporary
# one). Further arguments go to
# `swarm bench train-scale` (for example --port). What comes back: train-scale.json, the
# table and the machine's description in console.txt, and each run's scalars.csv.
set -euo pipefail
cd "$(dirname "$0")/.."

# What the device's image lacks (docs/learning.md lists what it has).
MISSING=(eclipse-zenoh msgspec filterpy cryptography cffi pycparser)

if [[ "${1:-}" == "--fetch" ]]; then
  pins=()
  for name in "${MISSING[@]}"; do
    pin=$(grep -i -E "^${name}==" constraints.txt) || { echo "constraints.txt pins no ${name}" >&2; exit 2; }
    pins+=("$pin")
  done
  mkdir -p .whl
  python3 -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 \
    --implementation cp --platform manylinux_2_28_x86_64 --platform manylinux_2_17_x86_64 \
    --platform manylinux2014_x86_64 -d .whl "${pins[@]}"
  ls .whl
  exit 0
fi

python="${PYTHON:-python3}"
out="${OUT:-runs/bench/device}"
runs="${RUNS:-$(mktemp -d)}"  # the runs' checkpoints and models stay here: too large to come back
mkdir -p "$out"
wheels="${WHEELS:-.whl}"
if compgen -G "$wheels/*.whl" > /dev/null; then
  "$python" -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade \
    --target /tmp/site "$wheels"/*.whl
  export PYTHONPATH="/tmp/site:$PWD"
else
  export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}"
fi
export PYTHONUNBUFFERED=1 OPENBLAS_NUM_THREADS=1
{
  echo "cores: $(nproc)"
  "$python" -c 'import numpy, torch; print("python", __import__("sys").version.split()[0], "numpy", numpy.__version__, "torch", torch.__version__)'
  "$python" -c 'import swarm.learn.env.jit as j; print("env engine:", j.ENGINE)'
  "$python" -m swarm bench train-scale --actors "${ACTORS:-1,2,4,8,14}" \
    --minutes "${MINUTES:-1.5}" --out "$runs" "$@"
} 2>&1 | tee "$out/console.txt"
cp "$runs/train-scale.json" "$out/"
for run in "$runs"/train-scale/*/; do
  name=$(basename "$run")
  [[ -f "$run/scalars.csv" ]] && cp "$run/scalars.csv" "$out/scalars-$name.csv"
done
ls "$out"
