#!/usr/bin/env bash
# Table III's ablations, each on the issue-11 dataset (runs/dolo_full), size t, 256x320, 10 epochs, lr 2e-3,
# 1 torch thread (two runs fit side by side on 2 cores): CE and CLL with Table II's weights, CLL at
# CE's weight (0.1), and CE with "domain adaptation" (4 epochs boxes only, then 6 epochs of the
# ordinal fine-tune with the backbone frozen). Then export each and evaluate on test and test_map.
# Rerunning continues where it stopped (each train command resumes from its last.pt).
set -euo pipefail
DATA=${DATA:-runs/dolo_full}
OUT=${OUT:-runs/dolo_train}
DF=${DF:-.venv/bin/duckiefollow}
COMMON=(--data "$DATA" --size t --input 256x320 --lr 2e-3 --threads "${THREADS:-1}" --no-progress)
"$DF" dolo train "${COMMON[@]}" --out "$OUT/abl_ce" --ordinal ce --epochs 10
"$DF" dolo train "${COMMON[@]}" --out "$OUT/abl_clm" --ordinal clm --epochs 10
"$DF" dolo train "${COMMON[@]}" --out "$OUT/abl_clm_w01" --ordinal clm --ordinal-weight 0.1 --epochs 10
"$DF" dolo train "${COMMON[@]}" --out "$OUT/abl_da_boxes" --ordinal ce --boxes-only --epochs 4
"$DF" dolo train "${COMMON[@]}" --out "$OUT/abl_da" --ordinal ce --epochs 6 --freeze-backbone \
    --init "$OUT/abl_da_boxes/last.pt"
# Export, then score each on its own dataset's test split and on the held-out map (loop_dyn_duckiebots) of
# runs/dolo_big, which no model trained on, so every row of that table sees the same frames.
EVAL=${EVAL:-runs/dolo_eval}
for run in abl_ce abl_clm abl_clm_w01 abl_da; do
    "$DF" dolo export --checkpoint "$OUT/$run/last.pt" -o "$OUT/$run/model.onnx"
    "$DF" dolo eval --model "$OUT/$run/model.onnx" --data "$DATA" --splits test -o "$EVAL/${run}_test" --no-progress
    "$DF" dolo eval --model "$OUT/$run/model.onnx" --data "${MAP_DATA:-runs/dolo_big}" --splits test_map \
        -o "$EVAL/${run}_map" --no-progress
done
