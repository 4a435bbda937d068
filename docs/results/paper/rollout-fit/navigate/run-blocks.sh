#!/bin/bash
B=/work/runs/paper/navigate/FE/trials00-04
for first in 0 5 10 15; do
  out=/work/runs/nav-fe-rollout-blocks/trials$(printf %02d $first)
  [ -f $out/forest-scene1/FE-rollout/trials.csv ] && continue
  /work/runs/terrafe-rollout.bin navigate -q --config $B/controller.yaml --model /work/runs/paper/models/fe-seed0 --label FE-rollout --trials 5 --first-trial $first --seed 100 --samples 1000 --horizon 100 --precision bf16 --threads 2 --prior-logs /work/runs/paper/logs --estimator fe-rollout --world forest --terrain scene1 --out $out || exit 1
  echo "block $first done $(date)"
done
