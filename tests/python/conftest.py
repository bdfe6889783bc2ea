"""Session fixtures for the Python tests: tools, data, a catalogue built by mdreg-dataset from the
shared Kinect frames, and mdreg-eval's results on it.

Binaries: $MDREG_BIN (default <repo>/build/bin). Data: $MDREG_DATA (default <repo>/../shared/data).
Missing binaries, data or the native module fail the tests that need them (never skip).
"""

import os
import subprocess
import tempfile
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "python"))  # the working tree's package, even when not installed

GRABBER = ("frame_20121214T142255.814212", "frame_20121214T142256.068683")
ROTATIONS = ("0", "30")  # degrees: small, yet one unrotated and one strongly rotated sample


def bin_dir() -> Path:
    return Path(os.environ.get("MDREG_BIN") or REPO / "build" / "bin")


def data_dir() -> Path:
    return Path(os.environ.get("MDREG_DATA") or REPO.parent / "shared" / "data")


def tool(name: str) -> Path:
    path = bin_dir() / name
    if not path.exists():
        pytest.fail(f"{path} not found: build it (cmake --build build --target {name}) or set MDREG_BIN")
    return path


# GNU time (tools/setup.sh --tests installs it): the peak RSS of a command alone. A child forked from
# the pytest process itself (hundreds of MB by the end of the suite) would count that process's
# resident pages in its own peak: the kernel keeps the high-water mark across exec.
TIME = "/usr/bin/time"


def with_peak_rss(cmd, peak_path) -> list:
    """cmd run under GNU time, which writes its peak RSS (KB) to peak_path."""
    return [TIME, "-q", "-f", "%M", "-o", str(peak_path), *map(str, cmd)]


def peak_rss_mb(peak_file) -> float:
    """The peak GNU time wrote (with_peak_rss), MB; NaN if it wrote none."""
    lines = [line for line in peak_file.read().splitlines() if line.strip().isdigit()]
    return int(lines[-1]) / 1024 if lines else float("nan")


def run_with_peak_rss(cmd, env=None) -> tuple:
    """Runs cmd and returns (exit code, stderr, peak RSS MB of cmd)."""
    with tempfile.NamedTemporaryFile("r") as peak:
        p = subprocess.run(with_peak_rss(cmd, peak.name), env=env, stderr=subprocess.PIPE, text=True)
        return p.returncode, p.stderr, peak_rss_mb(peak)


def run(cmd, **kw) -> subprocess.CompletedProcess:
    r = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, **kw)
    if r.returncode != 0:
        pytest.fail(f"{' '.join(map(str, cmd))} exited {r.returncode}:\n{r.stdout}\n{r.stderr}")
    return r


@pytest.fixture(scope="session")
def data() -> Path:
    d = data_dir()
    if not (d / "kinect").is_dir():
        pytest.fail(f"test data not found at {d} (set MDREG_DATA)")
    return d


@pytest.fixture(scope="session")
def core():
    try:
        from mdreg import _core
    except ImportError as e:
        pytest.fail(
            f"mdreg._core is not importable ({e}): configure with -DMDREG_BUILD_PYTHON=ON, "
            "build target _core, pip install -e python"
        )
    return _core


@pytest.fixture(scope="session")
def catalogue(tmp_path_factory, data) -> Path:
    """milk (B synthesized, exact ground truth) and grabber (captured pair, estimated), rotations 0 and 30.
    One file (schema version 2, MDREG_CATALOGUE_VERSION=2), which tests copy and edit as a file (an
    edit keeps its version); test_catalogue_parts reads it upgraded to version 3."""
    path = tmp_path_factory.mktemp("catalogue") / "cat.h5"
    ds = tool("mdreg-dataset")
    env = {**os.environ, "MDREG_CATALOGUE_VERSION": "2"}
    kinect = data / "kinect"
    run(
        [
            ds,
            "ingest",
            "--catalogue",
            path,
            "--scene",
            "milk",
            "--a",
            kinect / "milk_cartoon_all_small_clorox.pcd",
            "--synthesize-b",
            "kinect",
            "--seed",
            "1",
        ],
        env=env,
    )
    pcd = kinect / "grabber_sequences" / "pcd"
    run(
        [
            ds,
            "ingest",
            "--catalogue",
            path,
            "--scene",
            "grabber",
            "--a",
            pcd / f"{GRABBER[0]}.pcd",
            "--b",
            pcd / f"{GRABBER[1]}.pcd",
            "--intrinsics",
            "fit",
        ],
        env=env,
    )
    run([ds, "rotate", "--catalogue", path, "--rotations", *ROTATIONS, "--quiet"], env=env)
    return path


@pytest.fixture(scope="session")
def eval_results(tmp_path_factory, catalogue) -> Path:
    """mdreg-eval's results directory for the catalogue (2 threads, default configuration)."""
    out = tmp_path_factory.mktemp("eval")
    t0 = time.perf_counter()
    run([tool("mdreg-eval"), "--catalogue", catalogue, "--out", out, "--threads", "2", "--quiet"])
    print(f"mdreg-eval on {catalogue}: {time.perf_counter() - t0:.1f} s")
    return out


def rows_of(results, name):
    """A measure's rows of mdreg.Results by sample id ("scene/sample"), each a dict of the columns."""
    return {
        f"{results.rows['scene'][i]}/{results.rows['sample'][i]}": {k: results.rows[k][i] for k in results.rows}
        for i in results.select(measure=name)
    }
