#!/usr/bin/env bash
# The shipped DOLO model, end to end, by the project's own commands (the figures in models/dolo.json and the
# README come from this): the dataset (8000 frames on the six paper maps and five more, loop_dyn_duckiebots
# held out), training on the CPU, export to models/dolo.onnx, evaluation on its test split, the held-out map
# and four maps no model trained on, the latency benchmark, the model card and a picture of detections.
# Rerunning continues where it stopped (the dataset and the training both resume).
set -euo pipefail
DF=${DF:-.venv/bin/duckiefollow}
PY=${PY:-.venv/bin/python}
DATA=${DATA:-runs/dolo_big}
UNSEEN=${UNSEEN:-runs/dolo_unseen}
RUN=${RUN:-runs/dolo_train/ship}
EVAL=${EVAL:-runs/dolo_eval}
MODEL=${MODEL:-models/dolo.onnx}
THREADS=${THREADS:-2}

"$DF" dolo dataset -o "$DATA" --images 8000 --hold-out-map loop_dyn_duckiebots --no-progress \
    --maps ETH_large_intersect,ETH_small_intersect,loop_obstacles,regress_4way_adam,udem1,loop_dyn_duckiebots,4way,loop_pedestrians,TTIC_ripltown,Montreal_loop,ETHZ_loop
"$DF" dolo dataset -o "$UNSEEN" --images 480 --maps zigzag_dists,small_loop_cw,ETH_large_loop,TTIC_large_loop \
    --hold-out-map small_loop_cw --seed 7 --no-progress
"$DF" dolo train --data "$DATA" --out "$RUN" --size t --ordinal ce --epochs 20 --lr 2e-3 \
    --loss-weights obj=0.5,cls=0.05,dist=0.05,rot=0.05 --threads "$THREADS" --no-progress
"$DF" dolo export --checkpoint "$RUN/last.pt" -o "$MODEL"
"$DF" dolo eval --model "$MODEL" --data "$DATA" --splits test,test_map -o "$EVAL/ship" --no-progress
"$DF" dolo eval --model "$MODEL" --data "$UNSEEN" --splits train,val,test,test_map -o "$EVAL/ship_unseen" \
    --no-progress
"$PY" benchmarks/dolo_latency.py --model "$MODEL" --frames 1000 --json "$EVAL/ship_latency.json"
"$DF" dolo card --model "$MODEL" --eval "dolo_big=$EVAL/ship" --eval "unseen_maps=$EVAL/ship_unseen" \
    --latency "$EVAL/ship_latency.json" -o "${MODEL%.onnx}.json"
# Nine frames spread over episodes of the held-out map and the unseen maps, for the README's picture.
mapfile -t PICKS < <( (find "$DATA/yolo/test_map/images" -name '*.jpg' | sort | awk 'NR % 121 == 11' | head -6
    find "$UNSEEN/yolo" -name '*.jpg' -path '*/images/*' | sort | awk 'NR % 157 == 40' | head -3) )
"$DF" dolo detect --model "$MODEL" "${PICKS[@]}" -o "$EVAL/ship_detect.json" --montage docs/dolo_detections.jpg \
    --montage-frames 9 --no-progress
