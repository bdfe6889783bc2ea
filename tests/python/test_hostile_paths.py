"""Issue 23, part B: paths stay where they belong and work stays bounded. Each reproducer of the
issue's table (4, 6, 7, 8, 10, 11, 12) and its "also seen" import-tum and configuration cases gets a
clear error naming the file (and line, attribute or key), with nothing written outside the named
paths; the bombs are held to a time and a peak memory of the child (wait4's ru_maxrss)."""

import os
import resource
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
from PIL import Image

import mdreg
from conftest import REPO, peak_rss_mb, run, tool, with_peak_rss

MILK0 = "milk/rot_+000.00"


def _copy(catalogue, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    shutil.copy(catalogue, path)
    return path


# --- 7: verify refuses non-finite ground truth ----------------------------------------------------


def test_verify_refuses_non_finite_ground_truth(tmp_path, catalogue):
    cat = _copy(catalogue, tmp_path / "cat.h5")
    with h5py.File(cat, "r+", libver=("earliest", "v110")) as f:
        for name in list(f["scenes/grabber/samples"]):
            del f[f"scenes/grabber/samples/{name}"]  # the scene alone: its own T_b_from_a is checked
        t = f["scenes/grabber/T_b_from_a"][()]
        t[0, 3] = np.inf
        f["scenes/grabber/T_b_from_a"][...] = t
    r = subprocess.run([tool("mdreg-dataset"), "verify", "--catalogue", cat], capture_output=True, text=True)
    assert r.returncode != 0, r.stdout + r.stderr
    assert "scene grabber: T_b_from_a has non-finite values" in r.stdout + r.stderr


def test_verify_refuses_a_rotation_sample_with_nan_h(tmp_path, catalogue):
    cat = _copy(catalogue, tmp_path / "cat.h5")
    with h5py.File(cat, "r+", libver=("earliest", "v110")) as f:
        f["scenes/milk/samples/rot_+000.00/H_sample_from_a"][...] = np.nan
    r = subprocess.run([tool("mdreg-dataset"), "verify", "--catalogue", cat], capture_output=True, text=True)
    assert r.returncode != 0, r.stdout + r.stderr
    assert f"sample {MILK0}: H_sample_from_a is not K R K^-1" in r.stdout + r.stderr


# --- 6, 7 and the "also seen" cases: import-tum ---------------------------------------------------


def _measured(cmd, *, timeout=120.0, max_gb=6.0, env=None):
    """Runs cmd with its address space capped at max_gb (a bomb fails instead of taking the machine)
    and returns (exit code, stdout, stderr, seconds, peak RSS MB of cmd); killed with its process
    group after timeout (exit -9). The peak is GNU time's report of cmd: a child forked from this
    process (the pytest process, some 200 MB by now) would count this process's resident pages in
    its own peak (the kernel takes the old memory's high-water mark at exec)."""
    limit = int(max_gb * (1 << 30))

    def cap():
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))

    with (
        tempfile.TemporaryFile("w+") as out,
        tempfile.TemporaryFile("w+") as err,
        tempfile.NamedTemporaryFile("r") as peak,
    ):
        t0 = time.perf_counter()
        p = subprocess.Popen(
            with_peak_rss(cmd, peak.name), stdout=out, stderr=err, preexec_fn=cap, env=env, start_new_session=True
        )
        killer = threading.Timer(timeout, lambda: os.killpg(p.pid, signal.SIGKILL))
        killer.start()
        try:
            p.wait()
        finally:
            killer.cancel()
        seconds = time.perf_counter() - t0
        out.seek(0), err.seek(0)
        return p.returncode, out.read(), err.read(), seconds, peak_rss_mb(peak)


W, H = 64, 48
INTRINSICS = "60,60,31.5,23.5"


def _png(path: Path, depth: bool):
    path.parent.mkdir(parents=True, exist_ok=True)
    v, u = np.mgrid[0:H, 0:W]
    if depth:
        Image.fromarray((5000 * (1.0 + 0.002 * u + 0.001 * v)).astype(np.uint16)).save(path)
    else:
        Image.fromarray(np.stack([u * 4, v * 5, (u + v) % 256], axis=2).astype(np.uint8)).save(path)


