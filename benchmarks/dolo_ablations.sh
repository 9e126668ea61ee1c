#!/usr/bin/env bash
# Table III's ablations, each on the issue-11 dataset (runs/dolo_full), size t, 256x320, 12 epochs,
# 1 torch thread (two runs fit side by side on 2 cores): CE and CLL with Table II's weights, CLL at
# CE's weight (0.1), and CE with "domain adaptation" (4 epochs boxes only, then 8 epochs of the
# ordinal fine-tune with the backbone frozen). Then export each and evaluate on test and test_map.
# Rerunning continues where it stopped (each train command resumes from its last.pt).
set -euo pipefail
DATA=${DATA:-runs/dolo_full}
OUT=${OUT:-runs/dolo_train}
DF=${DF:-.venv/bin/duckiefollow}
COMMON=(--data "$DATA" --size t --input 256x320 --threads "${THREADS:-1}" --no-progress)
"$DF" dolo train "${COMMON[@]}" --out "$OUT/abl_ce" --ordinal ce --epochs 12
"$DF" dolo train "${COMMON[@]}" --out "$OUT/abl_clm" --ordinal clm --epochs 12
"$DF" dolo train "${COMMON[@]}" --out "$OUT/abl_clm_w01" --ordinal clm --ordinal-weight 0.1 --epochs 12
"$DF" dolo train "${COMMON[@]}" --out "$OUT/abl_da_boxes" --ordinal ce --boxes-only --epochs 4
"$DF" dolo train "${COMMON[@]}" --out "$OUT/abl_da" --ordinal ce --epochs 8 --freeze-backbone \
    --init "$OUT/abl_da_boxes/last.pt"
