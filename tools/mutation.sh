#!/usr/bin/env bash
# Mutation testing of the model with mutmut (docs/mutation.md).
#
#   tools/mutation.sh                  the four model files with a score target (about 7 min)
#   tools/mutation.sh model.rates      one module (its mutants only; 1-5 min)
#   tools/mutation.sh all              model/ and solvers/sca/surrogates.py (about 25 min)
#
# One worker (--max-children 1): the machine has two cores and is shared. mutmut keeps its
# results in mutants/ and re-tests only what changed since the last run; delete mutants/ for a
# run from scratch. The score table counts the equivalent mutants listed in docs/mutation.md.
set -euo pipefail
cd "$(dirname "$0")/.."

core=(model.rates model.geometry model.transition model.evaluate)
if [[ $# -eq 0 ]]; then
    modules=("${core[@]}")
    target=(--target 0.95)
elif [[ $1 == all ]]; then
    modules=()
    target=()
else
    modules=("$@")
    target=()
fi

patterns=()
for module in "${modules[@]}"; do
    patterns+=("$module.*")
done

start=$(date +%s)
mkdir -p mutants
# the progress spinner goes to the log; a failed clean run ends the script here
mutmut run --max-children 1 "${patterns[@]}" >mutants/run.log 2>&1 || {
    tail -n 40 mutants/run.log
    exit 1
}
echo "mutmut run took $(( $(date +%s) - start )) s (log: mutants/run.log)"
python tools/mutation_score.py "${target[@]}" "${modules[@]}"
