#!/usr/bin/env bash
# Repacks the wheels that ../shared/tools/device-wheels downloaded (.devwheels/p1..pN: the wheels as
# zip files, about 185 MB, four calls to the GPU machine) into fewer calls: the wheels' contents
# unpacked, without the packages' own tests and examples (and MuJoCo's `experimental` viewer), as
# one xz tarball (about 110 MB) cut into three parts of about 37 MB that each fit one call beside
# the working tree (about 14 MB since session 28 shipped the ablations), the kernel cache
# (.warpcache_a, 2-3 MB) or a learner checkpoint (12 MB) within the 64 MiB a call carries. Since
# session 57 the cache and the learner of the run in progress are in git, so they travel in the
# tree (about 50 MB with them: parts of 15 MB, eight calls) and no call carries them.
#
# Usage, from the project's root, after ../shared/tools/device-wheels:
#     bash bench/pack_wheels.sh            # -> .devwheels/q1 .. qM, each with stage.sh
#     PART_BYTES=30000000 RESPLIT=1 bash bench/pack_wheels.sh
#                                          # cuts the tarball of the q parts there again, smaller,
#                                          # without unpacking (seconds; for a working tree grown
#                                          # past what a call carries beside one part)
# Then on the GPU machine, one call per part, one right after another:
#     carry [".devwheels/q1"], command "bash .devwheels/q1/stage.sh && bash bench/stage_carry.sh"
#     ...
#     carry [".devwheels/qM"], command "bash .devwheels/qM/stage.sh && bash bench/stage_carry.sh && <work>"
# The last stage.sh unpacks everything into /tmp/site and writes /tmp/devenv.sh (the same layout
# as the device-wheels parts make with pip --target, so bench/gpu_train_eval.sh works either way).
set -euo pipefail
cap=${PART_BYTES:-40000000}          # bytes a part; the call's budget is 67 108 864
root=$(git rev-parse --show-toplevel)
cd "$root"
src=.devwheels
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
if [[ -n ${RESPLIT:-} ]]; then
  parts=$(ls $src/q*/site.tar.xz.part* 2> /dev/null | sort -t q -k2 -n) || true
  [[ -n $parts ]] || { echo "RESPLIT=1: no $src/q*/site.tar.xz.part*" >&2; exit 2; }
  cat $parts > "$work/site.tar.xz"
  xz -t "$work/site.tar.xz" 2> /dev/null \
    || { echo "RESPLIT=1: the q parts do not make one xz tarball" >&2; exit 2; }
else
[[ -f $src/p1/stage.sh ]] || { echo "run ../shared/tools/device-wheels first (no $src/p1)" >&2; exit 2; }
index=$(ls $src/p*/index.txt)
cat $src/p*/chunk.* > "$work/blob"
python3 - "$work" "$index" <<'CUT'
import os, sys
work, index = sys.argv[1:]
blob = open(os.path.join(work, "blob"), "rb").read()
off = 0
for line in open(index).read().split("\n")[1:]:
    if line.strip():
        name, size = line.split()
        open(os.path.join(work, name), "wb").write(blob[off:off + int(size)])
        off += int(size)
assert off == len(blob), f"index covers {off} of {len(blob)} bytes"
CUT
rm "$work/blob"
mkdir "$work/site"
for w in "$work"/*.whl; do python3 -m zipfile -e "$w" "$work/site/"; done
rm -rf "$work"/site/{warp/tests,warp/examples,newton/tests,newton/examples,mujoco/experimental}
echo "unpacked: $(du -sh "$work/site" | cut -f1); compressing (about 3 minutes on 2 cores)"
tar -C "$work/site" -cf - . | xz -T0 -9 > "$work/site.tar.xz"
fi
size=$(stat -c %s "$work/site.tar.xz")
n=$(( (size + cap - 1) / cap ))
rm -rf $src/q*
split -n "$n" -d -a 2 "$work/site.tar.xz" "$work/site.tar.xz.part"
for k in $(seq 1 "$n"); do
  d=$src/q$k; mkdir -p "$d"
  mv "$work/site.tar.xz.part$(printf %02d $((k - 1)))" "$d/"
  cat > "$d/stage.sh" <<STAGE
#!/usr/bin/env bash
# Runs on the GPU machine: keeps this part in /tmp/devwheels_q; once all $n are there, unpacks them
# into /tmp/site and writes /tmp/devenv.sh. Written by bench/pack_wheels.sh.
set -e
here=\$(cd "\$(dirname "\$0")" && pwd)
mkdir -p /tmp/devwheels_q && cp "\$here"/site.tar.xz.part* /tmp/devwheels_q/
cd /tmp/devwheels_q
have=\$(ls site.tar.xz.part* | wc -l)
if [[ ! -f /tmp/devenv.sh ]]; then
  if [[ \$have -lt $n ]]; then
    [[ $k -lt $n ]] && { echo "staged q$k (\$have of $n parts)"; exit 0; }
    echo "only \$have of $n parts here: the machine went cold; start again with q1"; exit 3
  fi
  mkdir -p /tmp/site && cat site.tar.xz.part* | xz -d | tar -C /tmp/site -xf -
  echo 'export PYTHONPATH=/tmp/site:\${PYTHONPATH:-}; export PYTHONUNBUFFERED=1' > /tmp/devenv.sh
fi
. /tmp/devenv.sh
python3 -c "import warp, newton, mujoco_warp; print('warp', warp.__version__, '| newton', newton.__version__, '| mujoco_warp ok')"
STAGE
  chmod +x "$d/stage.sh"
done
sha=$(sha256sum "$work/site.tar.xz" | cut -c1-16)
echo "$n parts of <= $cap bytes (tarball $size bytes, sha256 $sha...):"
ls -l $src/q*/site.tar.xz.part*
