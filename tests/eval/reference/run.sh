#!/bin/bash
# Reproduces the reference numbers stored in tests/eval/protocols_test.cpp, outside the project:
# the references' files are taken from git mirrors of their repositories (at the commits the test
# names) into $MDREG_REF (default /tmp/ref), and run there on the fixture (fixture.py). Nothing of
# the references is kept in this repository.
#   SG=<mirror of magicleap/SuperGluePretrainedNetwork> IMC=<ubc-vision/image-matching-benchmark>
#   PRED=<prs-eth/OverlapPredator> TB=<andyzeng/3dmatch-toolbox> D2=<mihaidusmanu/d2-net>
#   tests/eval/reference/run.sh
# Needs: python with numpy (the project's .venv), pip (nibabel into $MDREG_REF/site), octave-cli.
set -euo pipefail
HERE=$(cd "$(dirname "$0")" && pwd)
REF=${MDREG_REF:-/tmp/ref}
PY=${PYTHON:-python3}
export MDREG_REF=$REF
mkdir -p "$REF"/superglue/models "$REF"/predator/lib
git --git-dir="$SG" show HEAD:models/utils.py >"$REF"/superglue/models/utils.py
touch "$REF"/superglue/models/__init__.py "$REF"/predator/lib/__init__.py
git --git-dir="$PRED" show HEAD:lib/benchmark.py >"$REF"/predator/lib/benchmark.py
git --git-dir="$PRED" show HEAD:lib/benchmark_utils.py >"$REF"/predator/lib/benchmark_utils.py
# evaluate_predator.py's IR and FMR loop over the scenes (lines 110-113), run as it stands.
git --git-dir="$PRED" show HEAD:scripts/evaluate_predator.py | sed -n 110,113p | sed 's/^        //' >"$REF"/predator_evaluate_lines.py
rm -rf "$REF"/imc && mkdir -p "$REF"/imc && git --git-dir="$IMC" archive HEAD utils third_party/utils | tar -x -C "$REF"/imc
[ -d "$REF"/site/nibabel ] || "$PY" -m pip install -q --target "$REF"/site nibabel
cp "$HERE"/fixture.py "$HERE"/stubs.py "$REF"/
git --git-dir="$D2" show HEAD:hpatches_sequences/HPatches-Sequences-Matching-Benchmark.ipynb >"$REF"/d2net_hpatches.ipynb
# The toolbox's covMat loop (getGtInfoLog.m lines 75-81) on the fixture's correspondences.
(cd "$REF" && "$PY" -c "
import fixture
with open('points.txt', 'w') as f:
    for i in range(30):
        for p in fixture.correspondences(i): f.write('%d %.17g %.17g %.17g\n' % (i, *p))")
{ echo 'P = dlmread("points.txt", " "); out = fopen("toolbox_info.txt", "w");'
  echo 'for pairIdx = 0:29'
  echo '  corresQ = P(P(:,1) == pairIdx, 2:4);'
  git --git-dir="$TB" show HEAD:evaluation/geometric-registration/getGtInfoLog.m | sed -n 75,81p
  echo '  fprintf(out, "%.17g ", covMat'"'"'); fprintf(out, "\n");'
  echo 'end'; echo 'fclose(out);'; } >"$REF"/toolbox_info.m
(cd "$REF" && octave-cli --no-gui -q toolbox_info.m)
for r in superglue imc predator predator_fmr hpatches; do (cd "$REF" && "$PY" "$HERE/run_$r.py"); done
