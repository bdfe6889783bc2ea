"""D2-Net's HPatches MMA on the fixture's pairs: the notebook's mnn_matcher (cell 8) and the per-pair
lines of benchmark_features (cell 9, from `pos_a = ...` to the threshold loop), executed as they
stand, at mihaidusmanu/d2-net 0a3356c. torch is replaced by the few numpy operations mnn_matcher
uses (matmul, max over a dimension, arange, stack). The MMA is the notebook's final division: the sum
over pairs divided by the number of pairs."""

import json, os, sys, numpy as np

REF = os.environ.get("MDREG_REF", "/tmp/ref")
import fixture


class _T:  # the torch tensor operations mnn_matcher uses, on numpy arrays
    def __init__(self, a):
        self.a = np.asarray(a)
        self.device = None

    def __matmul__(self, o):
        return _T(self.a @ o.a)

    def t(self):
        return _T(self.a.T)

    def __getitem__(self, k):
        return _T(self.a[k.a if isinstance(k, _T) else k])

    def __eq__(self, o):
        return _T(self.a == o.a)

    @property
    def data(self):
        return self

    def cpu(self):
        return self

    def numpy(self):
        return self.a

    @property
    def shape(self):
        return self.a.shape


class torch:
    @staticmethod
    def max(x, dim):
        return (_T(np.max(x.a, axis=dim)), _T(np.argmax(x.a, axis=dim)))  # the first index of a tie

    @staticmethod
    def arange(lo, hi, device=None):
        return _T(np.arange(lo, hi))

    @staticmethod
    def stack(xs):
        return _T(np.stack([x.a for x in xs]))


nb = json.load(open(os.path.join(REF, "d2net_hpatches.ipynb")))
cells = ["".join(c["source"]) for c in nb["cells"] if c["cell_type"] == "code"]
_ns = {"torch": torch}
exec(next(c for c in cells if "def mnn_matcher" in c), _ns)
mnn_matcher = _ns["mnn_matcher"]
bench = next(c for c in cells if "def benchmark_features" in c).splitlines()
start = next(k for k, l in enumerate(bench) if l.strip().startswith("pos_a = "))
end = next(k for k, l in enumerate(bench) if l.strip().startswith("v_err[thr] +="))
body = "\n".join(l[12:] for l in bench[start : end + 1])  # the loop body's indentation removed

rng = np.arange(1, 11)
i_err = {thr: 0 for thr in rng}
v_err = {thr: 0 for thr in rng}
per_pair = []
n_matches, seq_type = [], []  # what the body appends to
for i in range(8):
    keypoints_a, descriptors_a, keypoints_b, descriptors_b, homography = fixture.hpatches_pair(i)
    seq_name = "i_fixture"
    before = dict(i_err)
    if len(keypoints_b):
        matches = mnn_matcher(_T(descriptors_a), _T(descriptors_b))
    else:
        matches = np.zeros((0, 2), dtype=np.int64)
    exec(body)
    per_pair.append([float(i_err[t] - before[t]) for t in rng])
np.set_printoptions(precision=17)
print("mma", repr([float(i_err[t] / 8) for t in rng]))
print("pair0", repr(per_pair[0]))
print("matches", n_matches)
# An edge pair: errors exactly 1, 2 and 3 px (H the identity, one-hot descriptors: match k <-> k).
keypoints_a = np.array([[10, 10], [20, 20], [30, 30]], dtype=np.float32)
keypoints_b = np.array([[11, 10], [20, 22], [33, 30]], dtype=np.float32)
descriptors_a = descriptors_b = np.eye(3, dtype=np.float32)
homography = np.eye(3)
i_err = {thr: 0 for thr in rng}
matches = mnn_matcher(_T(descriptors_a), _T(descriptors_b))
exec(body)
print("edge", repr([float(i_err[t]) for t in rng]))
