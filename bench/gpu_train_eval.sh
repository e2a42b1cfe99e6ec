#!/usr/bin/env bash
# One command on the GPU machine (after the wheels are staged): any of benchmark, training (which
# resumes the run already on the machine), Table XI evaluation and missions, packed into at most
# 8 files under $OUT. Every step is switched by an environment variable:
#
#   GPUTEST=1         tests/test_gpu.py (CPU/CUDA agreement, stream ordering), in the background
#                     once the benchmarks are done; GPUTEST="-k fresh_thread" picks tests (pytest
#                     arguments), e.g. the CUDA-only ones that need no CPU kernels compiled
#   BENCH=1           bench/env_steps.py --split at 1024, 4096, 8192 envs (defaults)
#   PROFILE=1         bench/profile_step.py at 4096 envs: GPU time per kernel of one policy step;
#                     PROFILE="1 a:k=v b:k=v" profiles these variants too
#   VARIANTS="a:k=v,k=v b:k=v"  the same bench at 4096 envs for each variant; with PICK=1 the
#                     fastest sane variant (full step, random actions) becomes the training
#                     config of a new run (written to /tmp/train_sets); PICK_FROM="default a"
#                     limits the choice (e.g. leave out a flat-ground reference variant)
#   PRESET=full       train this preset (full, noc, noa) into /tmp/runs/$PRESET; an existing run
#                     there is resumed, else RESUME_FROM=<learner checkpoint> seeds the learner
#                     (a policy file such as corridorpush/policies/full.pt warm-starts it)
#   CMD_S=560         the whole command's wall budget [s]: training stops in time for what follows
#   CLOCK_S=1800      also stop each run where one more iteration would take its training clock
#                     (collection + update time over all its resumes: the snapshot curves'
#                     minutes) past this [s]
#   SETS="k=v ..."    extra --set overrides of a new run
#   CONFIG_FROM=corridorpush/policies/full.pt  new runs from scratch (no RESUME_FROM) take this
#                     checkpoint's config (the shipped one: entropy_coef 0.003, corridor_buffer
#                     0.05, ...) instead of the preset's paper defaults; SETS go on top
#   RUN_NAME=x        train into /tmp/runs/x instead (e.g. a variant seeded with
#                     RESUME_FROM=/tmp/runs/full/model_latest.pt)
#   PRESET="full noc noa" RUN_NAMES="full_scratch noc noa"  train several runs at once, sharing
#                     the GPU for the same budget (see below); RUN_SETS="- k=v k=v,k=v" gives
#                     each new run its own overrides besides SETS
#   SNAPSHOTS=6       bring back up to this many actor-only snapshots (about 2 MB each) of the
#                     checkpoints this command wrote, as <run>_snapshots.tgz, for
#                     bench/snapshot_curve.py (Table XI success against training minutes); 0: none;
#                     SNAPSHOT_CRITICS=1 keeps both critics (policy files of about 4 MB, which
#                     ship and warm-start training: one run with SNAPSHOTS=6 brings back 42 MB)
#   LEARNER=0         leave the learner checkpoints (12 MB a run) on the machine, where the next
#                     command still resumes them: room for more snapshots with three runs
#                     (SNAPSHOTS=4 brings back about 36 MB; with the learners, SNAPSHOTS=2 60 MB)
#   PROFILE_TRAIN=1   bench/profile_train.py at $ENVS envs: env steps alone against the training's
#                     collection and update (the run's SETS, picked variant and RESUME_FROM), the
#                     lines that synchronise; PROFILE_TRAIN=graph also times train.graph_update,
#                     then train.graph_collect beside it
#   GRAPH_GATE=1      new runs get train.graph_update=true where the CUDA test of it passes here
#                     and the graphed update took under 0.8 (or GRAPH_GATE=0.7 ...) of the eager
#                     one's time, else false (without the gate: the default, on for CUDA); timed
#                     by PROFILE_TRAIN=graph where given, else by bench/update_bench.py at $ENVS
#                     envs (the update alone, torch only, about 20 s), whose replay check at the
#                     training's size must pass too
#   COLLECT_GATE=1    new runs get train.graph_collect=true (the learner's side of each rollout
#                     step as two CUDA graphs) where its CUDA test passes here and
#                     bench/graph_train_check.py (toy task, torch only, about 1 minute) trains
#                     alike with it and collects faster, else false (without the gate: the
#                     default, on for CUDA since session 57)
#   REPLAY_CHECK=1    bench/replay_check.py at $ENVS envs with the new runs' config (about a
#                     minute): the graphed learner (update; update + collect) against eager ones
#                     trained on a replay of its Sim's outputs, through a checkpoint and a new
#                     runner half-way; a mode that fails turns its graph off for this command's
#                     new runs (REPLAY_ITERS=4 iterations a mode, at least 2; REPLAY_MODES="update
#                     collect"); LOCKSTEP=300 also runs each mode in lockstep with an eager
#                     learner over 300 iterations of a fresh Sim, 2 recorded and replayed at a
#                     time, both resumed in new runners every LOCKSTEP_RESUME=100 and writing
#                     their checkpoints every train.save_interval (50) as a training does (0.59 s
#                     an iteration at 4 096 envs on an H200, session 48, without the writes)
#   EVAL="full noc"   Table XI for these runs (216 trials per cell), PLAY=1 the missions (Full)
#   PACK_CACHE=1      bring Warp's kernel cache back in parts (carry them as .warpcache_a, ... next time,
#                     in staging calls that run bench/stage_carry.sh)
#   ENVS=4096 TERRAIN=mixed DEV=cuda:0 (BENVS, VENVS: the benchmarks' env counts; BSTEPS=40,
#   BREPEATS=2, BMIN_S=1: their policy steps a timing (at least BMIN_S seconds) and timings a row; DEV=cpu and
#   a few envs make a dry run on a CPU)
#
#   PRESET=full CMD_S=560 BENCH=1 bash bench/gpu_train_eval.sh
set -u
t_start=$(date +%s)
elapsed() { echo $(( $(date +%s) - t_start )); }
left() { local s=$(( CMD_S - $(elapsed) - ${1:-30} )); echo $(( s > 1 ? s : 1 )); }   # [s] of the budget, keeping $1 in hand
. /tmp/devenv.sh
export WARP_CACHE_PATH=${WARP_CACHE_PATH:-/tmp/warpcache} PYTHONPATH=$PWD:${PYTHONPATH:-}
# a Warp kernel cache brought back from an earlier machine (PACK_CACHE=1), its parts carried in
# the staging calls and kept in /tmp/carry/warpcache by bench/stage_carry.sh (a carried path is
# there for its own call only), or carried into this call: saves minutes of compilation
bash bench/stage_carry.sh > /dev/null
if ls /tmp/carry/warpcache/warpcache.tar.xz.part* >/dev/null 2>&1 && [ ! -d "$WARP_CACHE_PATH" ]; then
  mkdir -p "$WARP_CACHE_PATH" && cat /tmp/carry/warpcache/warpcache.tar.xz.part* | tar -C "$WARP_CACHE_PATH" -xJ \
    || { echo "kernel cache parts incomplete: compiling from scratch"; rm -rf "$WARP_CACHE_PATH"; }