def _sequence(root: Path, frames=4, gt=None):
    """A small TUM sequence: frames 0.1 s apart, colour 5 ms after depth, poses at 100 Hz."""
    root.mkdir(parents=True, exist_ok=True)
    rgb, depth = ["# colour"], ["# depth"]
    for k in range(frames):
        t = 100.0 + 0.1 * k
        _png(root / "rgb" / f"{k}.png", False)
        _png(root / "depth" / f"{k}.png", True)
        rgb.append(f"{t + 0.005:.6f} rgb/{k}.png")
        depth.append(f"{t:.6f} depth/{k}.png")
    (root / "rgb.txt").write_text("\n".join(rgb) + "\n")
    (root / "depth.txt").write_text("\n".join(depth) + "\n")
    if gt is None:
        gt = [f"{99.9 + 0.01 * i:.6f} {0.001 * i:.6f} 0 0 0 0 0 1" for i in range(10 * frames + 30)]
    (root / "groundtruth.txt").write_text("# ground truth\n" + "\n".join(gt) + "\n")
    return root


def _import(root, catalogue, *extra, timeout=120.0, max_gb=6.0):
    cmd = [tool("mdreg-dataset"), "import-tum", "--catalogue", catalogue, "--root", root]
    return _measured(cmd + ["--intrinsics", INTRINSICS, "--quiet", *extra], timeout=timeout, max_gb=max_gb)


def test_import_tum_sequence_imports(tmp_path):
    root = _sequence(tmp_path / "seq")
    rc, _, err, _, _ = _import(root, tmp_path / "c.h5")
    assert rc == 0, err
    assert len(mdreg.Catalogue(tmp_path / "c.h5").scenes()) == 3


def test_import_tum_8gb_sparse_list_is_refused_at_once(tmp_path):
    root = _sequence(tmp_path / "seq")
    os.truncate(root / "rgb.txt", 8 << 30)  # 8 GB of zeros that take no disk space
    rc, out, err, seconds, rss = _import(root, tmp_path / "c.h5", max_gb=3)
    assert rc != 0 and f"{root / 'rgb.txt'}: 8589934592 bytes" in err and "larger than the 268435456" in err, err
    assert seconds < 10 and rss < 200, (seconds, rss)
    assert not (tmp_path / "c.h5").exists()


def test_import_tum_long_line_is_refused_naming_its_line(tmp_path):
    root = _sequence(tmp_path / "seq")
    with open(root / "depth.txt", "a") as f:
        f.write("100.5 depth/" + "x" * (64 << 20))  # a 64 MB line
    rc, out, err, seconds, rss = _import(root, tmp_path / "c.h5", max_gb=3)
    assert rc != 0 and f"{root / 'depth.txt'}:6: line longer than 4096 bytes" in err, err[:2000]
    assert seconds < 10 and rss < 200, (seconds, rss)


def test_import_tum_million_lines_are_associated_fast_in_bounded_memory(tmp_path):
    # 10^6 colour and depth lines 1e-7 s apart (every frame within 0.02 s of 200000 others): the
    # matching that compared every pair within the window took 3.5 GB even with --max-pairs 1.
    root = _sequence(tmp_path / "seq", frames=2)
    n = 1_000_000
    t = 100.0 + np.arange(n) * 1e-7
    for name, offset in (("rgb", 5e-8), ("depth", 0.0)):
        lines = [f"{x:.8f} {name}/{k % 2}.png" for k, x in enumerate(t + offset)]
        (root / f"{name}.txt").write_text("\n".join(lines) + "\n")
    rc, out, err, seconds, rss = _import(root, tmp_path / "c.h5", "--max-pairs", "1", timeout=120, max_gb=3)
    assert rc == 0, err[-2000:]
    assert seconds < 30 and rss < 400, (seconds, rss)
    print(f"import-tum of 2 x 10^6 lines: {seconds:.1f} s, peak RSS {rss:.0f} MB")
    assert mdreg.Catalogue(tmp_path / "c.h5").scenes() == ["seq_00000_00001"]


