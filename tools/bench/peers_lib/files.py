"""The benchmarks' one file write: a temporary name beside the file (beside the target when the
path is a symbolic link, which stays a link), written, flushed and fsynced, renamed into place,
then the directory fsynced. A failure removes the temporary file and leaves the old one as it was.
Standard library only: tools/bench/eval/run.sh imports it with the system Python too. It is
mdreg.batch's _atomic_json for text; the benchmarks do not import mdreg, which the peers' own venv
and the system Python need not have."""

import os
import tempfile


def write_text_atomic(path, text):
    target = os.path.realpath(path)
    directory = os.path.dirname(target) or "."
    fd, tmp = tempfile.mkstemp(prefix="." + os.path.basename(target) + ".tmp-", dir=directory)
    try:
        with os.fdopen(fd, "w") as f:  # close errors raise here
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, target)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise
    dfd = os.open(directory, os.O_RDONLY)
    try:
        os.fsync(dfd)
    finally:
        os.close(dfd)