fi
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT" /tmp/runs /tmp/logs /tmp/bench
# CUDA modules in the cache: cubin where the driver is older than Warp's toolkit, else PTX (a
# newer driver passes the carried cubins over and compiles PTX: the count of PTX files shows it)
n_mods() { echo "$(find "$WARP_CACHE_PATH" -name "*.cubin" 2>/dev/null | wc -l) cubin + $(find "$WARP_CACHE_PATH" -name "*.ptx" 2>/dev/null | wc -l) PTX"; }
n_cached=$(n_mods)   # what the carried cache brought
cache_line() {   # cache_line WHEN_START WHEN_NOW NOTE: NOTE only where modules were compiled since
  local now; now=$(n_mods); local note="nothing compiled here"; [ "$now" != "$n_cached" ] && note=$3
  echo "warp kernel cache: $n_cached modules $1, $now $2 ($note)" | tee -a "$SUM"; }
SUM="$OUT/summary.txt"
DEV=${DEV:-cuda:0}; CMD_S=${CMD_S:-560}; ENVS=${ENVS:-4096}; BENVS=${BENVS:-1024 4096 8192}; VENVS=${VENVS:-4096}; TERRAIN=${TERRAIN:-mixed}; PRESET=${PRESET:-}
EVAL=${EVAL:-}; post=45   # after training: the learner checkpoint split, the tarballs
[ "${SNAPSHOTS:-6}" -gt 0 ] && post=$(( post + 20 ))   # and the snapshots
[ -n "$EVAL" ] && post=$(( post + 60 + 40 * $(echo $EVAL | wc -w) ))
[ -n "${PLAY:-}" ] && post=$(( post + 90 ))
{ nvidia-smi --query-gpu=name,memory.total --format=csv,noheader; git log -1 --format='commit %h %s'; } | tee "$SUM"

