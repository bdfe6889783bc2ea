"""tools/bench/eval/run.sh run twice on the same --out, with a stand-in for mdreg-eval that refuses a
results directory holding files it does not write, as mdreg-eval does."""

import os
import subprocess

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

FAKE = """#!/bin/sh
while [ $# -gt 0 ]; do [ "$1" = --out ] && out=$2; shift; done
if [ -d "$out" ]; then
  for f in "$out"/*; do [ -e "$f" ] || continue
    case $(basename "$f") in config.toml|results.csv|summary.csv|results.h5) ;;
    *) echo "$out: holds files mdreg-eval does not write" >&2; exit 1;; esac
  done
fi
mkdir -p "$out"
printf 'scene,sample,sample_seconds\\nmilk,rot_+000.00,0.5\\n' > "$out/results.csv"
printf 'measure,gt,samples,mean_abs_error_deg,median_abs_error_deg,p90_abs_error_deg,max_abs_error_deg,'\\
'failures,mean_inlier_rate,median_seconds\\nSIFT,exact,1,0.1,0.1,0.1,0.1,0,0.9,0.05\\n' > "$out/summary.csv"
echo '[run]' > "$out/config.toml"
"""


def _run(out, bin_dir):
    env = dict(os.environ, MDREG_BIN=str(bin_dir))
    return subprocess.run(
        [os.path.join(ROOT, "tools/bench/eval/run.sh"), "--out", str(out)],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )


def _setup(tmp_path):
    """A bin directory with the stand-in mdreg-eval, and an --out whose catalogue is present (so
    that run.sh does not build one) and whose homography results directory exists."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    fake = bin_dir / "mdreg-eval"
    fake.write_text(FAKE)
    fake.chmod(0o755)
    out = tmp_path / "bench"
    (out / "homography").mkdir(parents=True)
    (out / "kinect.h5").write_text("")
    return bin_dir, out


def test_run_sh_runs_again_on_the_same_out(tmp_path):
    bin_dir, out = _setup(tmp_path)
    (out / "homography" / "run.txt").write_text("1.0 100\n")  # where an earlier run.sh wrote it
    for _ in range(2):
        r = _run(out, bin_dir)
        assert r.returncode == 0, r.stderr
        assert "speed-up 1 -> 2 threads on the sweep" in r.stdout
    for name in ("homography", "similarity", "sweep-1thread", "sweep-2threads"):
        assert sorted(os.listdir(out / name)) == ["config.toml", "results.csv", "summary.csv"]
        wall, rss = (out / (name + ".run.txt")).read_text().split()
        assert float(wall) >= 0 and float(rss) > 0


def test_run_sh_reports_mdreg_evals_error(tmp_path):
    bin_dir, out = _setup(tmp_path)
    (out / "homography" / "notes.txt").write_text("mine")
    r = _run(out, bin_dir)
    assert r.returncode != 0
    assert "holds files mdreg-eval does not write" in r.stderr
    assert (out / "homography" / "notes.txt").read_text() == "mine"


def test_run_sh_without_mdreg_eval_says_so(tmp_path):
    _, out = _setup(tmp_path)
    empty = tmp_path / "empty"
    empty.mkdir()
    r = _run(out, empty)
    assert r.returncode == 2
    assert "mdreg-eval not found" in r.stderr and "Traceback" not in r.stderr
