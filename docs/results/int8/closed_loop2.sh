#!/bin/bash
# Trials 8..19 (seeds 108..119) of the same comparison, after closed_loop.sh: with it, the
# 20 trials of `navigate --trials 20 --seed 100`.
set -x
while kill -0 $(cat closed_loop.pid) 2>/dev/null; do sleep 10; done
M=/work/runs/quick/models/fe-fp32-seed0/checkpoint
for p in int8 fp32 bf16; do
  date
  nice -n 10 ./terrafe-int8 navigate -q --world forest --terrain scene1 --model $M --label FE-$p --precision $p \
    --trials 12 --first-trial 8 --seed 100 --max-time 60 --samples 256 --horizon 60 --threads 2 --out /work/runs/int8/cl2-$p > cl2-$p.log 2>&1
  date
done
echo done
