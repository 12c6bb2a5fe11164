#!/usr/bin/env bash
# Mutation testing with mutmut (docs/mutation.md).
#
#   tools/mutation.sh                  the four model files with a score target (about 7 min)
#   tools/mutation.sh model.rates      one module (its mutants only; 1-5 min)
#   tools/mutation.sh all              model/ and solvers/sca/surrogates.py (about 25 min)
#   tools/mutation.sh learning [studies.grid ...]
#                                      the learning and study logic (solvers/safety.py,
#                                      drl/env.py, studies/grid.py, studies/paired.py) with a
#                                      score target, or the modules named after it
#
# One worker (--max-children 1) unless MUTATION_WORKERS says otherwise: the machine has two
# cores and is shared, so use 2 only while nothing else runs (load below 2). mutmut keeps its
# results in mutants/ (mutants/learning/mutants/ for the learning group) and re-tests only what
# changed since the last run; delete that folder for a run from scratch. The score table counts
# the equivalent mutants listed in docs/mutation.md.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD

core=(model.rates model.geometry model.transition model.evaluate)
learning=(studies.grid studies.paired drl.env solvers.safety)
project=.
if [[ $# -eq 0 ]]; then
    modules=("${core[@]}")
    target=(--target 0.95)
elif [[ $1 == all ]]; then
    modules=()
    target=()
elif [[ $1 == learning ]]; then
    shift
    if [[ $# -eq 0 ]]; then
        modules=("${learning[@]}")
    else
        modules=("$@")
    fi
    target=(--target 0.90)
    # Its own configuration (tools/mutmut-learning.toml) needs its own project folder: mutmut
    # reads [tool.mutmut] from the pyproject.toml of the folder it runs in. The sources are
    # copied afresh; mutmut re-tests a mutant only where the function's text changed.
    project=mutants/learning
    mkdir -p "$project"
    for path in model solvers drl studies uavmec tests; do
        rm -rf "${project:?}/$path"
        cp -a "$path" "$project/$path"
    done
    python - "$project/pyproject.toml" <<'PY'
import re
import sys
from pathlib import Path

text = Path("pyproject.toml").read_text()
# The project's pyproject.toml (pytest's settings) with the learning group's [tool.mutmut].
text = re.sub(r"(?ms)^\[tool\.mutmut\]\n.*?(?=^\[)", "", text)
text += "\n" + Path("tools/mutmut-learning.toml").read_text()
out = Path(sys.argv[1])
if not out.exists() or out.read_text() != text:
    out.write_text(text)
PY
else
    modules=("$@")
    target=()
fi

patterns=()
for module in "${modules[@]}"; do
    patterns+=("$module.*")
done

start=$(date +%s)
cd "$project"
mkdir -p mutants
# the progress spinner goes to the log; a failed clean run ends the script here
mutmut run --max-children "${MUTATION_WORKERS:-1}" "${patterns[@]}" >mutants/run.log 2>&1 || {
    tail -n 40 mutants/run.log
    exit 1
}
echo "mutmut run took $(( $(date +%s) - start )) s (log: $project/mutants/run.log)"
python "$root/tools/mutation_score.py" "${target[@]}" "${modules[@]}"
