"""The environment the tests run in (tools/setup.sh's .venv) holds mdreg as pip installs it: a real,
non-editable distribution built from python/ with its _core, whose version is the C++ tools'.

A fresh venv plus `pip install ./python` is the same install with a cold build (minutes); this
checks the result without the rebuild."""

import json
import subprocess
import sys
import sysconfig
from pathlib import Path

from conftest import REPO, run, tool

# Run with -I from outside the repository: sys.path is then the environment's alone, so this
# imports the installed package, never the source tree.
PROBE = r"""
import importlib.metadata as md, json, mdreg, mdreg._core
d = md.distribution("mdreg")
print(json.dumps({"file": mdreg.__file__, "core": mdreg._core.__file__, "version": mdreg.__version__,
                  "core_version": mdreg._core.__version__, "dist_version": d.version,
                  "direct_url": json.loads(d.read_text("direct_url.json") or "{}"),
                  "files": [str(f) for f in d.files], "scripts": [e.name for e in d.entry_points]}))
"""


def installed(tmp_path):
    r = subprocess.run([sys.executable, "-I", "-c", PROBE], capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 0, f"mdreg is not importable from {sys.prefix} as installed: {r.stderr}"
    return json.loads(r.stdout)


def tool_version(name):
    out = run([tool(name), "--version"]).stdout.split()
    assert out, f"{name} --version printed nothing"
    return out[-1]  # "mdreg-eval 0.1.0"; mdreg-capture prints the version alone


def test_installed_package_is_a_real_distribution_with_core(tmp_path):
    info = installed(tmp_path)
    site = Path(sysconfig.get_paths()["platlib"]).resolve()
    pkg = Path(info["file"]).resolve().parent
    assert pkg == site / "mdreg", f"mdreg imported from {pkg}, not from {site}"
    assert Path(info["core"]).resolve().parent == pkg, info["core"]
    assert not info["direct_url"].get("dir_info", {}).get("editable", False), "an editable install"
    assert "mdreg" in info["scripts"]


def test_installed_files_are_the_source_trees(tmp_path):
    """Everything of python/mdreg/ is installed, unchanged, with _core (rerun tools/setup.sh if not)."""
    info = installed(tmp_path)
    url = info["direct_url"].get("url", "")
    assert url.startswith("file://"), info["direct_url"]
    source = Path(url[len("file://") :])
    if (REPO / ".venv").resolve() == Path(sys.prefix).resolve():
        assert source.resolve() == (REPO / "python").resolve(), f"{sys.prefix} was installed from {source}"
    site = Path(sysconfig.get_paths()["platlib"]).resolve()
    files = {f for f in info["files"] if f.startswith("mdreg/") and "__pycache__" not in f}
    core = {f for f in files if Path(f).name.startswith("_core.") and f.endswith(".so")}
    assert len(core) == 1, core
    # The plugin worker is built, as _core (and installed stripped): present, not compared.
    built = core | {"mdreg/mdreg-plugin-worker"}
    assert "mdreg/mdreg-plugin-worker" in files, sorted(files)
    tracked = {
        str(p.relative_to(source))
        for p in (source / "mdreg").rglob("*")
        if p.is_file()
        and "__pycache__" not in p.parts
        and not p.name.endswith((".so", ".pyc"))
        and p.name != "mdreg-plugin-worker"
    }
    assert files - built == tracked
    stale = [f for f in tracked if (site / f).read_bytes() != (source / f).read_bytes()]
    assert not stale, f"installed copies differ from {source}: {stale}; rerun tools/setup.sh"


def test_one_version_for_package_core_and_tools(tmp_path):
    info = installed(tmp_path)
    import mdreg  # the source tree's

    versions = {
        "mdreg.__version__ (source)": mdreg.__version__,
        "mdreg.__version__": info["version"],
        "mdreg._core.__version__": info["core_version"],
        "distribution": info["dist_version"],
    }
    for name in ("mdreg-eval", "mdreg-dataset", "mdreg-capture"):
        versions[f"{name} --version"] = tool_version(name)
    assert len(set(versions.values())) == 1, versions


def test_console_script_runs_on_the_installed_core(tmp_path, catalogue):
    mdreg = Path(sys.executable).parent / "mdreg"
    assert mdreg.is_file(), f"{mdreg}: no console script"
    help_text = run([mdreg, "--help"], cwd=tmp_path).stdout
    assert all(c in help_text for c in ("batch", "score", "plot", "report")), help_text
    # A real command on the installed _core: one measure on every sample of the session catalogue.
    out = tmp_path / "batch"
    r = run(
        [
            mdreg,
            "batch",
            catalogue,
            "--out",
            out,
            "--workers",
            "1",
            "--threads",
            "1",
            "--measures",
            "SIFT",
            "--no-progress",
        ],
        cwd=tmp_path,
    )
    info = json.loads(run([tool("mdreg-dataset"), "info", "--catalogue", catalogue, "--json"]).stdout)
    n = sum(len(scene["samples"]) for scene in info["scenes"])  # rotation, pair_rotation and pair samples
    assert f"mdreg batch: {n} evaluated, 0 already done, 0 failed" in r.stdout, r.stdout
    assert (out / "results.csv").is_file()