if [ -n "${BENCH:-}" ]; then
  timeout $(left) python3 bench/env_steps.py --device $DEV --envs $BENVS --steps ${BSTEPS:-40} --min-time-s ${BMIN_S:-1} --repeats ${BREPEATS:-2} --split \
      --terrain "$TERRAIN" --out /tmp/bench/default > /tmp/logs/bench_default.log 2>&1
  echo "bench exit $? ($(elapsed) s)" | tee -a "$SUM"; grep -a "envs \|^|\|ms per\|Device" /tmp/logs/bench_default.log | tee -a "$SUM"
fi
if [ -n "${PROFILE:-}" ]; then
  # per-kernel GPU time of one policy step (bench/profile_step.py), PROFILE="name:k=v ..." adds variants
  pargs=(); for v in ${PROFILE#1}; do pargs+=(--variant "$v"); done
  python3 bench/profile_step.py --device $DEV --envs $VENVS --steps 10 --terrain "$TERRAIN" \
      --out /tmp/bench/profile "${pargs[@]}" > /tmp/logs/profile.log 2>&1
  echo "profile exit $? ($(elapsed) s)" | tee -a "$SUM"; grep -a "^## \|^graph wall\|^sanity" /tmp/logs/profile.log | tee -a "$SUM"
  grep -a "^| " /tmp/logs/profile.log | head -n 14 | tee -a "$SUM"
fi
if [ -n "${VARIANTS:-}" ]; then
  vargs=(); for v in $VARIANTS; do vargs+=(--variant "$v"); done
  # bounded by the command's budget: rows finished before the limit still reach the summary
  timeout $(left) python3 bench/env_steps.py --device $DEV --envs $VENVS --steps ${BSTEPS:-40} --min-time-s ${BMIN_S:-1} --repeats ${BREPEATS:-2} --split \
      --terrain "$TERRAIN" --out /tmp/bench/variants "${vargs[@]}" > /tmp/logs/bench_variants.log 2>&1
  echo "variant bench exit $? ($(elapsed) s)" | tee -a "$SUM"; grep -a "envs \|^|" /tmp/logs/bench_variants.log | tee -a "$SUM"
  if [ -n "${PICK:-}" ]; then
    python3 - /tmp/bench/variants/env_steps.json "${PICK_FROM:-}" "$ENVS" > /tmp/train_sets <<'PY'
import json, sys
allowed = sys.argv[2].split()
rows = [r for r in json.load(open(sys.argv[1]))["rows"]
        if r.get("sane") and (not allowed or r["variant"] in allowed)]
rows = [r for r in rows if r["envs"] == int(sys.argv[3])] or rows   # at the training's env count
best = max(rows, key=lambda r: r["full"])
print(" ".join("sim." + kv for kv in best["overrides"]))
print(f"picked {best['variant']} ({best['full']:,.0f} env-steps/s)", file=sys.stderr)
PY
    echo "training overrides picked: '$(cat /tmp/train_sets)'" | tee -a "$SUM"
  fi
fi
if [ -n "${PROFILE_TRAIN:-}" ]; then
  # where a training iteration's time goes (bench/profile_train.py), with the run's config
  pt=(); for kv in ${SETS:-} $(cat /tmp/train_sets 2>/dev/null); do pt+=(--set "$kv"); done
  [ -n "${RESUME_FROM:-}" ] && pt+=(--checkpoint "$RESUME_FROM")
  [ -z "${RESUME_FROM:-}" ] && [ -n "${CONFIG_FROM:-}" ] && pt+=(--config-from "$CONFIG_FROM")
  [ "$PROFILE_TRAIN" = graph ] && pt+=(--graph-update --graph-collect)
  pp=(${PRESET:-full})   # the first run's preset where several train (session 41: "full full" failed)
  rm -f /tmp/bench/profile_train/profile_train.json   # GRAPH_GATE must not read an earlier command's
  timeout $(( $(left) < 240 ? $(left) : 240 )) python3 bench/profile_train.py --device $DEV --envs $ENVS --preset "${pp[0]}" \
      --iterations 3 --out /tmp/bench/profile_train "${pt[@]}" > /tmp/logs/profile_train.log 2>&1
  echo "profile_train exit $? ($(elapsed) s)" | tee -a "$SUM"
  grep -a "^|\|share\|^\* \|sanity" /tmp/logs/profile_train.log | head -n 40 | tee -a "$SUM"
fi
if [ -n "${GRAPH_GATE:-}" ]; then
  # train.graph_update for the new runs of this command only where its CUDA test passes here and
  # the graphed update took under GRAPH_GATE x the eager one's time: in the profile above
  # (PROFILE_TRAIN=graph), else in bench/update_bench.py (torch only), whose replay check must pass
  timeout 180 python3 -m pytest -q -p no:cacheprovider tests/test_gpu.py -k graph_update \
      > /tmp/logs/graph_gate_test.log 2>&1
  rm -f /tmp/bench/update_bench/update_bench.json    # never an earlier command's
  if [ "${PROFILE_TRAIN:-}" != graph ]; then
    timeout $(( $(left) < 150 ? $(left) : 150 )) python3 bench/update_bench.py --device $DEV \
        --envs $ENVS --updates 4 --out /tmp/bench/update_bench > /tmp/logs/update_bench.log 2>&1
    echo "update_bench exit $? ($(elapsed) s)" | tee -a "$SUM"
  fi
  python3 - "$GRAPH_GATE" /tmp/logs/graph_gate_test.log /tmp/bench/profile_train/profile_train.json \
      /tmp/bench/update_bench/update_bench.json "${PROFILE_TRAIN:-}" \
      >> /tmp/train_sets 2>> "$SUM" <<'PY'
import json, re, sys
ratio = 0.8 if sys.argv[1] == "1" else float(sys.argv[1])
log = open(sys.argv[2]).read()
passed = re.search(r"\b1 passed\b", log) is not None and " failed" not in log
def load(path):
    try:
        return json.load(open(path)), None
    except (OSError, ValueError) as e:
        return {}, str(e)
if sys.argv[5] == "graph":                       # the profile's whole-iteration timing
    res, err = load(sys.argv[3])
    g = res.get("graph_update") or {"error": f"no profile: {err}" if err else "not timed"}
    if "error" not in g:
        g = dict(g, eager_s=res["learn_s"], graph_s=g["learn_s"], replay="not run")
else:                                            # the update alone, with its replay check
    res, err = load(sys.argv[4])
    if err:
        g = {"error": f"no update bench: {err}"}
    else:
        m, rc = res["modes"], res.get("replay_check") or {}
        g = {"skipped_updates": m["eager"]["skipped_updates"] + m["graph"]["skipped_updates"],
             "eager_s": m["eager"]["update_s"], "graph_s": m["graph"]["update_s"],
             "replay": "passed" if rc.get("passed") else "FAILED"}
fast = ("error" not in g and g["skipped_updates"] == 0 and g["replay"] != "FAILED"
        and g["graph_s"] < ratio * g["eager_s"])
timing = g.get("error") or (f"update {g['graph_s']:.3f} s graphed, {g['eager_s']:.3f} s eager, "
                            f"replay check {g['replay']}")
setting = f"train.graph_update={'true' if passed and fast else 'false'}"   # the default would graph
print(f"graph gate: test {'passed' if passed else 'NOT passed'}; {timing}; {setting}", file=sys.stderr)
print(setting)
PY
  tail -n 3 /tmp/logs/graph_gate_test.log | tee -a "$SUM"
fi
if [ -n "${COLLECT_GATE:-}" ]; then
  # train.graph_collect=true for the new runs of this command only where its CUDA test passes here
  # and bench/graph_train_check.py (the toy task, torch only) trains with it (and the graphed
  # update) as the eager run does, within the eager runs' own spread, and collects faster
  timeout 240 python3 -m pytest -q -p no:cacheprovider tests/test_gpu.py -k graph_collect \
      > /tmp/logs/collect_gate_test.log 2>&1
  rm -rf /tmp/bench/graph_train_check                 # never an earlier command's
  timeout $(( $(left) < 150 ? $(left) : 150 )) python3 bench/graph_train_check.py --device $DEV \
      --envs $ENVS --iterations 20 --resume-iterations 10 --out /tmp/bench/graph_train_check \
      > /tmp/logs/graph_train_check.log 2>&1
  echo "graph_train_check exit $? ($(elapsed) s)" | tee -a "$SUM"
  grep -a "^|\|same training\|control" /tmp/logs/graph_train_check.log | tee -a "$SUM"
  python3 - /tmp/logs/collect_gate_test.log /tmp/bench/graph_train_check/graph_train_check.json \
      >> /tmp/train_sets 2>> "$SUM" <<'PY'
import json, re, sys
log = open(sys.argv[1]).read()
passed = re.search(r"\b1 passed\b", log) is not None and " failed" not in log
worst = lambda c: max([c["max_rel_param_diff"], *c["max_rel_record_diff"].values()])  # noqa: E731
try:
    res = json.load(open(sys.argv[2]))
    m, check, control = res["modes"], res["check"], res["control"]
    same = check["passed"] or worst(check) <= 10 * worst(control)
    e, g = m["eager"]["collection_s"], m["graph"]["collection_s"]
    timing = (f"toy collection {g * 1e3:.1f} ms graphed, {e * 1e3:.1f} ms eager; training "
              f"{'alike' if same else 'NOT alike'} ({worst(check):.1e} apart, eager runs "
              f"{worst(control):.1e})")
    fast = same and g < e and m["graph"]["graph_captured"]
except (OSError, ValueError, KeyError) as err:
    timing, fast = f"no graph_train_check: {err}", False
setting = f"train.graph_collect={'true' if passed and fast else 'false'}"
print(f"collect gate: test {'passed' if passed else 'NOT passed'}; {timing}; {setting}",
      file=sys.stderr)
print(setting)
PY
  tail -n 3 /tmp/logs/collect_gate_test.log | tee -a "$SUM"
fi
if [ -n "${REPLAY_CHECK:-}" ]; then
  # the graphed learner against an eager one trained on a replay of its Sim's outputs, at the
  # training's size and config (bench/replay_check.py, about a minute): a mode that fails turns
  # its graph off for the new runs of this command
  rc=(); for kv in ${SETS:-}; do rc+=(--set "$kv"); done
  src=${RESUME_FROM:-${CONFIG_FROM:-}}; seeds0=(${RESUME_FROMS:-})   # else the first run's seed
  [ -z "$src" ] && [ -n "${seeds0[0]:-}" ] && [ "${seeds0[0]}" != "-" ] && src=${seeds0[0]}
  [ -n "$src" ] && rc+=(--config-from "$src")
  pp=(${PRESET:-full}); [ -z "$src" ] && rc+=(--preset "${pp[0]}")
  rm -rf /tmp/bench/replay_check
  ls=(); [ "${LOCKSTEP:-0}" -gt 0 ] && ls=(--lockstep $LOCKSTEP --chunk 2 --resume-every ${LOCKSTEP_RESUME:-100})
  modes=(${REPLAY_MODES:-update collect})
  cap=$(( 240 + ${LOCKSTEP:-0} * ${#modes[@]} ))
  timeout $(( $(left) < cap ? $(left) : cap )) python3 bench/replay_check.py --device $DEV \
      --envs $ENVS --iterations ${REPLAY_ITERS:-4} --resume-at $(( (${REPLAY_ITERS:-4} + 1) / 2 )) \
      --modes "${modes[@]}" "${ls[@]}" \
      --set sim.terrain.kind=\"$TERRAIN\" "${rc[@]}" --out /tmp/bench/replay_check \
      > /tmp/logs/replay_check.log 2>&1
  echo "replay_check exit $? ($(elapsed) s)" | tee -a "$SUM"
  grep -a "^|\|^torch\|^In lockstep\|not sane" /tmp/logs/replay_check.log | tee -a "$SUM"
  grep -a "^lockstep:" /tmp/logs/replay_check.log | tail -n 1 | tee -a "$SUM"   # after a timeout too
  python3 - /tmp/bench/replay_check/replay_check.json >> /tmp/train_sets 2>> "$SUM" <<'PY'
import json, sys
try:
    modes = json.load(open(sys.argv[1]))["modes"]
except (OSError, ValueError, KeyError) as err:
    print(f"replay check: no result ({err}); the graphs keep their settings", file=sys.stderr)
    sys.exit(0)
for mode, key in (("update", "train.graph_update"), ("collect", "train.graph_collect")):
    if mode in modes and not modes[mode]["passed"]:
        print(f"{key}=false")
        print(f"replay check: {mode} FAILED; {key}=false for new runs", file=sys.stderr)
PY
  cp /tmp/bench/replay_check/replay_check.* /tmp/logs/ 2>/dev/null   # into results.tgz
fi
if [ -n "${BENCH:-}${VARIANTS:-}${PROFILE:-}${PROFILE_TRAIN:-}" ]; then
  cache_line "before the benchmarks" "after" "the difference was compiled here"
fi
if [ -n "${GPUTEST:-}" ]; then
  # in the background, after the timed benchmarks (its CUDA tests must not share the GPU with a
  # timing): its CPU half compiles Warp's CPU kernels (minutes on a bare machine) on the cores
  # that training leaves idle; reported before the results are packed
  gt=(); [ "$GPUTEST" != 1 ] && gt=($GPUTEST)
  ( timeout $(left 60) python3 -m pytest -q -x -p no:cacheprovider tests/test_gpu.py "${gt[@]}" \
      > /tmp/logs/gputest.log 2>&1; echo "exit $?" >> /tmp/logs/gputest.log ) &
  gputest_pid=$!
fi
[ -n "${BENCH:-}${VARIANTS:-}${PROFILE:-}${PROFILE_TRAIN:-}" ] && tar -C /tmp -czf "$OUT/bench.tgz" bench logs 2>/dev/null

train_run() {   # $1 run name, $2 preset, $3 budget [s], $4 seed checkpoint of a new run (or ""),
                # $5 the new run's own overrides (k=v,k=v or ""): trains /tmp/runs/$1, resuming
                # it where it already exists (a resumed run keeps the config it was started with)
  local NAME=$1 RUN=/tmp/runs/$1; local args=(--preset "$2" --num-envs "$ENVS" --device $DEV --max-iterations 100000 --run-dir "$RUN")
  if [ -f "$RUN/model_latest.pt" ]; then args+=(--resume "$RUN")
  else
    [ -n "$4" ] && args+=(--resume "$4")
    [ -z "$4" ] && [ -n "${CONFIG_FROM:-}" ] && args+=(--config-from "$CONFIG_FROM")
    for kv in ${SETS:-} ${5//,/ } $(cat /tmp/train_sets 2>/dev/null) sim.terrain.kind=\"$TERRAIN\"; do args+=(--set "$kv"); done
  fi
  [ -n "${CLOCK_S:-}" ] && args+=(--clock-limit-s "$CLOCK_S")
  echo "train $NAME ($2) for $3 s: ${args[*]}" | tee -a "$SUM"
  python3 -m corridorpush train "${args[@]}" --time-limit-s "$3" >> /tmp/logs/train_$NAME.log 2>&1
  echo "train $NAME exit $? at $(elapsed) s" | tee -a "$SUM"
  grep -a "^\[it\|rror\|Traceback" /tmp/logs/train_$NAME.log | tail -n 4 | tee -a "$SUM"
}
bring_back() {   # $1 run name: its policy, learner checkpoint and snapshots under $OUT
  local NAME=$1 RUN=/tmp/runs/$1 pol="$OUT/$1_policy.pt"
  [ "$n_runs" -gt 1 ] && pol=/tmp/snap_$NAME/${NAME}_policy.pt   # packed with the snapshots
  rm -rf /tmp/${NAME}_learner.pt /tmp/snap_$NAME && mkdir -p /tmp/snap_$NAME
  # policy-only copy (small, ships) and a learner checkpoint without the Sim state (resumes the
  # learner on a fresh machine), split under the 16 MiB a returned file may have; nothing when
  # the run wrote no checkpoint (a stale learner file of an earlier command must not come back)
  if [ ! -f "$RUN/model_latest.pt" ]; then
    echo "no checkpoint in $RUN: nothing to bring back" | tee -a "$SUM"; return
  fi
  python3 - "$RUN/model_latest.pt" "$pol" /tmp/${NAME}_learner.pt <<'PY'
import sys, torch
from corridorpush.learn.checkpoint import policy_checkpoint, portable_learner
ck = torch.load(sys.argv[1], map_location="cpu", weights_only=False)
torch.save(portable_learner(ck), sys.argv[3])
torch.save(policy_checkpoint(ck), sys.argv[2])
PY
  [ "${LEARNER:-1}" != 0 ] && split -b 15m -d /tmp/${NAME}_learner.pt "$OUT/${NAME}_learner.pt.part"
  if [ "${SNAPSHOTS:-6}" -gt 0 ]; then
    python3 - "$RUN" /tmp/stamp_train_$NAME "${SNAPSHOTS:-6}" /tmp/snap_$NAME "${SNAPSHOT_CRITICS:-0}" <<'PY'
import os, re, sys, torch
from pathlib import Path
from corridorpush.learn.checkpoint import actor_snapshot, policy_checkpoint
run, stamp = Path(sys.argv[1]), os.path.getmtime(sys.argv[2])
k, dest = int(sys.argv[3]), sys.argv[4]
small = policy_checkpoint if sys.argv[5] == "1" else actor_snapshot   # critics kept: shippable
files = sorted((f for f in run.glob("model_*.pt") if re.fullmatch(r"model_\d+\.pt", f.name)
                and f.stat().st_mtime > stamp), key=lambda f: int(f.stem.split("_")[1]))
pick = [files[round(i * (len(files) - 1) / max(k - 1, 1))] for i in range(min(k, len(files)))]
for f in dict.fromkeys(pick):
    torch.save(small(torch.load(f, map_location="cpu", weights_only=False)),
               f"{dest}/{run.name}_{f.stem}.pt")
print(f"snapshots: {len(set(pick))} of {len(files)} checkpoints")
PY
  fi
  [ -n "$(ls /tmp/snap_$NAME)" ] && tar -C /tmp/snap_$NAME -czf "$OUT/${NAME}_snapshots.tgz" .
}

# PRESET="full noc noa" trains several runs at once on the one GPU (RUN_NAMES="full_scratch noc
# noa" names them; default: the presets' names), each for the whole budget: the GPU time-slices
# between them, so the runs compare at equal wall time and equal share of the device.
# RESUME_FROMS="a.pt - c.pt" seeds new runs one by one ("-": from scratch; default: RESUME_FROM
# for each). RUN_SETS="- sim.corridor.corner_fraction=0.2 train.entropy_coef=0.005,train.gamma=0.99"
# gives new runs their own --set overrides, one entry a run ("-": none; k=v pairs joined by
# commas, so a value holding a comma goes in SETS, which every new run gets): one change a run,
# side by side on the same GPU share. With more than one run each run's policy file travels
# inside its snapshots tarball (8 files come back; with three runs SNAPSHOTS=2 keeps what comes back under the 64 MiB a call
# returns: a learner checkpoint is 12 MB, a snapshot 2 MB, a policy file 4 MB).
presets=($PRESET); names=(${RUN_NAMES:-${RUN_NAME:-$PRESET}}); n_runs=${#presets[@]}
seeds=(${RESUME_FROMS:-}); [ ${#seeds[@]} -eq 0 ] && for p in "${presets[@]}"; do seeds+=("${RESUME_FROM:--}"); done
if [ "$n_runs" -gt 0 ]; then
  [ ${#names[@]} -eq "$n_runs" ] || { echo "RUN_NAMES must name each of the $n_runs presets" | tee -a "$SUM"; exit 2; }
  [ ${#seeds[@]} -eq "$n_runs" ] || { echo "RESUME_FROMS must give each of the $n_runs presets a checkpoint or -" | tee -a "$SUM"; exit 2; }
  run_sets=(${RUN_SETS:-}); [ ${#run_sets[@]} -eq 0 ] && for p in "${presets[@]}"; do run_sets+=(-); done
  [ ${#run_sets[@]} -eq "$n_runs" ] || { echo "RUN_SETS must give each of the $n_runs presets its overrides (k=v,k=v) or -" | tee -a "$SUM"; exit 2; }
  for n in "${names[@]}"; do touch /tmp/stamp_train_$n; done; sleep 1   # newer checkpoints are this command's
  budget=$(left $(( post + 15 * (n_runs - 1) )))
  pids=(); for i in "${!presets[@]}"; do s=${seeds[$i]}; [ "$s" = - ] && s=""; r=${run_sets[$i]}; [ "$r" = - ] && r=""
    train_run "${names[$i]}" "${presets[$i]}" "$budget" "$s" "$r" & pids+=($!); done
  wait "${pids[@]}"
  pids=(); for n in "${names[@]}"; do bring_back "$n" & pids+=($!); done; wait "${pids[@]}"
  # a run's first iteration compiles what the carried cache lacks, on the run's clock
  cache_line "at the start" "after training" "the difference was compiled here; PACK_CACHE=1 brings it back"
fi

ck=()
for name in $EVAL; do
  [ -f /tmp/runs/$name/model_latest.pt ] && ck+=("$name=/tmp/runs/$name/model_latest.pt")
done
if [ -n "$EVAL" ]; then
  t1=$(date +%s)
  timeout $(( 40 + 40 * ${#ck[@]} )) python3 -m corridorpush evaluate --checkpoint "${ck[@]}" --trials 216 \
      --device $DEV --out /tmp/eval --compare-paper --plot --plot-per-cell 1 > /tmp/logs/eval.log 2>&1
  echo "evaluate exit $? after $(( $(date +%s) - t1 )) s" | tee -a "$SUM"; tail -n 30 /tmp/logs/eval.log >> "$SUM"
fi
if [ -n "${PLAY:-}" ]; then
  timeout 90 python3 -m corridorpush play --mission all --checkpoint /tmp/runs/full/model_latest.pt \
      --device $DEV --out /tmp/play --repeats 8 > /tmp/logs/play.log 2>&1
  echo "play exit $?" | tee -a "$SUM"; tail -n 8 /tmp/logs/play.log >> "$SUM"
fi
if [ -n "${gputest_pid:-}" ]; then
  wait "$gputest_pid"
  echo "gpu tests ($(elapsed) s): $(grep -a -E 'passed|failed|skipped|error|^exit' /tmp/logs/gputest.log | tail -n 2 | tr '\n' ' ')" | tee -a "$SUM"
fi
for r in /tmp/runs/*/; do cp "$r/progress.csv" /tmp/logs/progress_$(basename "$r").csv 2>/dev/null
  cp "$r/config.json" /tmp/logs/config_$(basename "$r").json 2>/dev/null; done
tar -C /tmp -czf "$OUT/results.tgz" logs $( [ -d /tmp/eval ] && echo eval ) $( [ -d /tmp/play ] && echo play ) 2>/dev/null
if [ -n "${PACK_CACHE:-}" ]; then   # the kernel cache for the next machine, under 16 MiB a file
  tar -C "$WARP_CACHE_PATH" -cf - . | xz -T0 -4 | split -b 15m -d - "$OUT/warpcache.tar.xz.part"
fi
echo "done at $(elapsed) s" | tee -a "$SUM"; ls -la "$OUT"
