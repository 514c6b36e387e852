#!/bin/bash
# Ape-X training on a Slurm allocation, without Ray (docs/learning.md, "Slurm"): the Zenoh router
# and the learner on the allocation's first node, where this batch script runs, and one actor per
# task of an srun step, each actor's index its task's rank. Every process takes the same training
# options; arguments to this script are appended to them:
#
#   sbatch infra/slurm-train.sbatch                        # 16 actors of the reach model, 60 min
#   sbatch --ntasks=9 infra/slurm-train.sbatch --n-envs 256 --minutes 30
#
# Slurm sends SIGINT 120 s before the time limit (--signal below), and so does a user's
# `scancel --signal=INT --batch JOB`: the learner then validates, exports and checkpoints, and the
# actors and the router are stopped after it. The environment may override SWARM_PORT (7448),
# SWARM_LISTEN (the router's endpoint, every address of the first node), SWARM_OUT and
# SWARM_MINUTES (60). tests/process/test_slurm.py runs this script with stand-ins for srun and
# scontrol on one machine; it was not run under a real Slurm here.
#SBATCH --job-name=swarm-train
#SBATCH --nodes=3
#SBATCH --ntasks=17
#SBATCH --cpus-per-task=1
#SBATCH --time=01:30:00
#SBATCH --signal=B:INT@120
set -euo pipefail

# The first of the allocation's nodes. Not `| head -n 1`: under pipefail, scontrol killed by
# SIGPIPE on a long node list would end the script.
NODES=$(scontrol show hostnames "$SLURM_JOB_NODELIST")
HEAD=${NODES%%$'\n'*}
ACTORS=$((SLURM_NTASKS - 1))
if ((ACTORS < 1)); then
  echo "slurm-train.sbatch: --ntasks must be at least 2 (1 learner + actors), got $SLURM_NTASKS" >&2
  exit 2
fi
PORT=${SWARM_PORT:-7448}
LISTEN=${SWARM_LISTEN:-tcp/0.0.0.0:$PORT}
OUT=${SWARM_OUT:-$PWD/runs/train-slurm-$SLURM_JOB_ID}
TRAIN=(--model reach --run "r$SLURM_JOB_ID" --actors "$ACTORS" --minutes "${SWARM_MINUTES:-60}"
  --out "$OUT" "$@")

swarm agent router --listen "$LISTEN" &
ROUTER=$!
swarm agent learner --connect "tcp/127.0.0.1:$PORT" "${TRAIN[@]}" &
LEARNER=$!
# Background jobs of a batch shell ignore SIGINT: the trap hands it to the learner, which ends
# the run; a second one (or SIGTERM) does the same, and the learner has its own deadlines.
trap 'kill -INT "$LEARNER" 2>/dev/null || true' INT TERM
srun --ntasks="$ACTORS" bash -c 'exec swarm agent actor "$@" --index "$SLURM_PROCID"' actor \
  --connect "tcp/$HEAD:$PORT" "${TRAIN[@]}" &
STEP=$!

# The learner ends the run (--minutes, --steps, or the signal above); a trapped signal
# interrupts `wait`, so wait until the learner is really gone, then stop the others.
status=0
while :; do
  wait "$LEARNER" && status=0 || status=$?
  kill -0 "$LEARNER" 2>/dev/null || break
done
kill -TERM "$STEP" 2>/dev/null || true
wait "$STEP" 2>/dev/null || true
kill -TERM "$ROUTER" 2>/dev/null || true
wait "$ROUTER" 2>/dev/null || true
exit "$status"
