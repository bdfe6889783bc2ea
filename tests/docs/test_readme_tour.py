"""The README's tour, run as written (issue 27): every ```sh and ```python block from "## A tour"
through the `mdreg-capture` section, in order, in one scratch directory laid out as the tour
expects (its `build/bin`, `build/lib` and `.venv` are links to this repository's, and its
`../shared/data` is $MDREG_DATA), with $MDREG_BIN and the venv first on PATH. A block fails the test
on a non-zero exit (`set -e -o pipefail`: any command of it) or a Python traceback, and the message
names the block by its first line and README line and shows its output. Figures the README quotes
from a command's output are checked against what the command printed. A ```python block that
starts "# NAME.py:" is a module the next commands import: it is saved as NAME.py (and run); the plain
block of estimates is saved as the est.csv the `score` commands read. `.venv/bin/python -m mdreg`
runs the working tree's package (PYTHONPATH), as tests/python do.

Not run: the quick-start block above the tour (it installs packages and builds; tools/test.sh has
done that set-up already), and the tour's own install block (a new venv in ~, `pip install ./python`
from PyPI; tests/python/test_install.py covers the install).

Stand-ins for what the tour needs from outside (each named where it is made below):
- the TUM sequence the tour downloads: a small TUM-layout tarball made from the shared milk frame;
- the Kinect of the capture section: fakenect replaying the shared grabber frames (freenect), and
  OpenNI2 with our replay driver (openni2, also for writing and reading back the .oni), in a private
  mount namespace whose /etc/openni2/OpenNI.ini lists only that driver and OpenNI2's file driver;
  the daemon's default socket under a private $XDG_RUNTIME_DIR;
- the Dask cluster's placeholders: SCHED is 127.0.0.1, port 8786 a free port, /shared/cat.h5 the
  scratch catalogue, and the scheduler and worker lines run in the background (they are services).
Processes a block leaves in the background end with it (its process group is ended).
"""

import os
import re
import shlex
import shutil
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
README = REPO / "README.md"
sys.path.insert(0, str(REPO / "python"))  # the working tree's package, as tests/python uses it
BLOCK_TIMEOUT_S = 1800  # a bound per block; the longest, mdreg-eval's, takes about 5 min on 2 cores
SYSTEM_ONI_DRIVER = Path("/usr/lib/x86_64-linux-gnu/OpenNI2/Drivers/libOniFile.so.0")
FAKENECT_LIB = Path("/usr/lib/x86_64-linux-gnu/fakenect")  # libfreenect's replay library
GRABBER = ("frame_20121214T142255.814212", "frame_20121214T142256.068683", "frame_20121214T142256.332395")


def bin_dir() -> Path:
    return Path(os.environ.get("MDREG_BIN") or REPO / "build" / "bin")


def data_dir() -> Path:
    return Path(os.environ.get("MDREG_DATA") or REPO.parent / "shared" / "data")


@dataclass
class Block:
    lang: str  # the fence's info string: sh, python, text, or "" for a plain block
    line: int  # README line of the block's first line (1-based)
    text: str

    @property
    def name(self) -> str:
        first = self.text.splitlines()[0] if self.text else ""
        return f"README.md:{self.line} ```{self.lang} block starting {first!r}"


def tour_blocks(readme_text: str) -> list:
    """The fenced blocks from "## A tour" up to the heading after the mdreg-capture section."""
    lines = readme_text.splitlines()
    start = lines.index("## A tour")  # ValueError names the missing heading
    capture = next(i for i in range(start, len(lines)) if lines[i].startswith("### `mdreg-capture`"))
    end = next((i for i in range(capture + 1, len(lines)) if re.match(r"#{1,3} ", lines[i])), len(lines))
    blocks, i = [], start
    while i < end:
        m = re.match(r"```(\S*)\s*$", lines[i])
        if not m:
            i += 1
            continue
        close = next(j for j in range(i + 1, len(lines)) if lines[j].rstrip() == "```")
        blocks.append(Block(m.group(1), i + 2, "\n".join(lines[i + 1 : close]) + "\n"))
        i = close + 1
    return blocks


# --- stand-ins ---------------------------------------------------------------------------------


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def dask_cluster_stand_in(text: str) -> str:
    """The cluster block on this machine: placeholders filled in, the two services in the background."""
    port = str(free_port())  # 8786 may be taken by another run on a shared machine
    out = []
    for line in text.splitlines():
        line = line.replace("SCHED", "127.0.0.1").replace("8786", port).replace("/shared/cat.h5", '"$PWD/cat.h5"')
        if re.match(r"dask (scheduler|worker)\b", line):
            command, _, comment = line.partition("#")
            line = f"{command.rstrip()} &  #{comment}"
        out.append(line)
    return "\n".join(out) + "\n"


