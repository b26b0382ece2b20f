#!/usr/bin/env bash
# The GPU stages (jaxrl_cc.bench.stages) on a machine with the wheels carried in .whl, from the repo root:
#
#   OUT=/path/to/folder bash experiments/gpu_stages.sh STAGE [STAGE ...] [KEY=VALUE ...]
#
# `python -m jaxrl_cc.bench stages` lists the stages and their options; docs/benchmarks.md says how
# they run. This installs the carried wheels (built by experiments/gpu_wheels.sh) and then hands over
# to the launcher, python -m jaxrl_cc.bench.launch. DEADLINE_S (590) is the time all the stages share;
# SAVE_JAX_CACHE=1 hands the compilation cache back as $OUT/jax_cache.tgz.
set -u
: "${OUT:?set OUT to the folder whose files come back}"
if ls .whl/*.whl >/dev/null 2>&1; then
  # one wheel per package (the highest version of each): pip refuses two versions of one together
  wheels=$(ls .whl/*.whl | sort -V | awk -F/ '{split($NF, p, "-"); w[tolower(p[1])] = $0} END {for (k in w) print w[k]}')
  # a later command on the same warm machine finds the same wheels installed (a stamp of names and sizes)
  stamp=$(ls -l $wheels | awk '{print $5, $NF}' | md5sum)
  if [ "$(cat /tmp/site/.wheels_stamp 2>/dev/null)" != "$stamp" ]; then
    python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target /tmp/site $wheels || exit 1
    echo "$stamp" > /tmp/site/.wheels_stamp
  fi
  export PYTHONPATH=/tmp/site:$PWD
else
  export PYTHONPATH=$PWD${PYTHONPATH:+:$PYTHONPATH}  # the packages installed already (a user's own GPU)
fi
export PYTHONUNBUFFERED=1
python3 -c "import gymnasium" 2>/dev/null || { echo "gymnasium is missing: build .whl with experiments/gpu_wheels.sh"; exit 1; }
# later stages (and later commands on a warm machine) reuse the compiled programs; a fresh machine of
# the same GPU can start from the cache an earlier command returned, carried as .jax_cache.tgz
export JAX_COMPILATION_CACHE_DIR=${JAX_COMPILATION_CACHE_DIR:-/tmp/jax_cache}
if [ -f .jax_cache.tgz ] && [ ! -d "$JAX_COMPILATION_CACHE_DIR" ]; then
  mkdir -p "$JAX_COMPILATION_CACHE_DIR" && tar xzf .jax_cache.tgz -C "$JAX_COMPILATION_CACHE_DIR"
fi
save=(); [ "${SAVE_JAX_CACHE:-0}" = 1 ] && save=(--save-jax-cache)
exec python3 -m jaxrl_cc.bench.launch --deadline-s "${DEADLINE_S:-590}" --spent-s "$SECONDS" "${save[@]}" "$@"
