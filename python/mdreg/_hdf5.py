"""Guards for reading HDF5 files from strangers with h5py (catalogues and results).

``disable_plugins()`` turns HDF5's dynamic loading of filter plugins off in this process: a file
names a filter by number, and HDF5 would otherwise search ``HDF5_PLUGIN_PATH`` for a library that
provides it and run that library's code. Filters a package registered itself (hdf5plugin) still
work. ``CappedFile`` is a file for h5py's ``fileobj`` driver that, while a ``cap`` is set, refuses
any single read larger than it and any global heap collection whose header declares more: HDF5 has
no call for a variable-length string's length alone and reads its heap collection whole, so a
string is refused before its bytes are read or allocated (a 200 MB attribute cost 2.8 GB).
"""

from __future__ import annotations

import ctypes
import io
from typing import Optional

import h5py

# A heap collection holds objects of up to 64 KiB together (H5HG_MAXSIZE); a larger object gets
# a collection of its own. A string within a limit is read in at most limit + this many bytes.
HEAP_SLACK = 65536 + 4096


def disable_plugins() -> None:
    """HDF5's plugin loading off in h5py's library: the loading state cleared (through h5py when
    it offers it, else through the library h5py links) and the plugin search path emptied."""
    setter = getattr(h5py.h5pl, "set_loading_state", None)
    if setter is not None:
        setter(0)
    else:
        try:  # dlsym on an extension module finds the libhdf5 it links
            lib = ctypes.CDLL(h5py.h5pl.__file__)
            lib.H5PLset_loading_state.argtypes = [ctypes.c_uint]
            lib.H5PLset_loading_state(0)
        except (OSError, AttributeError):
            pass
    try:
        while h5py.h5pl.size() > 0:
            h5py.h5pl.remove(0)
    except (AttributeError, RuntimeError):
        pass


def plugin_loading_state() -> Optional[int]:
    """H5PLget_loading_state of h5py's library (0: no plugin is loaded), None if unknown."""
    try:
        lib = ctypes.CDLL(h5py.h5pl.__file__)
        mask = ctypes.c_uint(0)
        if lib.H5PLget_loading_state(ctypes.byref(mask)) < 0:
            return None
        return mask.value
    except (OSError, AttributeError):
        return None


class CappedFile(io.RawIOBase):
    """A read-only file for ``h5py.File(CappedFile(path))``; while ``cap`` is set, a read of more
    bytes raises OSError and records its size in ``refused``."""

    def __init__(self, path: str):
        super().__init__()
        self._f = open(path, "rb", buffering=0)
        self.cap: Optional[int] = None
        self.refused = 0

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def seek(self, offset: int, whence: int = io.SEEK_SET) -> int:
        return self._f.seek(offset, whence)

    def tell(self) -> int:
        return self._f.tell()

    def fileno(self) -> int:
        return self._f.fileno()

    def readinto(self, buffer) -> int:
        view = memoryview(buffer).cast("B")
        if self.cap is not None and view.nbytes > self.cap:
            self.refused = view.nbytes
            raise OSError(f"a read of {view.nbytes} bytes, over the cap of {self.cap}")
        n = self._f.readinto(view)
        # HDF5 reads a heap collection's first 4 KiB, then allocates and reads the whole: its header
        # ("GCOL", version, 3 reserved bytes, 8-byte size; HDF5 file format III.E) gives the size first.
        if self.cap is not None and n >= 16 and view[:4] == b"GCOL":
            size = int.from_bytes(view[8:16], "little")
            if size > self.cap:
                self.refused = size
                raise OSError(f"a heap collection of {size} bytes, over the cap of {self.cap}")
        return n

    def close(self) -> None:
        self._f.close()
        super().close()
