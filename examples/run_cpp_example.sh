#!/usr/bin/env bash
# ctest entry examples.cpp: installs terrafe from <build> into a temporary prefix, builds
# examples/cpp against it as an outside project would (find_package(terrafe)), runs it on
# <model>, and checks that the program does not load LibTorch when the runtime links none.
# Usage: run_cpp_example.sh <build dir> <source dir> <model folder> <work dir> <runtime links torch: ON|OFF>
set -euo pipefail
build=$1 source=$2 model=$3 work=$4 runtime_links_torch=$5
rm -rf "$work"
mkdir -p "$work"
cmake --install "$build" --prefix "$work/prefix" >/dev/null
cmake -S "$source/examples/cpp" -B "$work/build" -G Ninja -DCMAKE_BUILD_TYPE=Release \
  -DCMAKE_PREFIX_PATH="$work/prefix" >"$work/configure.log" || { cat "$work/configure.log"; exit 1; }
cmake --build "$work/build" >"$work/build.log" || { tail -40 "$work/build.log"; exit 1; }
echo "example: $(wc -l <"$source/examples/cpp/drive_on_ice.cpp") lines"
if ldd "$work/build/drive_on_ice" | grep -i 'libtorch'; then
  if [[ "$runtime_links_torch" == "OFF" ]]; then
    echo "FAIL: drive_on_ice loads LibTorch although the runtime libraries link none" >&2
    exit 1
  fi
  echo "note: drive_on_ice loads LibTorch (the runtime libraries still link it)"
else
  echo "ldd: no libtorch"
fi
"$work/build/drive_on_ice" "$model"
