# The benchmark harness (tools/bench/peers_lib) is plain Python: make it importable, and mdreg (the
# working tree's python/, with its native module) whose metrics score every row. These tests need
# numpy, h5py and mdreg; OpenCV and Open3D are exercised by `tools/bench/peers --check`, and the
# tests that run Open3D's matching itself need it (the peers venv: tools/bench/peers --setup).
import os
import sys

HERE = os.path.dirname(__file__)
sys.path.insert(0, os.path.join(HERE, "..", "..", "tools", "bench"))
sys.path.insert(0, os.path.join(HERE, "..", "..", "python"))
