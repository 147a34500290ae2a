# The network localizer's options for the servo loop under heavy blood
# (msx servo --config configs/heavy-blood.yaml). Not the default: measured on the D scenes of
# `make servo-eval` only (docs/notes/results-record.md, Control); A-C have not been rerun with it.
localizer:
  # Search the frame along the predicted axis whenever the network's mask holds less than a whole
  # needle (23.5 mm less the 3 mm a whole view may fall short), not only below half of it: under a
  # film the mask often misses the tail's last millimetres where the frame still shows the needle.
  bar_search_below_mm: 20.5
  # End the needle's thin line where its crest falls below 0.35 (not 0.25) of the line's 90th
  # percentile, so that a faint light line in line beyond the tail is not taken for the crest.
  bar_search_line_fraction: 0.35
