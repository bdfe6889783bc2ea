"""mdreg-eval's results.csv (eval/RESULTS.md) as the benchmark reads it."""

import csv
import os

import pytest

from bench_helpers import write_catalogue
from peers_lib import catalogue as cat
from peers_lib.mdreg_results import ResultsError, read_results, run_eval

COLUMNS = [
    "scene",
    "sample",
    "gt",
    "rotation_deg",
    "reference_angle_deg",
    "measure_id",
    "measure",
    "computed_rotation_deg",
    "error_deg",
    "abs_error_deg",
    "correspondences",
    "inliers",
    "inlier_rate",
    "iterations",
    "seconds",
    "status",
    "reason",
]


def _write(path, rows, extra_columns=()):
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS + list(extra_columns))
        w.writeheader()
        for r in rows:
            w.writerow(r)
    return str(path)


def _row(ref, measure_id, measure, computed, seconds=0.5, status="ok", error=None):
    err = "" if computed == "" else (computed - ref.reference_angle_deg if error is None else error)
    return {
        "scene": ref.scene,
        "sample": ref.sample,
        "gt": ref.gt,
        "rotation_deg": ref.rotation_deg,
        "reference_angle_deg": repr(ref.reference_angle_deg),
        "measure_id": measure_id,
        "measure": measure,
        "computed_rotation_deg": computed,
        "error_deg": err,
        "abs_error_deg": "" if err == "" else abs(err),
        "correspondences": 100,
        "inliers": 50,
        "inlier_rate": 0.5,
        "iterations": 10,
        "seconds": seconds,
        "status": status,
        "reason": "" if status == "ok" else "too few inliers",
    }


@pytest.fixture
def samples(tmp_path):
    path = write_catalogue(
        str(tmp_path / "c.h5"), {"milk": ("exact", 0.0, [0.0, 30.0]), "pair": ("estimated", -0.6, [10.0])}
    )
    return cat.list_samples(path)


def test_reads_rows_and_recomputes_the_error_from_the_catalogue(tmp_path, samples):
    milk0, milk30, pair10 = samples
    path = _write(
        tmp_path / "results.csv",
        [
            _row(milk0, 0, "SIFT", 0.01, 0.25),
            _row(milk0, 11, "MDv+", -0.002, 0.75),
            _row(milk30, 11, "MDv+", "", 1.0, status="failed"),
            _row(pair10, 11, "MDv+", 9.45, 2.0),
        ],
    )
    rows, missing, per_sample = read_results(path, samples, threads=1)
    assert missing == []
    by = {(r["scene"], r["sample"], r["method"]): r for r in rows}
    assert by[("milk", "rot_+000.00", "mdreg-SIFT")]["error_deg"] == pytest.approx(0.01)
    assert by[("pair", "rot_+010.00", "mdreg-MDv+")]["error_deg"] == pytest.approx(0.05)
    failed = by[("milk", "rot_+030.00", "mdreg-MDv+")]
    assert failed["status"] == "failed" and failed["reason"] == "too few inliers"
    assert all(r["family"] == "mdreg" and r["threads"] == 1 for r in rows)
    # without a sample_seconds column: the sum of the measures' seconds
    assert per_sample["milk/rot_+000.00"] == pytest.approx(1.0)


def test_prefers_the_per_sample_wall_time_when_present(tmp_path, samples):
    r = _row(samples[0], 0, "SIFT", 0.0, 0.25)
    r["sample_seconds"] = 0.4
    path = _write(tmp_path / "results.csv", [r], extra_columns=["sample_seconds"])
    _, missing, per_sample = read_results(path, samples, threads=2)
    assert per_sample == {"milk/rot_+000.00": 0.4}
    assert missing == ["milk/rot_+030.00", "pair/rot_+010.00"]


def test_wraps_across_the_seam(tmp_path, samples):
    r = _row(samples[0], 0, "SIFT", 359.99, error=-0.01)  # 359.99 deg is -0.01 from 0
    rows, _, _ = read_results(_write(tmp_path / "r.csv", [r]), samples, threads=1)
    assert rows[0]["error_deg"] == pytest.approx(-0.01)


def test_ignores_samples_not_selected(tmp_path, samples):
    rows, missing, _ = read_results(
        _write(tmp_path / "r.csv", [_row(samples[0], 0, "SIFT", 0.0)]), samples[1:], threads=1
    )
    assert rows == [] and len(missing) == 2


