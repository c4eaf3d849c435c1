#!/usr/bin/env bash
# The install a user gets without cloning (issue 14, item 5): build the wheel, install it with
# the pinned dependencies into a fresh venv, and run the package from a directory outside the
# repository.  Fails if the wheel lacks the model or the shipped policies, if an id does not
# register, or if a default run writes anything inside the installed package.
set -euo pipefail
cd "$(dirname "$0")/.."
repo=$(pwd)
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
python3 -m venv "$tmp/venv"
py="$tmp/venv/bin/python"
"$py" -m pip install --quiet --upgrade "pip>=24"
# from a copy of the tracked files: no build/ folder in the repository, nothing untracked in the wheel
mkdir "$tmp/src" && git ls-files -z | xargs -0 cp --parents -t "$tmp/src"
"$py" -m pip wheel --quiet --no-deps -w "$tmp/dist" "$tmp/src"
"$py" -m pip install --quiet -c "$repo/constraints.txt" "$tmp"/dist/puma560_ftc-*.whl
site=$("$py" -c 'import importlib.util, pathlib; print(pathlib.Path(importlib.util.find_spec("puma560").origin).parent)')
before=$(find "$site" -type f -not -name '*.pyc' | sort)
mkdir "$tmp/work" && cd "$tmp/work"
export MUJOCO_GL="${MUJOCO_GL:-egl}"
"$tmp/venv/bin/puma560" run --policy afismc_do --env Puma560Fault-v0 --duration 2 --out run.json
"$py" - <<'PY'
import json

import gymnasium as gym

env = gym.make("puma560:Puma560Fault-v0", duration=0.01)   # registers on import, from any directory
obs, _ = env.reset(seed=0)
assert obs.shape == (15,), obs.shape
from puma560.benchmarks.policies import load_policy       # a shipped RL policy (package data)
load_policy("sac_pure", env)
out = json.load(open("run.json"))
assert out["diverged"] is False, out
print("wheel check: puma560", __import__("puma560").__version__, "runs outside the repository")
PY
after=$(find "$site" -type f -not -name '*.pyc' | sort)
if [ "$before" != "$after" ]; then
  echo "wheel check: the run wrote inside the installed package:" >&2
  diff <(echo "$before") <(echo "$after") >&2 || true
  exit 1
fi