@pytest.mark.parametrize("how", ["dotdot", "absolute", "symlink"])
def test_import_tum_refuses_pngs_outside_the_root(tmp_path, how):
    root = _sequence(tmp_path / "seq")
    outside = tmp_path / "outside.png"
    _png(outside, False)
    lines = (root / "rgb.txt").read_text().splitlines()
    stamp = lines[1].split()[0]
    if how == "dotdot":
        lines[1] = f"{stamp} rgb/../../outside.png"
    elif how == "absolute":
        lines[1] = f"{stamp} {outside}"
    else:
        os.symlink(outside, root / "rgb" / "link.png")
        lines[1] = f"{stamp} rgb/link.png"
    (root / "rgb.txt").write_text("\n".join(lines) + "\n")
    rc, out, err, _, _ = _import(root, tmp_path / "c.h5")
    assert rc != 0 and f"{root / 'rgb.txt'}:2" in err and "outside the sequence directory" in err, err
    assert "--allow-outside-root" in err
    assert not (tmp_path / "c.h5").exists()
    rc, _, err, _, _ = _import(root, tmp_path / "c.h5", "--allow-outside-root")
    assert rc == 0, err


def test_import_tum_symlink_inside_the_root_is_read(tmp_path):
    root = _sequence(tmp_path / "seq")
    os.rename(root / "rgb" / "0.png", root / "rgb" / "real0.png")
    os.symlink("real0.png", root / "rgb" / "0.png")
    rc, _, err, _, _ = _import(root, tmp_path / "c.h5")
    assert rc == 0, err


@pytest.mark.parametrize("value", ["1.7e308", "1e7"])
def test_import_tum_refuses_absurd_ground_truth(tmp_path, value):
    gt = [f"{99.9 + 0.01 * i:.6f} 0 0 0 0 0 0 1" for i in range(70)]
    gt[20] = f"{99.9 + 0.01 * 20:.6f} -{value} 0 0 0 0 0 1"
    gt[40] = f"{99.9 + 0.01 * 40:.6f} {value} 0 0 0 0 0 1"
    root = _sequence(tmp_path / "seq", gt=gt)
    rc, out, err, _, _ = _import(root, tmp_path / "c.h5")
    assert rc != 0, out + err
    assert f"{root / 'groundtruth.txt'}:22: position x = -{float(value):g} m is beyond +-1e+06 m" in err, err
    assert not (tmp_path / "c.h5").exists()


# --- 8: view pose counts --------------------------------------------------------------------------


@pytest.mark.parametrize(
    "args",
    [
        ["--random", "2000000000"],
        ["--yaw", "-90:90:0.1", "--pitch", "-90:90:0.1", "--roll", "-90:90:0.1"],
        ["--yaw", ",".join(["0:10:0.0001"] * 300)],  # 3 x 10^7 values parsed (240 MB) before
    ],
    ids=["random_2e9", "grid_1801_cubed", "long_list"],
)
def test_view_pose_count_is_checked_before_any_allocation(tmp_path, catalogue, args):
    cat = _copy(catalogue, tmp_path / "cat.h5")
    before = cat.read_bytes()
    cmd = [tool("mdreg-dataset"), "view", "--catalogue", cat, "--quiet", *args]
    rc, out, err, seconds, rss = _measured(cmd, timeout=120, max_gb=3)
    assert rc != 0 and "more than 100000" in err, err
    assert seconds < 10 and rss < 300, (seconds, rss)
    assert cat.read_bytes() == before


def test_view_sigterm_while_drawing_poses_stops_at_once(tmp_path, catalogue):
    # 7 distinct poses lie within 0.1 deg and 0 m: drawing 100000 would try 10^8 times.
    cat = _copy(catalogue, tmp_path / "cat.h5")
    before = cat.read_bytes()
    cmd = [tool("mdreg-dataset"), "view", "--catalogue", cat, "--quiet", "--random", "100000"]
    p = subprocess.Popen(
        [str(c) for c in cmd + ["--max-angle", "0.1", "--max-translation", "0"]],
        stderr=subprocess.PIPE,
        text=True,
    )
    time.sleep(1.0)
    t0 = time.perf_counter()
    p.send_signal(signal.SIGTERM)
    try:
        _, err = p.communicate(timeout=20)
    finally:
        p.kill()
    assert time.perf_counter() - t0 < 5
    assert p.returncode != 0 and "interrupted" in err, err
    assert cat.read_bytes() == before


