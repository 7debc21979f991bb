#!/bin/bash
# Same 4 rows (pwfs_1700, magnitudes 8 10 12 14, 1 seed, 300 frames, estimate planner)
# serial, Dask 1 worker, Dask 2 workers (1 thread each); wall time and row equality.
cd "$(dirname "$0")/.."
export SOAPY_PWFS_CACHE=${SOAPY_PWFS_CACHE:-runs/cache_dask}
SET="--set numerics.fft_planner=estimate --set loop.burn_in_frames=100"
ARGS="conf/pwfs_1700.yaml --param photometry.magnitude=8,10,12,14 --seeds 1 --frames 300 --no-figures"
rm -rf runs/dask_scaling; mkdir -p runs/dask_scaling
# warm the calibration cache once so every variant times the loop only
.venv/bin/soapy_pwfs run conf/pwfs_1700.yaml --frames 120 --set loop.burn_in_frames=20 --set numerics.fft_planner=estimate --no-figures --out runs/dask_scaling/warm > /dev/null 2>&1
t0=$(date +%s.%N); .venv/bin/soapy_pwfs sweep $ARGS $SET --out runs/dask_scaling/serial > runs/dask_scaling/serial.log 2>&1; t1=$(date +%s.%N)
echo "serial $(echo "$t1-$t0" | bc) s"
for n in 1 2; do
  .venv/bin/dask scheduler --port 8786$n --no-dashboard > runs/dask_scaling/sched$n.log 2>&1 &
  S=$!; sleep 4
  W=()
  for i in $(seq $n); do .venv/bin/dask worker tcp://127.0.0.1:8786$n --nthreads 1 --nworkers 1 --no-dashboard > runs/dask_scaling/w${n}_$i.log 2>&1 & W+=($!); done
  sleep 8
  t0=$(date +%s.%N); .venv/bin/soapy_pwfs sweep $ARGS $SET --scheduler tcp://127.0.0.1:8786$n --out runs/dask_scaling/dask$n > runs/dask_scaling/dask$n.log 2>&1; rc=$?; t1=$(date +%s.%N)
  echo "dask $n workers rc=$rc $(echo "$t1-$t0" | bc) s"
  kill ${W[@]} $S 2>/dev/null; sleep 2
done
