#!/usr/bin/env bash
# The GPU checks of the trainer, as one short script for a machine with an NVIDIA GPU.
#
# CI and `make test` never need a GPU; this script is how a session that is lent one checks
# the parts that only run there: training on CUDA (cpu and paper presets, fp32 and bf16),
# resuming on CUDA, and reading a CUDA-trained run back on a CPU-only process (reports, export).
# It does not check NCCL: two ranks cannot share one GPU under NCCL, so that needs a machine
# with two GPUs or more (`torchrun --nproc-per-node 2 -m maaip train --device cuda ...`).
#
# Prepare here, where pip can download:  make device-wheels   (cp312 wheels into .whl/, ~23 MB)
# Run there, from the repository root:   bash bench/device_check.sh  [with .whl carried along]
# Every step runs under its own timeout and prints PASS or FAIL; the whole log is written to
# $OUT/device_check.log when OUT is set. Exit status: the number of failed steps.
# To rehearse it without a GPU: DEVICE=cpu PAPER_ENVS=16 PYTHON=.venv/bin/python bash bench/device_check.sh
set -uo pipefail

DEVICE=${DEVICE:-cuda}
PYTHON=${PYTHON:-python3}
LOG=${OUT:-/tmp}/device_check.log
exec > >(tee "$LOG") 2>&1
export PYTHONUNBUFFERED=1

if compgen -G ".whl/*.whl" >/dev/null; then
  "$PYTHON" -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target /tmp/site .whl/*.whl \
    || { echo "FAIL installing .whl/*.whl"; exit 99; }
  export PYTHONPATH=/tmp/site
fi
export PYTHONPATH=$PWD${PYTHONPATH:+:$PYTHONPATH}
MAAIP=("$PYTHON" -m maaip)
PAPER_SIZE=(${PAPER_ENVS:+--envs "$PAPER_ENVS"})
WORK=$(mktemp -d)
FAILED=0

step() {  # step NAME SECONDS COMMAND...
  local name=$1 limit=$2; shift 2
  local start=$SECONDS
  echo "=== $name"
  if timeout "$limit" "$@"; then echo "PASS $name ($((SECONDS - start)) s)"
  else echo "FAIL $name (exit $?, $((SECONDS - start)) s)"; FAILED=$((FAILED + 1)); fi
}

step environment 60 "$PYTHON" -c "
import torch, mujoco, maaip
print('torch', torch.__version__, 'cuda', torch.version.cuda, 'mujoco', mujoco.__version__)
if '$DEVICE' == 'cuda':
    assert torch.cuda.is_available(), 'torch sees no CUDA device'
    print(torch.cuda.get_device_name(0))"

step datasets 240 bash -c "${MAAIP[*]} ingest raw_mocap -o $WORK/takes.h5 >/dev/null && \
  ${MAAIP[*]} retarget $WORK/takes.h5 --single $WORK/ds.h5 --interaction $WORK/duo.h5 --also-single >/dev/null"
DATA=(--single "$WORK/ds.h5" --interaction "$WORK/duo.h5")

# Two straight iterations then a resume to four, and four straight: same seed, same device.
step train-2 180 "${MAAIP[@]}" train "${DATA[@]}" --preset cpu --device "$DEVICE" --seed 0 --iterations 2 --out "$WORK/split"
step resume-to-4 180 "${MAAIP[@]}" train --resume "$WORK/split" --iterations 4
step train-4 180 "${MAAIP[@]}" train "${DATA[@]}" --preset cpu --device "$DEVICE" --seed 0 --iterations 4 --out "$WORK/straight"
# CUDA kernels need not be bit-reproducible, so this prints the difference instead of asserting 0.
step resume-difference 60 "$PYTHON" -c "
import torch
a = torch.load('$WORK/split/checkpoints/last.pt', map_location='cpu', weights_only=False)
b = torch.load('$WORK/straight/checkpoints/last.pt', map_location='cpu', weights_only=False)
assert a['iteration'] == b['iteration'] == 4, (a['iteration'], b['iteration'])
diff = max(float((a['policy'][k] - b['policy'][k]).abs().max()) for k in a['policy'])
print(f'max |policy parameter difference|, 2 + resume + 2 vs 4 straight: {diff:.3g}')"
step train-bf16 180 "${MAAIP[@]}" train "${DATA[@]}" --preset cpu --device "$DEVICE" --bf16 --iterations 2 --out "$WORK/bf16"

# The paper preset (2048 environments, 1024-1024-512 networks): its per-iteration progress lines
# give agent-steps/s and the time per phase on this machine.
step paper-preset 300 "${MAAIP[@]}" train "${DATA[@]}" --preset paper --device "$DEVICE" --iterations 2 "${PAPER_SIZE[@]}" --out "$WORK/paper"

# A run trained on CUDA, read by a process that sees no GPU (a user's laptop).
step cpu-reads-cuda-run 180 env CUDA_VISIBLE_DEVICES= bash -c "${MAAIP[*]} report damage $WORK/split --episodes 2 --length 60 \
  --out $WORK/reports && ${MAAIP[*]} export $WORK/split -o $WORK/fighter.onnx"

echo "device check: $FAILED step(s) failed; log: $LOG"
exit "$FAILED"
