"""Side-by-side benchmark of mdreg against OpenCV and Open3D pipelines (tools/bench/peers).

numpy, h5py and mdreg (python/ with its native module: every 6-DoF row is scored and summarised by
mdreg.metrics) are needed to import this package and its catalogue, results and report modules;
OpenCV and Open3D are imported by the peer modules when they run (inside the peers venv).
"""
