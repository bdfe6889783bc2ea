"""The worker process of a batch's Python descriptor plugin (eval/PLUGINS.md, "What a failing plugin
costs"): mdreg starts it with its socket on fd 3 (``mdreg.plugins.worker_command``); it imports the
function and serves it there until mdreg closes the socket. Not meant to be run by hand."""

from __future__ import annotations

import json
import sys
from typing import List


def main(argv: List[str]) -> int:
    spec = json.loads(argv[0])
    from . import _core
    from .plugins import PluginSpec, _import, provenance

    try:
        fn = _import(PluginSpec(spec["kind"], spec["name"], spec["module"], spec["function"]))
        if provenance(fn)["sha256"] != spec["sha256"]:
            raise RuntimeError(f"{spec['path']} changed since the batch started (sha256 differs)")
    except Exception as e:  # the reason of this plugin's failed rows
        return _core._serve_error(f"plugin {spec['name']}: {e}")
    return _core._serve_descriptor(spec["name"], spec["kind"].upper(), fn)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