# How a block's first line starts -> why it is not run, or the stand-in that rewrites it.
SKIPPED = {
    "python3 -m venv ~/venvs/mdreg": "installs mdreg into a new venv in ~ from PyPI (see the module docstring)",
}
REWRITTEN = {"dask scheduler --port 8786": dask_cluster_stand_in}


def special(table: dict, block: "Block"):
    first = block.text.splitlines()[0]
    return next((v for k, v in table.items() if first.startswith(k)), None)


def make_tum_tarball(scratch: Path, milk_pcd: Path, name: str) -> None:
    """Stand-in for the TUM download: NAME.tgz with rgb/, depth/, rgb.txt, depth.txt, groundtruth.txt.

    Twelve frames 0.1 s apart, each the shared milk frame (depth in PNG units of 1/5000 m, TUM's), seen
    by a camera that does not move: ground truth (identity) that the images agree with. Colour
    timestamps are a few ms off the depth ones, and the trajectory is sampled at 100 Hz, as TUM's are.
    """
    from PIL import Image

    from mdreg import _core

    frame = _core.load_pcd(str(milk_pcd))
    z = np.asarray(frame.xyz, dtype=np.float64)[..., 2]
    depth = np.where(np.isfinite(z), np.round(np.nan_to_num(z) * 5000), 0).astype(np.uint16)
    rgb = np.asarray(frame.rgb, dtype=np.uint8)
    root = scratch / "tum-stand-in" / name
    (root / "rgb").mkdir(parents=True)
    (root / "depth").mkdir()
    t0, rgb_list, depth_list = 1305031102.0, ["# colour images"], ["# depth maps"]
    for k in range(12):
        td, tc = t0 + 0.1 * k, t0 + 0.1 * k + 0.004
        Image.fromarray(rgb).save(root / "rgb" / f"{tc:.6f}.png")
        Image.fromarray(depth).save(root / "depth" / f"{td:.6f}.png")
        rgb_list.append(f"{tc:.6f} rgb/{tc:.6f}.png")
        depth_list.append(f"{td:.6f} depth/{td:.6f}.png")
    gt = ["# timestamp tx ty tz qx qy qz qw"]
    gt += [f"{t0 - 0.05 + 0.01 * i:.4f} 1.2 -0.4 0.9 0 0 0 1" for i in range(125)]
    (root / "rgb.txt").write_text("\n".join(rgb_list) + "\n")
    (root / "depth.txt").write_text("\n".join(depth_list) + "\n")
    (root / "groundtruth.txt").write_text("\n".join(gt) + "\n")
    subprocess.run(["tar", "czf", scratch / f"{name}.tgz", "-C", root.parent, name], check=True)
    subprocess.run(["rm", "-rf", root.parent], check=True)


def private_openni(tmp: Path) -> Path:
    """An OpenNI.ini whose driver repository holds our replay driver and OpenNI2's file driver only."""
    drivers = tmp / "openni2-drivers"
    drivers.mkdir()
    replay = bin_dir().parent / "lib" / "openni2_replay" / "libmdreg_replay.so.0"
    for lib in (replay, SYSTEM_ONI_DRIVER):
        assert lib.exists(), f"{lib} not found (the replay driver is built with the capture tests)"
        (drivers / lib.name).symlink_to(lib.resolve())
    ini = tmp / "OpenNI.ini"
    ini.write_text(f"[Log]\nVerbosity=3\nLogToConsole=0\n[Drivers]\nRepository={drivers}\n")
    return ini


# --- running blocks ----------------------------------------------------------------------------


