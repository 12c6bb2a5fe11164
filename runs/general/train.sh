#!/usr/bin/env bash
# The shipped general policies (docs/general.md): per scheme, an SCA/BCD dataset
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
elif [[ -e "${out}/policy.pt" ]]; then
    resume=(--force)  # a run without its checkpoint starts over, deliberately
fi
# NOMA at a peak learning rate of 1e-3 (best validation cost / SCA/BCD 1.104, against 1.120 at
# CloneConfig's 3e-4); TDMA at 3e-4 (at 1e-3 its output sigmoids saturate and it never learns).
lr=()
if [[ "${scheme}" == noma ]]; then
    lr=(--lr 1e-3)
fi
uavmec general train --dataset "${data}" --out "${out}" --threads 1 "${lr[@]}" "${resume[@]}"
cp "${data}/dataset.json" "${out}/dataset.json"
printf 'runs/general/train.sh %s %s\n' "${scheme}" "${layouts}" > "${out}/command.txt"
echo "retrained shipped files: record their new checksums in runs/SHA256SUMS (cd runs && sha256sum PATHS), or ddpg-shipped refuses them"
