# The benchmark harness (tools/bench/peers_lib) is plain Python: make it importable. These tests
# need numpy and h5py only (OpenCV and Open3D are exercised by `tools/bench/peers --check`).
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "tools", "bench"))
