#!/bin/bash
# usage: run.sh REPO OUTDIR [FRAMES]  -- runs every top-level shipped config, fresh cache
REPO=$1; OUT=$2; FR=${3:-150}
mkdir -p $OUT
for cfg in $REPO/conf/*.yaml; do
  n=$(basename $cfg .yaml)
  rm -rf $OUT/cache_$n
  ( cd $REPO && SOAPY_PWFS_CACHE=$OUT/cache_$n /usr/bin/time -f "$n %e s" .venv/bin/soapy_pwfs run $cfg --frames $FR --seed 1 \
     --set numerics.fft_planner=estimate --set loop.burn_in_frames=50 --no-figures --out $OUT/$n > $OUT/$n.log 2>&1 ; echo "$n rc=$?" )
done
