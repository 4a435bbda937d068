#!/usr/bin/env bash
# Test fixture: a tiny function encoder and neural ODE trained in seconds on half a minute
# of simulated driving per scene, for the Python tests and the examples (they train nothing).
# Usage: make_tiny_models.sh <terrafe CLI> <output folder>
#   writes <out>/logs/scene0, <out>/logs/scene1, <out>/fe (train --out), <out>/node
set -euo pipefail
cli=$1
out=$2
rm -rf "$out"
mkdir -p "$out"
"$cli" collect --scene scene0,scene1 --minutes 0.5 --seed 3 --out "$out/logs" -q >/dev/null
common='"steps": 30, "functions_per_batch": 4, "example_points": 20, "query_points": 50,
        "eval_every": 30, "eval_examples": 20, "checkpoint_every": 30, "num_threads": 1'
echo "{\"model\": {\"num_bases\": 4, \"hidden\": [16, 16]}, $common}" >"$out/fe.json"
echo "{\"model\": {\"kind\": \"node\", \"num_bases\": 1, \"hidden\": [16, 16]}, $common}" >"$out/node.json"
for kind in fe node; do
  "$cli" train --model "$kind" --data "$out/logs" --train-scenes scene0,scene1 --out "$out/$kind" \
    --config "$out/$kind.json" -q >/dev/null
done
echo "tiny models in $out"
