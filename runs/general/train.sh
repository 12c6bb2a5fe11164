#!/usr/bin/env bash
# The shipped general policies (README.md, "The general policy"): per scheme, an SCA/BCD dataset
# of seeded random training layouts, then the behaviour clone that `general` and `general+sca`
# load (runs/general/<scheme>/best_policy.pt).
#
#   runs/general/train.sh noma [layouts]     # default 300 layouts
#   runs/general/train.sh tdma [layouts]
#
# Every step resumes where it stopped if the script is started again: the dataset's finished
# layouts are kept, the clone continues from its checkpoint. The dataset (results/datasets/,
# about 12 MB a scheme) is not committed; its manifest (dataset.json: command, layouts, sha256)
# is copied beside the policy.
set -euo pipefail
scheme="$1"
layouts="${2:-300}"
data="results/datasets/${scheme}"
out="runs/general/${scheme}"
uavmec dataset build --layouts "${layouts}" --scheme "${scheme}" --out "${data}" --workers 1
resume=()
if [[ -f "${out}/checkpoint.pt" ]]; then
    resume=(--resume)
fi
uavmec general train --dataset "${data}" --out "${out}" --threads 1 "${resume[@]}"
cp "${data}/dataset.json" "${out}/dataset.json"