def test_view_sigterm_between_samples_keeps_the_finished_ones(tmp_path, catalogue):
    cat = _copy(catalogue, tmp_path / "cat.h5")
    cmd = [tool("mdreg-dataset"), "view", "--catalogue", cat, "--scene", "milk", "--threads", "1"]
    p = subprocess.Popen(
        [str(c) for c in cmd + ["--random", "200", "--seed", "3", "--noise", "none"]],
        stderr=subprocess.PIPE,
        text=True,
    )
    seen = ""
    while "[  2/" not in seen:  # two samples are done
        ch = p.stderr.read(1)
        assert ch, seen
        seen += ch
    p.send_signal(signal.SIGTERM)
    try:
        _, err = p.communicate(timeout=60)
    finally:
        p.kill()
    assert p.returncode == 130, seen + err
    kept = int(err.split("interrupted: the ")[1].split()[0])
    assert 2 <= kept < 200
    views = [s for s in mdreg.Catalogue(cat).samples("milk") if s.kind == "view"]
    assert len(views) == kept
    run([tool("mdreg-dataset"), "verify", "--catalogue", cat, "--quiet"])


# --- also seen: empty unknown configuration tables ------------------------------------------------


@pytest.mark.parametrize("table", ["bogus", "ingest.bogus", "ingest.noise.bogus"])
def test_dataset_config_refuses_empty_unknown_tables(tmp_path, table):
    cfg = tmp_path / "c.toml"
    cfg.write_text(f'[ingest]\nintrinsics = "fit"\n\n[{table}]\n')
    r = subprocess.run(
        [tool("mdreg-dataset"), "ingest", "--config", cfg, "--dump-config"], capture_output=True, text=True
    )
    assert r.returncode != 0 and f"{cfg}: unknown configuration table [{table}]" in r.stderr, r.stdout + r.stderr