def test_refuses_an_error_that_disagrees_with_the_definition(tmp_path, samples):
    r = _row(samples[1], 0, "SIFT", 30.2, error=0.1)  # the definition gives +0.2
    with pytest.raises(ResultsError, match="error_deg 0.1 disagrees"):
        read_results(_write(tmp_path / "r.csv", [r]), samples, threads=1)


def test_refuses_another_catalogues_ground_truth(tmp_path, samples):
    r = _row(samples[2], 0, "SIFT", 10.0)
    r["reference_angle_deg"] = "10.0"  # the catalogue says 9.4
    with pytest.raises(ResultsError, match="reference_angle_deg"):
        read_results(_write(tmp_path / "r.csv", [r]), samples, threads=1)
    r = _row(samples[2], 0, "SIFT", 10.0)
    r["gt"] = "exact"
    with pytest.raises(ResultsError, match="gt 'exact'"):
        read_results(_write(tmp_path / "r.csv", [r]), samples, threads=1)


def test_refuses_a_file_without_the_schema_columns(tmp_path, samples):
    p = tmp_path / "r.csv"
    p.write_text("scene,sample,measure\nmilk,rot_+000.00,SIFT\n")
    with pytest.raises(ResultsError, match="missing column"):
        read_results(str(p), samples, threads=1)


def test_a_missing_evaluator_is_reported_not_run(tmp_path):
    info = run_eval(str(tmp_path / "no-such-mdreg-eval"), "c.h5", str(tmp_path / "out"), 1)
    assert info["ok"] is False and "not found" in info["reason"]


def test_run_info_and_sample_count_give_the_whole_run_time_per_sample(tmp_path, samples):
    from peers_lib.mdreg_results import count_samples, read_run_info, write_run_info

    results_dir = str(tmp_path / "mdreg-t2")
    assert read_run_info(results_dir) is None
    write_run_info(results_dir, 12.0, 2, ["mdreg-eval"])
    assert read_run_info(results_dir)["wall_seconds"] == 12.0
    path = _write(
        tmp_path / "results.csv",
        [_row(samples[0], 0, "SIFT", 0.0), _row(samples[0], 11, "MDv+", 0.0), _row(samples[1], 0, "SIFT", 30.0)],
    )
    assert count_samples(path) == 2


def test_a_second_run_on_the_same_directory_is_not_refused(tmp_path):
    """mdreg-eval refuses a results directory holding files it does not write; the harness's run
    note must stay out of it, so that `peers --quick` can be run again (it reported mdreg as not
    available on every run after the first)."""
    from peers_lib.mdreg_results import read_run_info, run_info_path

    fake = tmp_path / "mdreg-eval"
    # What mdreg-eval checks and writes (eval/src/driver/results_io.cpp): only its own files.
    # Each run's catalogue is new, so earlier results are another catalogue's: kept unless forced.
    fake.write_text(
        "#!/bin/sh\n"
        "force=0\n"
        'while [ $# -gt 0 ]; do [ "$1" = --out ] && out=$2; [ "$1" = --force ] && force=1; shift; done\n'
        '[ $force = 1 ] && { rm -rf "$out"; mkdir "$out"; }\n'
        'for f in "$out"/*; do [ -e "$f" ] || continue\n'
        '  case $(basename "$f") in config.toml|results.csv|summary.csv|results.h5) ;;\n'
        '  *) echo "$out: holds files mdreg-eval does not write" >&2; exit 1;; esac; done\n'
        '[ -e "$out/results.csv" ] && { echo "$out: holds the results of another catalogue" >&2; exit 1; }\n'
        'echo x > "$out/results.csv"\n'
    )
    fake.chmod(0o755)
    out = tmp_path / "mdreg-t2"
    out.mkdir()
    (out / "peers-run.json").write_text('{"wall_seconds": 1}')  # left by the earlier harness
    for _ in range(2):
        info = run_eval(str(fake), "c.h5", str(out), 2)
        assert info["ok"], info.get("reason")
    assert sorted(p.name for p in out.iterdir()) == ["results.csv"]
    assert os.path.exists(run_info_path(str(out)))
    assert read_run_info(str(out))["wall_seconds"] == info["wall_seconds"]
    # A file of the user's in the directory: not forced away; mdreg-eval's refusal is reported.
    (out / "notes.txt").write_text("mine")
    info = run_eval(str(fake), "c.h5", str(out), 2)
    assert not info["ok"] and "does not write" in info["reason"]
    assert (out / "notes.txt").read_text() == "mine"
