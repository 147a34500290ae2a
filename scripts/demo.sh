#!/usr/bin/env bash
# The main job end to end on the shipped defaults (called by `make demo`):
# simulate fresh trials -> calibrate the dish -> localize with the shipped model
# -> score it the paper's way -> plan a running suture -> servo along it in
# simulation with the network in the loop -> score the tracking.
set -euo pipefail
OUT=${1:-out/demo}
MSX=${MSX:-.venv/bin/msx}
SECONDS_PER_CLIP=${DEMO_SECONDS:-3}
mkdir -p "$OUT"
say() { printf '\n\033[1m== %s\033[0m\n' "$*" >&2; }

say "1/6 simulate: one fresh ${SECONDS_PER_CLIP} s trial per category (A clean, B blood, C tissue, D both)"
for c in A B C D; do
  "$MSX" simulate video --category "$c" --seconds "$SECONDS_PER_CLIP" --fps 30 --seed "$((9000 + $(printf '%d' "'$c")))" --out "$OUT/trial_$c.mp4"
done

say "2/6 calibrate-dish: find the dish rim (preview PNG beside the YAML)"
for c in A B C D; do
  "$MSX" calibrate-dish "$OUT/trial_$c.mp4" --out "$OUT/trial_$c.dish.yaml"
done

say "3/6 localize-video: the shipped model on every frame (overlay video for trial D)"
for c in A B C D; do
  extra=()
  [ "$c" = D ] && extra=(--overlay "$OUT/trial_D.overlay.mp4")
  "$MSX" localize-video "$OUT/trial_$c.mp4" --dish "$OUT/trial_$c.dish.yaml" --out "$OUT/trial_$c.poses.h5" "${extra[@]}"
done

say "4/6 eval: the paper's localization metrics per category, beside the paper's numbers"
"$MSX" eval "$OUT"/trial_{A,B,C,D}.poses.h5 --labels "$OUT"/trial_{A,B,C,D}.labels.h5 --out "$OUT/report_localization"

if "$MSX" --help | grep -q "plan-path"; then
  say "5/6 plan-path: a running suture, three passes through a 5 mm tissue band"
  "$MSX" plan-path running --tissue-center 0 0 --tissue-angle 90 --passes 3 --bite 4 --spacing 4 --speed 1.0 \
    --out "$OUT/running.yaml" --preview "$OUT/running.png"

  say "6/6 servo: closed loop in simulation along that path (honest plant: finite coils, friction, mismatch)"
  secs="${DEMO_SERVO_SECONDS:-40}"
  for c in A D; do
    echo "   network localizer in the loop, category $c scene rendered every tick ($secs s):" >&2
    if ! "$MSX" servo --path "$OUT/running.yaml" --log "$OUT/servo_network_$c.h5" --sim --category "$c" --seed 2 \
         --localizer network --seconds "$secs"; then
      echo "   -> the safety supervisor stopped it and zeroed the coils (reason above, also in /events of servo_network_$c.h5)" >&2
    fi
  done
  echo "   ideal localizer (the true pose), which separates control error from localization error ($secs s):" >&2
  "$MSX" servo --path "$OUT/running.yaml" --log "$OUT/servo_truth.h5" --sim --seed 2 --localizer truth --seconds "$secs"
  "$MSX" eval "$OUT"/servo_network_{A,D}.h5 "$OUT/servo_truth.h5" --out "$OUT/report_servo"
  "$(dirname "$MSX")/python" - "$OUT/report_servo/metrics.csv" <<'PYTHON' >&2
import csv, math, sys
print("\n   closed-loop summary (tip error = true tip vs the path's reference, simulation):")
for row in csv.DictReader(open(sys.argv[1])):
    if row["scope"] != "run":
        continue
    rms = float(row["tip_rms_mm"] or "nan")
    what = f"tip RMS {rms:.2f} mm, max {float(row['tip_max_mm']):.2f} mm" if math.isfinite(rms) else "no tracking"
    holds = int(float(row["n_holds"] or 0))
    held = f"; {holds} hold{'s' if holds > 1 else ''} ({float(row['held_s']):.1f} s, coils off, the needle found again)" if holds else ""
    print(f"   {row['name']:<18} {float(row['duration_s']):6.1f} s of the path, {what}{held}; ended: {row['stop'].replace('_', ' ')}")
PYTHON
fi

say "done: what ran and where it is"
cat >&2 <<MSG
  trials + exact labels:   $OUT/trial_{A,B,C,D}.mp4, .labels.h5
  dish calibrations:       $OUT/trial_*.dish.yaml (+ .dish.png previews)
  poses:                   $OUT/trial_*.poses.h5, overlay $OUT/trial_D.overlay.mp4
  localization report:     $OUT/report_localization/ (metrics.json, metrics.csv, *.png)
  path and its preview:    $OUT/running.yaml, $OUT/running.png
  servo logs and report:   $OUT/servo_network_{A,D}.h5, $OUT/servo_truth.h5, $OUT/report_servo/ (plots: servo_*.png)
MSG
