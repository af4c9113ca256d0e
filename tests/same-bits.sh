#!/usr/bin/env bash
# Same bits: replays every committed trace at every preset and filter, in every mode (cycle
# model, functional, float reference, stage-by-stage compare), plus the effect variants of the
# shaded traces and the golden suite, and writes every output into one directory. Run it with
# the binary before a change and with the binary after; `diff -r` of the two directories must be
# empty. A change of structure or speed must keep it empty.
#
#   tests/same-bits.sh record DIR [BINARY]     write every output into DIR
#   tests/same-bits.sh check BEFORE AFTER      compare two such directories, byte for byte
#
# Excluded, by name: the value of `wall_seconds` (a timing) in the stats and reports is set to 0
# before the output is kept (sed, the value only). Nothing else is filtered: the images (PNG), the linear
# radiance (EXR), the stats JSON and the compare reports are compared byte for byte.
set -euo pipefail

cmd=${1:-}
case "$cmd" in
record)
  out=${2:?usage: same-bits.sh record DIR [BINARY]}
  bin=${3:-target/release/texsim}
  [ -x "$bin" ] || { echo "no binary at $bin (cargo build --release)" >&2; exit 2; }
  bin=$(cd "$(dirname "$bin")" && pwd)/$(basename "$bin")
  mkdir -p "$out"
  out=$(cd "$out" && pwd)
  root=$(cd "$(dirname "$0")/.." && pwd)
  cd "$root"
  jobs_file=$(mktemp)
  trap 'rm -f "$jobs_file"' EXIT
  presets=$("$bin" models | awk '{ print $1 }')
  [ -n "$presets" ] || { echo "no presets listed by '$bin models'" >&2; exit 2; }
  for trace in traces/*.trace; do
    t=$(basename "$trace" .trace)
    shaded=0
    "$bin" trace info "$trace" | grep '^effects:' | grep -qv '^effects: *color-texture$' && shaded=1
    # A trace whose textures need decoders gets them all at every preset (presets without them
    # would only refuse it); other traces' runs are unchanged.
    dec=""
    # (The summary is read whole first: with pipefail, grep -q closing the pipe early would
    # fail the test.)
    info=$("$bin" trace info "$trace")
    grep -qE '^  \[[0-9]+\] .* ([0-9]+×[0-9]+ (bc[0-9]|r16|rg16|rgba16f|rgb9e5)|sRGB) ' <<<"$info" &&
      dec="--set 'sampler.decoders=[\"bc1\",\"bc3\",\"bc4\",\"bc5\",\"bc7\",\"srgb\",\"unorm16\",\"half\",\"rgb9e5\"]'"
    for m in $presets; do
      for f in trilinear footprint ext; do
        base="$out/$t-$m-$f"
        exr=()
        [ $shaded = 1 ] && exr=(--exr "$base-timed.exr")
        echo "replay $trace -m $m --filter $f -o $base-timed.png --stats $base-timed.json ${exr[*]}${dec:+ $dec}"
        echo "replay $trace -m $m --filter $f --no-timing -o $base-fixed.png --stats $base-fixed.json${dec:+ $dec}"
        exr=()
        [ $shaded = 1 ] && exr=(--exr "$base-ref.exr")
        echo "replay $trace -m $m --filter $f --reference -o $base-ref.png --stats $base-ref.json ${exr[*]}${dec:+ $dec}"
        echo "compare $trace -m $m --filter $f --report $base-compare.json --diff $base-diff.png${dec:+ $dec}"
      done
      echo "replay $trace -m $m --filter ewa --reference -o $out/$t-$m-ewa-ref.png --stats $out/$t-$m-ewa-ref.json${dec:+ $dec}"
    done
    if [ $shaded = 1 ]; then
      # The effect variants: every roughness format, and a model that wraps instead of saturating.
      for r in off iso aniso; do
        for f in trilinear footprint; do
          base="$out/$t-d3d11-$f-rough-$r"
          echo "replay $trace -m d3d11 --filter $f --set effects.roughness_mode=$r -o $base-timed.png --stats $base-timed.json${dec:+ $dec}"
          echo "compare $trace -m d3d11 --filter $f --set effects.roughness_mode=$r --report $base-compare.json${dec:+ $dec}"
        done
      done
    fi
    base="$out/$t-vulkan-core-wrap"
    echo "replay $trace -m vulkan-core --set interp.uv.overflow=wrap --set sampler.texel_coord.overflow=wrap --no-timing -o $base.png --stats $base.json${dec:+ $dec}"
    echo "compare $trace -m vulkan-core --set interp.uv.overflow=wrap --set sampler.texel_coord.overflow=wrap --report $base-compare.json${dec:+ $dec}"
  done >"$jobs_file"
  n=$(wc -l <"$jobs_file")
  echo "same-bits: $n runs into $out" >&2
  # Two at a time; a run that fails keeps its status and message as its output.
  # One job a line, taken as it is (-d: no quote processing by xargs; the shell reads the quotes).
  xargs -d '\n' -P "${SAME_BITS_JOBS:-2}" -I {} sh -c '
    set -f
    log=$(echo "{}" | tr " /" "__" | cut -c1-200)
    if ! "$0" --threads 1 {} >/dev/null 2>"$1/.err-$log"; then
      echo "exit $? : {}" >>"$1/.failed"; cat "$1/.err-$log" >>"$1/.failed"
    fi
    rm -f "$1/.err-$log"' "$bin" "$out" <"$jobs_file"
  # The golden suite's verdict, and the outputs without their timing lines.
  "$bin" golden check >"$out/golden.txt" 2>&1 || echo "golden check failed" >>"$out/golden.txt"
  sed -i '/wall time/d; /seconds/d' "$out/golden.txt"
  for j in "$out"/*.json; do
    sed -i 's/"wall_seconds": [-+0-9.eE]*/"wall_seconds": 0/' "$j"
  done
  if [ -f "$out/.failed" ]; then
    mv "$out/.failed" "$out/failed.txt"
    echo "same-bits: $(grep -c '^exit' "$out/failed.txt") runs failed (kept in failed.txt: a refusal must stay the same refusal)" >&2
  fi
  echo "same-bits: $(ls "$out" | wc -l) files" >&2
  ;;
check)
  a=${2:?usage: same-bits.sh check BEFORE AFTER}
  b=${3:?usage: same-bits.sh check BEFORE AFTER}
  na=$(ls "$a" | wc -l)
  nb=$(ls "$b" | wc -l)
  if diff -rq "$a" "$b"; then
    echo "same bits: $na files in $a and $nb in $b, byte for byte identical"
  else
    echo "DIFFERENT: the files above differ (or exist on one side only)" >&2
    exit 1
  fi
  ;;
*)
  sed -n '2,13p' "$0" | sed 's/^# \{0,1\}//'
  exit 2
  ;;
esac
