"""Side-by-side benchmark of mdreg against OpenCV and Open3D pipelines (tools/bench/peers).

Only numpy and h5py are needed to import this package and its catalogue, results and report
modules; OpenCV and Open3D are imported by the peer modules when they run (inside the peers venv).
"""
