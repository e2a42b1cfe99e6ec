#!/usr/bin/env bash
# One GPU command: train Full for $TRAIN_S seconds, evaluate it (Table XI), play the missions,
# and leave small results under $OUT. Usage (on the GPU machine, after the wheels are staged):
#   TRAIN_S=400 TERRAIN=flat bash bench/gpu_train_eval.sh
set -u
. /tmp/devenv.sh
export WARP_CACHE_PATH=${WARP_CACHE_PATH:-/tmp/warpcache} PYTHONPATH=$PWD:${PYTHONPATH:-}
OUT=${OUT:-/tmp/out}; RUN=/tmp/runs/full; mkdir -p "$OUT" "$RUN"
TRAIN_S=${TRAIN_S:-400}; TERRAIN=${TERRAIN:-mixed}; ENVS=${ENVS:-4096}
nvidia-smi --query-gpu=name --format=csv,noheader | tee "$OUT/device.txt"
if [ -n "${GPUTEST:-}" ]; then
  timeout 90 python3 -m pytest -q -x -p no:cacheprovider tests/test_gpu.py > "$OUT/gputest.log" 2>&1
  echo "gpu tests exit $?"; tail -n 3 "$OUT/gputest.log"
fi
if [ -n "${BENCH:-}" ]; then
  python3 bench/env_steps.py --device cuda:0 --envs 4096 --steps 60 --repeats 2 \
      --terrain "$TERRAIN" --out "$OUT" 2>&1 | grep -a "envs \|^|\|Device\|refusing\|Error"
fi
t0=$(date +%s)
python3 -m corridorpush train --num-envs "$ENVS" --device cuda:0 --max-iterations 5000 \
    --run-dir "$RUN" --time-limit-s "$TRAIN_S" --set sim.terrain.kind=\"$TERRAIN\" \
    ${RESUME:+--resume "$RUN"} > /tmp/train.log 2>&1
echo "train exit $? after $(( $(date +%s) - t0 )) s" | tee -a "$OUT/device.txt"
grep -a "^\[it\|error\|Error\|Traceback" /tmp/train.log | tail -n 12
# a policy-only copy of the checkpoint (the full one carries the Sim state: too big to bring back)
python3 - "$RUN/model_latest.pt" "$OUT/full_policy.pt" <<'PY'
import sys, torch
ck = torch.load(sys.argv[1], map_location="cpu", weights_only=False)
# keep every key (read_checkpoint checks them) but drop the bulky resume-only state
ck["env"], ck["obs"], ck["algorithm"] = {}, None, {}
ck["policy_only"] = True
torch.save(ck, sys.argv[2])
print("policy checkpoint keys", sorted(ck))
PY
cp "$RUN/progress.csv" "$RUN/config.json" "$OUT/" 2>/dev/null
grep -a "^\[it" /tmp/train.log > "$OUT/train_progress.log"
t1=$(date +%s)
timeout ${EVAL_TIMEOUT:-150} python3 -m corridorpush evaluate --checkpoint full="$RUN/model_latest.pt" --trials 216 \
    --device cuda:0 --out /tmp/eval --compare-paper --plot --plot-per-cell 1 > /tmp/eval.log 2>&1
echo "evaluate exit $? after $(( $(date +%s) - t1 )) s" | tee -a "$OUT/device.txt"
tail -n 14 /tmp/eval.log
timeout ${PLAY_TIMEOUT:-90} python3 -m corridorpush play --mission all --checkpoint "$RUN/model_latest.pt" --device cuda:0 \
    --out /tmp/play --usd --repeats 8 > /tmp/play.log 2>&1
echo "play exit $?" | tee -a "$OUT/device.txt"; tail -n 8 /tmp/play.log
tar -C /tmp -czf "$OUT/results.tgz" eval play eval.log play.log train.log 2>/dev/null
ls -la "$OUT"
