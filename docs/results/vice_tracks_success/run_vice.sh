#!/bin/bash
# usage: run_vice.sh NAME GOALS SEED [extra args...]; times the training into logs/NAME.time, then eval.sh
name=$1; goals=$2; seed=$3; shift 3
start=$(date +%s)
OMP_NUM_THREADS=1 /work/main/.venv/bin/reboot-train-vice --goal.root=/work/vice26/goals/$goals \
  --negatives='[{root: /work/vice26/replay_pose_a_seed0_copy1}]' --output_dir=/work/vice26/vice/$name \
  --num_threads=1 --seed=$seed "$@" > /work/vice26/logs/$name.log 2>&1
rc=$?
echo "rc=$rc wall_s=$(( $(date +%s) - start )) args=$goals seed=$seed $*" > /work/vice26/logs/$name.time
[ $rc = 0 ] && /work/vice26/eval.sh $name $goals