class Tour:
    def __init__(self, tmp: Path):
        self.tmp = tmp
        self.scratch = tmp / "repo"  # the tour's "repository root"
        self.logs = tmp / "blocks"
        self.state = tmp / "shell-variables.sh"  # variables a block sets, for the blocks after it
        self.logs.mkdir()
        self.state.write_text("")
        self.count = 0
        self.env = dict(
            os.environ,
            PATH=os.pathsep.join([str(bin_dir()), str(REPO / ".venv" / "bin"), os.environ.get("PATH", "")]),
            MDREG_DATA=str(data_dir()),
            # `.venv/bin/python -m mdreg` runs the working tree's package, as tests/python do.
            PYTHONPATH=os.pathsep.join(
                [str(REPO / "python")] + ([os.environ["PYTHONPATH"]] if os.environ.get("PYTHONPATH") else [])
            ),
            XDG_RUNTIME_DIR=str(tmp / "run"),  # the capture daemon's default socket lives here
            PYTHONUNBUFFERED="1",
        )
        (tmp / "run").mkdir(mode=0o700)
        self.device_env: dict = {}
        self.openni_ini: Path | None = None

    def run(self, block: Block, argv: list, env=None) -> str:
        """Runs argv in the scratch directory in its own process group; returns its output."""
        self.count += 1
        out_path, err_path = self.logs / f"{self.count:02d}.out", self.logs / f"{self.count:02d}.err"
        started = time.monotonic()
        # Files, not pipes: a block's background process (the daemon, the Dask services) keeps them open.
        with open(out_path, "w") as out, open(err_path, "w") as err:
            p = subprocess.Popen(
                argv,
                cwd=self.scratch,
                env=env or self.env,
                stdin=subprocess.DEVNULL,
                stdout=out,
                stderr=err,
                start_new_session=True,
            )
            try:
                rc = p.wait(BLOCK_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                rc = None
            finally:
                end_group(p.pid)
        seconds = time.monotonic() - started
        stdout, stderr = out_path.read_text(errors="replace"), err_path.read_text(errors="replace")
        print(f"{seconds:7.1f} s  {block.name}")
        problem = None
        if rc is None:
            problem = f"still running after {BLOCK_TIMEOUT_S} s"
        elif rc != 0:
            problem = f"exited {rc}"
        elif "Traceback (most recent call last)" in stdout + stderr:
            problem = "printed a Python traceback"
        if problem:
            pytest.fail(
                f"{block.name} {problem}\n--- stderr ---\n{tail(stderr)}\n--- stdout ---\n{tail(stdout)}", pytrace=False
            )
        return stdout + stderr

    def sh(self, block: Block) -> str:
        rewrite = special(REWRITTEN, block)
        text = rewrite(block.text) if rewrite else block.text
        prelude = [
            "set -eE -o pipefail",
            # README line of a failing command (LINENO counts this prelude's lines too).
            f"trap 'echo \"doc test: README.md:$(( LINENO + {block.line - 5} )) exited $?\" >&2' ERR",
            f". {shlex.quote(str(self.state))}",
            "__tour_before=$(compgen -v)",
        ]
        epilogue = [
            "trap - ERR",
            "for __tour_v in $(compgen -v); do",
            '  case "$__tour_v" in __tour*) continue ;; esac',
            '  grep -qx "$__tour_v" <<<"$__tour_before" || declare -p "$__tour_v"',
            f"done >> {shlex.quote(str(self.state))}",
        ]
        script = self.logs / f"{self.count + 1:02d}.sh"
        script.write_text("\n".join(prelude) + "\n" + text + "\n".join(epilogue) + "\n")
        if "mdreg-capture" not in text:
            return self.run(block, ["bash", str(script)])
        # The device stand-ins: OpenNI2 reads /etc/openni2/OpenNI.ini, replaced in a private namespace.
        mount = f"mount --bind {shlex.quote(str(self.openni_ini))} /etc/openni2/OpenNI.ini"
        argv = ["unshare", "-m", "sh", "-c", f"{mount} && exec bash {shlex.quote(str(script))}"]
        return self.run(block, argv, dict(self.env, **self.device_env))

    def python(self, block: Block) -> str:
        first = block.text.splitlines()[0]
        m = re.match(r"# (\w+\.py):", first)
        if m:  # a module the next commands import ("# mine.py: ..."): saved under its name, and run
            path = self.scratch / m.group(1)
        else:
            path = self.logs / f"{self.count + 1:02d}.py"
        path.write_text(block.text)
        try:
            return self.run(block, [str(REPO / ".venv" / "bin" / "python"), str(path)])
        except pytest.fail.Exception as e:
            # The traceback's lines in the block, as README lines.
            lines = re.findall(rf'File "{re.escape(str(path))}", line (\d+)', str(e))
            where = ", ".join(f"README.md:{block.line + int(n) - 1}" for n in lines)
            pytest.fail(f"{e}\n(the traceback's lines of the block: {where or 'none'})", pytrace=False)


def end_group(pgid: int) -> None:
    """Ends what is left of a block's process group (started by us: its id is our child's pid)."""
    for sig, wait_s in ((signal.SIGTERM, 10), (signal.SIGKILL, 5)):
        try:
            os.killpg(pgid, sig)
        except ProcessLookupError:
            return
        deadline = time.monotonic() + wait_s
        while time.monotonic() < deadline:
            try:
                os.killpg(pgid, 0)
            except ProcessLookupError:
                return
            time.sleep(0.1)


def tail(text: str, lines: int = 60, chars: int = 8000) -> str:
    return "\n".join(text.splitlines()[-lines:])[-chars:]  # progress lines can be long


# --- the test ----------------------------------------------------------------------------------


def test_the_readme_tour_runs_as_written(tmp_path):
    data = data_dir()
    assert (data / "kinect").is_dir(), f"test data not found at {data} (set MDREG_DATA)"
    assert (bin_dir() / "mdreg-dataset").exists(), f"{bin_dir()} has no mdreg-dataset: build it or set MDREG_BIN"
    readme = README.read_text(encoding="utf-8")
    blocks = tour_blocks(readme)

    tour = Tour(tmp_path)
    scratch = tour.scratch
    (scratch / "build").mkdir(parents=True)
    (scratch / "build" / "bin").symlink_to(bin_dir())
    (scratch / "build" / "lib").symlink_to(bin_dir().parent / "lib")
    (scratch / ".venv").symlink_to(REPO / ".venv")
    (tmp_path / "shared").mkdir()
    (tmp_path / "shared" / "data").symlink_to(data)  # the tour's ../shared/data
    grabber_pcd = data / "kinect" / "grabber_sequences" / "pcd"
    make_tum_tarball(scratch, data / "kinect" / "milk_cartoon_all_small_clorox.pcd", "rgbd_dataset_freiburg1_xyz")
    dump = tmp_path / "fakenect-dump"
    subprocess.run(
        [bin_dir() / "make-fakenect-dump", "--out", dump, *(grabber_pcd / f"{g}.pcd" for g in GRABBER)],
        check=True,
        capture_output=True,
    )
    assert FAKENECT_LIB.is_dir(), f"{FAKENECT_LIB} not found (libfreenect's fakenect)"
    tour.device_env = {
        "LD_LIBRARY_PATH": str(FAKENECT_LIB),
        "FAKENECT_PATH": str(dump),
        "MDREG_OPENNI2_REPLAY_DIR": str(grabber_pcd),
    }
    tour.openni_ini = private_openni(tmp_path)

    outputs = {}
    for block in blocks:
        first = block.text.splitlines()[0]
        if block.lang == "sh" and special(SKIPPED, block):
            print(f"skipped    {block.name}: {special(SKIPPED, block)}")
        elif block.lang == "sh":
            outputs[block.line] = tour.sh(block)
        elif block.lang == "python":
            outputs[block.line] = tour.python(block)
        elif first.startswith("sample,method,"):  # the estimates file the `score` commands read
            (scratch / "est.csv").write_text(block.text)
    # Every tool the tour presents ran: the blocks were found where this test looks for them.
    ran = "".join(b.text for b in blocks if b.line in outputs)
    tools = ("mdreg-dataset", "mdreg-eval", "import-tum", "mdreg batch", "mdreg score", "mdreg-capture")
    for tool in (*tools, "mdreg.register", "mdreg-eval register"):
        assert tool in ran, f"no block of the tour ran {tool}"
    check_quoted_figures(blocks, outputs)
    shutil.rmtree(scratch)  # over a GB (catalogues, an .oni, recordings); a failed run keeps it


def check_quoted_figures(blocks: list, outputs: dict) -> None:
    """What the README says a command prints, it prints."""
    dataset = next(b for b in blocks if "mdreg-dataset ingest" in b.text)
    printed = outputs[dataset.line]
    # The real pair's residual motion, "this one moved (0.82 deg)", from ingest's report.
    quoted = re.search(r"this one moved \((\d+\.\d+) deg\)", dataset.text)
    assert quoted, "the tour no longer quotes the real pair's motion"
    measured = re.search(r"scene pair12: residual A->B motion (\d+\.\d+) deg", printed)
    assert measured, printed
    digits = len(quoted.group(1).split(".")[1])
    assert f"{float(measured.group(1)):.{digits}f}" == quoted.group(1), (quoted.group(0), measured.group(0))
    # The view sample the --pose line writes, quoted in its comment.
    pose_line = next(line for line in dataset.text.splitlines() if " view " in line and "--pose " in line)
    sample = pose_line.partition("#")[2].strip()
    assert sample.startswith("milk/view_"), pose_line
    assert sample in printed, f"the --pose line did not print {sample}"
    # The summary rows quoted after the mdreg-eval block, as its views/ run (the last one) prints them:
    # kind, gt, measure, samples and failures, then the last columns (mean_rre, mean_rte, rr_1/2).
    i = next(i for i, b in enumerate(blocks) if "--out views/" in b.text)
    table = next(b for b in blocks[i:] if b.lang == "text")
    printed = outputs[blocks[i].line]
    quoted_rows = [line.split() for line in table.text.splitlines()[1:]]
    assert quoted_rows, table.name
    for row in quoted_rows:
        head, tail_ = row[:5], row[row.index("...") + 1 :]
        matches = [line.split() for line in printed.splitlines() if line.split()[:5] == head]
        assert matches, f"mdreg-eval printed no summary row {' '.join(head)}"
        assert matches[-1][-len(tail_) :] == tail_, f"README quotes {row}, the views/ run printed {matches[-1]}"
