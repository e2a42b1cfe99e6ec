#!/usr/bin/env bash
# Runs on the GPU machine in a staging call, after `bash .devwheels/pK/stage.sh`: a path carried
# into a call is there for that call only (the next call's working tree no longer has it), so
# what was carried is copied to /tmp/carry, which lasts as long as the machine stays warm:
#   .warpcache_*/warpcache.tar.xz.part*  -> /tmp/carry/warpcache/ (bench/gpu_train_eval.sh
#                                            unpacks the parts once all are there)
#   .resume*/*                           -> /tmp/carry/resume/    (RESUME_FROM=/tmp/carry/resume/x;
#                                            .resume, .resume_s28, ...: as many 12 MB learner
#                                            checkpoints as fit a call beside the tree)
set -eu
mkdir -p /tmp/carry/warpcache /tmp/carry/resume
for f in .warpcache_*/warpcache.tar.xz.part*; do [ -f "$f" ] && cp "$f" /tmp/carry/warpcache/; done
for f in .resume*/*; do [ -f "$f" ] && cp "$f" /tmp/carry/resume/; done
echo "carried so far: $(ls /tmp/carry/warpcache /tmp/carry/resume | tr '\n' ' ')"
