"""The README's "Bring your own descriptor" example, as printed there, registers and scores."""

import math
import re
import sys
from pathlib import Path

import mdreg

REPO = Path(__file__).resolve().parents[2]


def test_the_readme_plugin_example_works(tmp_path, catalogue, core):
    text = (REPO / "README.md").read_text(encoding="utf-8")
    code = re.search(r"```python\n(# mine\.py.*?)```", text, re.S)
    assert code, "README has no '# mine.py' example"
    (tmp_path / "readme_mine.py").write_text(code.group(1), encoding="utf-8")
    sys.path.insert(0, str(tmp_path))
    try:
        import readme_mine

        mdreg.register_descriptor2d("readme_patch", readme_mine.describe)
        cat = core.NativeCatalogue(str(catalogue))
        ev = core.Evaluator(core.EvalOptions(run_measures="readme_patch"), 1)
        r = ev.evaluate_sample(cat, "milk/rot_+000.00").measure("readme_patch")
    finally:
        sys.path.remove(str(tmp_path))
    assert r.ok, r.reason
    assert abs(r.error_deg) < 0.05 and r.inliers >= 50, r
    assert math.isfinite(r.computed_rotation_deg)
