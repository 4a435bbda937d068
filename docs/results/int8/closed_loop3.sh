#!/bin/bash
# A second model (quick FE seed 1), 10 trials (seeds 100..109), int8 and fp32.
set -x
M=/work/runs/quick/models/fe-fp32-seed1/checkpoint
for p in int8 fp32; do
  date
  nice -n 10 ./terrafe-int8 navigate -q --world forest --terrain scene1 --model $M --label FE1-$p --precision $p \
    --trials 10 --seed 100 --max-time 60 --samples 256 --horizon 60 --threads 2 --out /work/runs/int8/cl3-$p > cl3-$p.log 2>&1
  date
done
echo done
