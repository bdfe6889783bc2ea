"""Empty stand-ins for heavy imports the reference modules make at their top but the functions used never call."""

import sys, types

for name in ["torch", "cv2", "matplotlib", "matplotlib.pyplot", "matplotlib.cm", "shortuuid", "jsmin"]:
    if name not in sys.modules:
        try:
            __import__(name)
        except ImportError:
            sys.modules[name] = types.ModuleType(name)
sys.modules["matplotlib"].use = lambda *a, **k: None
sys.modules["jsmin"].jsmin = lambda s: s
# IMC's COLMAP submodule is not in its repository: pack_helper imports two names it never uses for stereo.
for name in [
    "third_party.colmap",
    "third_party.colmap.scripts",
    "third_party.colmap.scripts.python",
    "third_party.colmap.scripts.python.read_write_model",
]:
    sys.modules.setdefault(name, types.ModuleType(name))
_rw = sys.modules["third_party.colmap.scripts.python.read_write_model"]
_rw.__getattr__ = lambda name: None
sys.modules["third_party.colmap.scripts.python.read_write_model"].qvec2rotmat = None
