#!/usr/bin/env bash
# CI's wheel job: build the sdist and the wheel (python -m build), check their metadata
# (twine check --strict, scripts/check_dist.py), install the wheel into a fresh virtual
# environment outside the checkout (the versions of constraints/ci.txt), and from a
# folder outside the checkout run the README's usage snippet and one short episode.
# Needs the .venv of scripts/setup.sh; leaves nothing behind.
set -euo pipefail
cd "$(dirname "$0")/.."
repo=$PWD
work=$(mktemp -d "${TMPDIR:-/tmp}/stereoloc-wheel.XXXXXX")
trap 'rm -rf "$work"' EXIT

step() { echo "ci_wheel: $* ($(date +%T))"; }

.venv/bin/python -c 'import build, twine' 2>/dev/null \
  || .venv/bin/python -m pip install -q -c constraints/ci.txt -e '.[release]'

step "building the sdist and the wheel"
.venv/bin/python -m build --outdir "$work/dist" . >"$work/build.log" 2>&1 \
  || { tail -n 40 "$work/build.log"; exit 1; }
ls -l "$work/dist"
step "checking their metadata"
.venv/bin/python -m twine check --strict "$work"/dist/*
.venv/bin/python scripts/check_dist.py "$work/dist"

step "installing the wheel into a fresh venv in $work"
python3 -m venv "$work/venv"
"$work/venv/bin/python" -m pip install -q --upgrade pip >/dev/null
"$work/venv/bin/python" -m pip install -q -c constraints/ci.txt "$work"/dist/stereoloc_gym-*.whl
.venv/bin/python scripts/readme_snippet.py >"$work/snippet.py"

mkdir "$work/run"
cd "$work/run"  # outside the checkout: nothing of the source tree is importable
"$work/venv/bin/python" - <<'PY'
import stereoloc_gym
from pathlib import Path
where = Path(stereoloc_gym.__file__).resolve()
assert "site-packages" in where.parts, f"stereoloc_gym imported from {where}"
print(f"ci_wheel: stereoloc_gym {stereoloc_gym.__version__} from {where.parent}")
PY
step "the README's usage snippet"
"$work/venv/bin/python" "$work/snippet.py" >"$work/snippet.out"
tail -n 2 "$work/snippet.out"
# the loop runs to the episode's end (100 frames, or earlier if the estimate diverges)
frames=$(grep -c "'translation_m'" "$work/snippet.out" || true)
[ "$frames" -ge 1 ] || { echo "ci_wheel: the snippet printed no frame"; exit 1; }
echo "ci_wheel: the snippet ran $frames frames"
step "one short episode"
"$work/venv/bin/stereoloc" episode --scenario urban_grid --optimizer mpml --seed 0 \
  --frames 10 --json >"$work/episode.json"
"$work/venv/bin/python" - "$work/episode.json" <<'PY'
import json, math, sys
out = json.loads(open(sys.argv[1]).read().strip().splitlines()[-1])
assert out["frames"] == 10 and out["optimizer"] == "mpml", out
assert math.isfinite(out["mean_translation_m"]) and out["frames_tracked"] > 0, out
print(f"ci_wheel: episode of {out['frames']} frames, mean translation error "
      f"{out['mean_translation_m']:.3f} m")
PY
cd "$repo"
step "passed"
