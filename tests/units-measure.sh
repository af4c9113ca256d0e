#!/usr/bin/env bash
# The hardware-style effect units against the exact ones (docs/results.md, "Hardware-style
# effect units"): for each trace, the exact units' image (d3d11, footprint-16, aniso roughness,
# functional replay), then each option's image and its error against it (tests/image-diff.py:
# PSNR, largest difference in output levels, pixels differing) and the compare's unexplained
# mismatches. The fetch weights are kept to min(texel-coordinate or LOD fraction bits, the key),
# so at d3d11 (8 fraction bits) only widths below 8 bite: the weights are measured at `wide`
# (40 and 30 fraction bits) too.
#
#   tests/units-measure.sh OUT_DIR [BINARY] [TRACE...]
set -euo pipefail
out=${1:?usage: units-measure.sh OUT_DIR [BINARY] [TRACE...]}
bin=${2:-target/release/texsim}
shift $(($# >= 2 ? 2 : 1))
traces=("$@")
[ ${#traces[@]} -gt 0 ] || traces=(traces/moon-lake.trace traces/zebra.trace)
root=$(cd "$(dirname "$0")/.." && pwd)
mkdir -p "$out"
options=(
  "normalize rsqrt lut 4, 0 steps, 16 bits|effects.normalize.method=rsqrt effects.normalize.lut_bits=4 effects.normalize.newton_steps=0 effects.normalize.work_frac_bits=16"
  "normalize rsqrt lut 6, 0 steps, 20 bits|effects.normalize.method=rsqrt effects.normalize.lut_bits=6 effects.normalize.newton_steps=0 effects.normalize.work_frac_bits=20"
  "normalize rsqrt lut 7, 1 step, 28 bits (key defaults)|effects.normalize.method=rsqrt"
  "normalize rsqrt lut 8, 2 steps, 40 bits|effects.normalize.method=rsqrt effects.normalize.lut_bits=8 effects.normalize.newton_steps=2 effects.normalize.work_frac_bits=40"
  "divide reciprocal lut 5, 0 steps, 16 bits|effects.divide.method=reciprocal effects.divide.lut_bits=5 effects.divide.newton_steps=0 effects.divide.work_frac_bits=16"
  "divide reciprocal lut 8, 1 step, 32 bits (key defaults)|effects.divide.method=reciprocal"
  "fetch weights 8 bits|effects.fetch_weight_bits=8"
  "fetch weights 6 bits|effects.fetch_weight_bits=6"
  "fetch weights 4 bits|effects.fetch_weight_bits=4"
  "env texels RGB9E5|effects.env_encoding=rgb9e5"
  "env texels FP16|effects.env_encoding=fp16"
)
wide_options=(
  "fetch weights 12 bits|effects.fetch_weight_bits=12"
  "fetch weights 8 bits|effects.fetch_weight_bits=8"
)
table() {
  local t=$1 ref=$2
  shift 2
  echo "| option | PSNR vs exact (dB) | largest difference (levels) | pixels differing | compare: unexplained |"
  echo "|---|---|---|---|---|"
  i=0
  for o in "${opts[@]}"; do
    i=$((i + 1))
    label=${o%%|*}
    sets=()
    for kv in ${o#*|}; do sets+=(--set "$kv"); done
    img="$out/$t-$ref-$i.png"
    "$bin" replay "$trace" "${base[@]}" "${sets[@]}" --no-timing -o "$img" >/dev/null
    read -r _ psnr _ _ biggest pixels _ < <(python3 "$root/tests/image-diff.py" "$out/$t-$ref-exact.png" "$img")
    unexplained=$({ "$bin" compare "$trace" "${base[@]}" "${sets[@]}" 2>&1 || true; } |
      sed -n 's/.*decision flips, \([0-9]*\) unexplained.*/\1/p')
    echo "| $label | $psnr | $biggest | ${pixels%%/*} of ${pixels##*/} | $unexplained |"
  done
  echo
}
for trace in "${traces[@]}"; do
  t=$(basename "$trace" .trace)
  base=(-m d3d11 --filter footprint --max-probes 16 --set effects.roughness_mode=aniso)
  "$bin" replay "$trace" "${base[@]}" --no-timing -o "$out/$t-d3d11-exact.png" >/dev/null
  echo "## $t, d3d11 (exact units: $out/$t-d3d11-exact.png)"
  opts=("${options[@]}")
  table "$t" d3d11
  base=(-m wide --filter footprint --max-probes 16 --set effects.roughness_mode=aniso)
  "$bin" replay "$trace" "${base[@]}" --no-timing -o "$out/$t-wide-exact.png" >/dev/null
  echo "## $t, wide (18-bit weights: $out/$t-wide-exact.png)"
  opts=("${wide_options[@]}")
  table "$t" wide
done
exit 0