def test_dataset_config_takes_empty_known_tables(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text("[ingest]\n\n[ingest.noise]\n")
    r = run([tool("mdreg-dataset"), "ingest", "--config", cfg, "--dump-config"])
    assert "[ingest.noise]" in r.stdout


@pytest.mark.parametrize("table", ["bogus", "ransac2d.bogus"])
def test_eval_config_refuses_empty_unknown_tables(tmp_path, table):
    cfg = tmp_path / "c.toml"
    cfg.write_text(f"[ransac2d]\nthreshold_px = 3.0\n\n[{table}]\n")
    r = subprocess.run([tool("mdreg-eval"), "--config", cfg, "--dump-config"], capture_output=True, text=True)
    assert r.returncode != 0 and f"{cfg}: unknown configuration table [{table}]" in r.stderr, r.stdout + r.stderr
    cfg.write_text("[ransac2d]\nthreshold_px = 3.0\n\n[vote]\n")
    r = run([tool("mdreg-eval"), "--config", cfg, "--dump-config"])
    assert "threshold_px = 3.0" in r.stdout


def test_python_options_refuse_an_empty_unknown_section(tmp_path, data, core):
    milk = data / "kinect" / "milk_cartoon_all_small_clorox.pcd"
    with pytest.raises(mdreg.Error, match="unknown option 'bogus'"):
        mdreg.ingest(tmp_path / "c.h5", scene="milk", a=milk, synthesize_b="kinect", bogus={})
    assert not (tmp_path / "c.h5").exists()
    r = mdreg.ingest(tmp_path / "c.h5", scene="milk", a=milk, synthesize_b="kinect", noise={})
    assert r["completed"]


# --- 10: score's header in linear time ------------------------------------------------------------


def _python(*args):
    env = dict(os.environ, PYTHONPATH=str(REPO / "python"))
    return [sys.executable, "-m", "mdreg", *args], env


def _score(catalogue, est, out, *extra):
    cmd, env = _python("score", "--catalogue", catalogue, "--estimates", est, "--out", out, *extra)
    return _measured(cmd, env=env, timeout=300)


def test_score_header_of_1e5_columns_is_refused_at_once(tmp_path, catalogue):
    columns = ["sample", "method"] + [f"T{r}{c}" for r in range(3) for c in range(4)]
    columns += [f"X{i}" for i in range(100000)]
    est = tmp_path / "wide.csv"
    est.write_text(",".join(columns) + "\n")
    assert est.stat().st_size > 600_000
    rc, out, err, seconds, _ = _score(catalogue, est, tmp_path / "o")
    assert rc != 0 and "100000 unknown column(s) 'X0'" in err, (out + err)[:2000]
    assert seconds < 20, f"{seconds:.1f} s"
    assert len(err) < 5000  # the message lists a few, not 10^5
    assert not (tmp_path / "o").exists()


def test_score_header_duplicates_found_in_linear_time():
    from mdreg.score import _header_kind

    header = ["sample", "method", "rotation_deg"] + [f"X{i}" for i in range(100000)] * 2
    t0 = time.perf_counter()
    with pytest.raises(mdreg.Error, match=r"column\(s\) X0, X1, .* appear more than once"):
        _header_kind("e.csv", header)
    assert time.perf_counter() - t0 < 2


# --- 11: --force replaces only mdreg's files, never the catalogue ---------------------------------


def _tree(path: Path):
    """Every entry below path (names, sizes and contents of files), to show nothing changed."""
    out = {}
    for p in sorted(path.rglob("*")):
        out[str(p.relative_to(path))] = p.read_bytes() if p.is_file() and not p.is_symlink() else None
    return out


def _eval(catalogue, out, *extra):
    cmd = [tool("mdreg-eval"), "--catalogue", catalogue, "--out", out, "--measures", "ORB", "--scene", "milk"]
    return _measured(cmd + ["--rotations", "0", "--quiet", *extra], timeout=300)


def test_eval_force_never_deletes_the_input_catalogue(tmp_path, catalogue):
    c5 = tmp_path / "c5"
    cat = _copy(catalogue, c5 / "cat.h5")
    before = _tree(tmp_path)
    for force in ([], ["--force"]):
        rc, out, err, seconds, _ = _eval(cat, c5, *force)
        assert rc != 0 and "holds the catalogue" in err and str(cat) in err, out + err
        assert seconds < 30  # refused before any work
    assert _tree(tmp_path) == before  # no lock file either
    # The catalogue named as a results file, in a directory of results files: refused as well.
    r = tmp_path / "r"
    cat2 = _copy(catalogue, r / "results.h5")
    (r / "summary.csv").write_text("kind\n")
    before = _tree(tmp_path)
    rc, out, err, _, _ = _eval(cat2, r, "--force")
    assert rc != 0 and "holds the catalogue" in err, out + err
    assert _tree(tmp_path) == before


def _home(tmp_path: Path) -> Path:
    """A directory like a home: someone's files, and their keys."""
    home = tmp_path / "home"
    (home / ".ssh").mkdir(parents=True)
    (home / ".ssh" / "id_rsa").write_text("secret")
    (home / "thesis.txt").write_text("years of work")
    return home


def test_eval_force_on_a_home_like_out_deletes_nothing(tmp_path, catalogue):
    home = _home(tmp_path)
    (home / "results.csv").write_text("an old mdreg file")
    before = _tree(tmp_path)
    rc, out, err, _, _ = _eval(catalogue, home, "--force")
    assert rc != 0, out + err
    assert "holds files mdreg-eval does not write (.ssh, thesis.txt)" in err and "--force replaces only" in err, err
    assert _tree(tmp_path) == before


def test_eval_force_still_replaces_mdregs_own_results(tmp_path, catalogue, eval_results):
    out = tmp_path / "r"
    shutil.copytree(eval_results, out)
    rc, _, err, _, _ = _eval(catalogue, out, "--force")
    assert rc == 0, err
    assert sorted(os.listdir(out)) == ["config.toml", "results.csv", "results.h5", "summary.csv"]
    assert mdreg.Results(out).measures == ["ORB"]


# --- 12: score --out follows mdreg-eval's rule ----------------------------------------------------


def _estimates(path: Path) -> Path:
    path.write_text(f"sample,method,rotation_deg\n{MILK0},m,0.5\n")
    return path


def test_score_out_through_a_link_to_a_foreign_directory_writes_nothing(tmp_path, catalogue):
    etc = tmp_path / "etc"  # stands for /etc: a directory of someone else's files
    etc.mkdir()
    (etc / "passwd").write_text("root:x:0:0")
    os.symlink(etc, tmp_path / "etclink")
    est = _estimates(tmp_path / "est.csv")
    before = _tree(tmp_path)
    for force in ([], ["--force"]):
        rc, out, err, _, _ = _score(catalogue, est, tmp_path / "etclink", *force)
        assert rc != 0 and "holds files mdreg-eval does not write (passwd)" in err, out + err
    assert _tree(tmp_path) == before  # no results, no lock file beside etc or the link
    assert (tmp_path / "etclink").is_symlink()


def test_score_out_with_other_files_or_the_catalogue_is_refused(tmp_path, catalogue):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("my notes")
    est = _estimates(tmp_path / "est.csv")
    cat = _copy(catalogue, tmp_path / "c" / "results.h5")  # the catalogue where a results file goes
    before = _tree(tmp_path)
    for force in ([], ["--force"]):
        rc, out, err, _, _ = _score(catalogue, est, mine, *force)
        assert rc != 0 and "holds files mdreg-eval does not write (notes.txt)" in err, out + err
    rc, out, err, _, _ = _score(cat, est, tmp_path / "c", "--force")
    assert rc != 0 and "holds the catalogue" in err, out + err
    assert _tree(tmp_path) == before
    # A new directory through a link: the link stays, its target gets the four files.
    os.symlink("fresh", tmp_path / "link")
    rc, _, err, _, _ = _score(catalogue, est, tmp_path / "link")
    assert rc == 0, err
    assert (tmp_path / "link").is_symlink()
    assert sorted(os.listdir(tmp_path / "fresh")) == ["config.toml", "results.csv", "results.h5", "summary.csv"]


# --- 4: batch's parts path from catalogue_id and names --------------------------------------------


@pytest.mark.parametrize("cid", ["ABSOLUTE", "../../x", ".."])
def test_batch_catalogue_id_cannot_put_parts_outside_out(tmp_path, catalogue, cid):
    cat = _copy(catalogue, tmp_path / "in" / "cat.h5")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    value = str(elsewhere) if cid == "ABSOLUTE" else cid
    with h5py.File(cat, "r+", libver=("earliest", "v110")) as f:
        f.attrs["catalogue_id"] = value
    before = _tree(tmp_path)
    cmd, env = _python("batch", cat, "--out", tmp_path / "work" / "o", "--workers", "1", "--limit", "1")
    rc, out, err, _, _ = _measured(cmd + ["--no-progress"], env=env, timeout=300)
    assert rc != 0, out + err
    assert str(cat) in err and "catalogue_id" in err and "not a plain name" in err, err
    assert _tree(tmp_path) == before  # not even --out was made


def test_batch_scene_name_cannot_climb_out_of_parts(tmp_path, catalogue):
    cat = _copy(catalogue, tmp_path / "cat.h5")
    with h5py.File(cat, "r+", libver=("earliest", "v110")) as f:
        f.move("scenes/milk", "scenes/..")  # HDF5 takes ".." as a link name
    before = _tree(tmp_path)
    cmd, env = _python("batch", cat, "--out", tmp_path / "o", "--workers", "1", "--limit", "1", "--no-progress")
    rc, out, err, _, _ = _measured(cmd, env=env, timeout=300)
    assert rc != 0, out + err
    assert str(cat) in err and "/scenes/.." in err, err
    assert _tree(tmp_path) == before


def test_batch_refuses_an_out_holding_other_files(tmp_path, catalogue):
    home = _home(tmp_path)
    before = _tree(tmp_path)
    cmd, env = _python("batch", catalogue, "--out", home, "--workers", "1", "--limit", "1", "--no-progress")
    rc, out, err, _, _ = _measured(cmd, env=env, timeout=300)
    assert rc != 0 and "holds files mdreg batch does not write (.ssh, thesis.txt)" in err, out + err
    assert _tree(tmp_path) == before
