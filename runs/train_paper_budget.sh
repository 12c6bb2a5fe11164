#!/usr/bin/env bash
# The training runs of the DDPG agent reported in docs/drl.md ("Training runs"): the paper's
# budget (Table IV, 1000 episodes), the paper's scenario, one torch thread per run.
#
#   runs/train_paper_budget.sh noma         # shielded (the default agent): runs/ddpg-noma-seed*
#   runs/train_paper_budget.sh tdma
#   runs/train_paper_budget.sh noma none    # the paper's unshielded agent: runs/paper-agent/
#
# Seeds 0, 1, 2 one after the other. Each run resumes where it stopped if the script is started
# again.
set -euo pipefail
scheme="$1"
shield="${2:-safe}"
root="runs"
if [[ "${shield}" == "none" ]]; then
    root="runs/paper-agent"
fi
for seed in 0 1 2; do
    out="${root}/ddpg-${scheme}-seed${seed}"
    resume=()
    if [[ -f "${out}/checkpoint.pt" ]]; then
        resume=(--resume)
    elif [[ -e "${out}/policy.pt" ]]; then
        resume=(--force)  # a run without its checkpoint starts over, deliberately
    fi
    uavmec train --scheme "${scheme}" --seed "${seed}" --episodes 1000 --threads 1 \
        --shield "${shield}" --out "${out}" "${resume[@]}"
    uavmec rollout "${out}" -o "${out}/greedy_plan.csv"
done
echo "retrained shipped files: record their new checksums in runs/SHA256SUMS (cd runs && sha256sum PATHS), or ddpg-shipped refuses them"
