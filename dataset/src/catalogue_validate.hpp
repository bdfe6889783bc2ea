// Structural check of a catalogue against dataset/schema/catalogue.json (the machine-readable
// form of dataset/SCHEMA.md, shared with python/mdreg/catalogue.py): every attribute, group and
// dataset the schema names, with its type, rank and shape, and every link and dataset storage of
// the file, before any data is read or allocated.
#pragma once
#include <hdf5.h>

#include <string>
#include <vector>

#include "mdreg/metadata.hpp"

namespace mdreg {

// The schema table compiled into the library.
const Json& CatalogueSchemaTable();

// Throws mdreg::Error "<path>: <object>: <problem>; expected <form>" at the first violation: also
// any link other than a hard link, virtual or external storage, a filter not in the table, chunks
// below its minimum size and strings over its limits. Turns HDF5's plugin loading off first.
void ValidateCatalogue(hid_t file, const std::string& path);

// The names of a group's links, in one pass over the group (H5Literate; a name by index walks
// the group's links each time, which made 3000 scenes quadratic). Throws mdreg::Error on failure.
std::vector<std::string> LinkNames(hid_t group);

// Turns HDF5's dynamic loading of filter plugins off in this process (H5PLset_loading_state(0)):
// called before any catalogue is opened, so that no file can make HDF5 run a library's code.
void DisableHdf5Plugins();

}  // namespace mdreg
