#!/bin/bash
# Closed loop on ice (forest, scene1), one FE (quick preset, 1500 native steps, seed 0), the same
# 8 seeded trials (100..107) at K=256, T=60, max 60 s, in int8, fp32 and bf16 (in that order).
set -x
M=/work/runs/quick/models/fe-fp32-seed0/checkpoint
for p in int8 fp32 bf16; do
  date
  nice -n 10 ./terrafe-int8 navigate -q --world forest --terrain scene1 --model $M --label FE-$p --precision $p \
    --trials 8 --seed 100 --max-time 60 --samples 256 --horizon 60 --threads 2 --out /work/runs/int8/cl-$p > cl-$p.log 2>&1
  date
done
echo done
