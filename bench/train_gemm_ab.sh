#!/bin/bash
# Alternating A/B of the native engine's bf16 step: a base binary (e.g. main's), this
# build with oneDNN (TERRAFE_NATIVE_GEMM=onednn) and with the hand GEMM (=hand), one
# `terrafe bench train` of each per model per round, with the load beside each line.
#   BASE=/path/to/main/terrafe BIN=build/apps/terrafe/terrafe bench/train_gemm_ab.sh out.txt "fe node" 3
set -eu
out=$1; models=${2:-"fe node"}; rounds=${3:-3}
: "${BASE:?BASE: the base binary}" "${BIN:?BIN: the terrafe of this build}"
for r in $(seq 1 "$rounds"); do
  for m in $models; do
    for v in base onednn hand; do
      case $v in
        base) cmd=("$BASE");;
        onednn) cmd=(env TERRAFE_NATIVE_GEMM=onednn "$BIN");;
        hand) cmd=(env TERRAFE_NATIVE_GEMM=hand "$BIN");;
      esac
      load=$(uptime | sed 's/.*load average: //')
      line=$("${cmd[@]}" bench train --model "$m" --no-libtorch --no-native-fp32 --repetitions 5 2>&1 | grep "native bf16")
      echo "$r $m $v | load $load | $line" >> "$out"
    done
  done
done
