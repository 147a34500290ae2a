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
  echo "   a) with the network localizer in the loop (category D scene rendered every tick):" >&2
  if ! "$MSX" servo --path "$OUT/running.yaml" --log "$OUT/servo_network_D.h5" --sim --category D --localizer network \
       --seconds "${DEMO_SERVO_SECONDS:-40}"; then
    echo "   -> the safety supervisor stopped it and zeroed the coils (reason above, also in /events of servo_network_D.h5)" >&2
  fi
  echo "   b) with the ideal localizer (the true pose), which separates control error from localization error:" >&2
  "$MSX" servo --path "$OUT/running.yaml" --log "$OUT/servo_truth.h5" --sim --localizer truth --seconds "${DEMO_SERVO_SECONDS:-40}"
  "$MSX" eval "$OUT/servo_truth.h5" --out "$OUT/report_servo"
fi

say "done: what ran and where it is"
cat >&2 <<MSG
  trials + exact labels:   $OUT/trial_{A,B,C,D}.mp4, .labels.h5
  dish calibrations:       $OUT/trial_*.dish.yaml (+ .dish.png previews)
  poses:                   $OUT/trial_*.poses.h5, overlay $OUT/trial_D.overlay.mp4
  localization report:     $OUT/report_localization/ (metrics.json, metrics.csv, *.png)
  path and its preview:    $OUT/running.yaml, $OUT/running.png
  servo logs and report:   $OUT/servo_network_D.h5, $OUT/servo_truth.h5, $OUT/report_servo/
MSG
