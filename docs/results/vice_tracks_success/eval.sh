#!/bin/bash
# usage: eval.sh NAME GOALS: the classifier vice/NAME on seed1's whole replay (never trained on) and on seed0's
# held-out episodes; results under eval/NAME/{seed1_all,seed0_heldout}; wall time in logs/NAME.eval_time
name=$1; goals=$2
start=$(date +%s)
cd /work/main
OMP_NUM_THREADS=1 .venv/bin/python scripts/vice_vs_ground_truth.py --vice=/work/vice26/vice/$name \
  --replay=/work/vice26/replay_pose_a_seed1_copy1 --task=three_prong_pose_a --max_frames=10000 \
  --goals=/work/vice26/goals/$goals --output_dir=/work/vice26/eval/$name/seed1_all > /work/vice26/logs/$name.eval1 2>&1
[ -n "$HELDOUT0" ] && OMP_NUM_THREADS=1 .venv/bin/python scripts/vice_vs_ground_truth.py --vice=/work/vice26/vice/$name \
  --replay=/work/vice26/replay_pose_a_seed0_copy1 --task=three_prong_pose_a --max_frames=10000 \
  --goals=/work/vice26/goals/$goals --output_dir=/work/vice26/eval/$name/seed0_heldout > /work/vice26/logs/$name.eval0 2>&1
echo "eval_wall_s=$(( $(date +%s) - start ))" > /work/vice26/logs/$name.eval_time
