"""mdreg: multi-descriptor registration across the 2D/3D modalities, from Python.

Pure-Python parts (numpy and h5py only):
    Catalogue   typed reader of a catalogue file (dataset/SCHEMA.md)
    Results     reader of mdreg-eval / ``mdreg batch`` results (eval/RESULTS.md)
    Error       the exception of every mdreg reader (a RuntimeError)

The native module ``mdreg._core`` (PCD I/O, the C++ catalogue reader, the evaluator) is optional:
``mdreg.has_core()`` tells whether it is importable.
Command line: ``python -m mdreg {batch,score,plot,report} --help``.
"""
from .errors import Error
from .catalogue import Catalogue, Frame, Intrinsics, Sample, SampleInfo, Scene
from .results import Results, MEASURES
from .plugins import load_plugin, measures, register_descriptor2d, register_descriptor3d

__all__ = ["Catalogue", "Error", "Frame", "Intrinsics", "MEASURES", "Results", "Sample",
           "SampleInfo", "Scene", "has_core", "load_plugin", "measures", "register_descriptor2d",
           "register_descriptor3d"]
# The one place of the version: the top-level CMakeLists.txt (the tools, _core) and
# pyproject.toml (pip) read it from this line.
__version__ = "0.1.0"


def has_core() -> bool:
    """True when the native module ``mdreg._core`` can be imported."""
    try:
        from . import _core  # noqa: F401  (the import is the test)
    except ImportError:
        return False
    return True
